//! Structured mesh generators.

use super::{CellBlock, CellKind, Mesh};

/// A structured box of `n[0] × n[1] × n[2]` hex8 cells spanning `origin .. origin + size`.
/// Node (i, j, k) has index `i + (n0+1) * (j + (n1+1) * k)`; cells are numbered x fastest.
pub fn box_hex8(origin: [f64; 3], size: [f64; 3], n: [usize; 3]) -> Mesh {
    let (nx, ny, nz) = (n[0] + 1, n[1] + 1, n[2] + 1);
    let mut nodes = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                nodes.push([
                    origin[0] + size[0] * i as f64 / n[0] as f64,
                    origin[1] + size[1] * j as f64 / n[1] as f64,
                    origin[2] + size[2] * k as f64 / n[2] as f64,
                ]);
            }
        }
    }
    let id = |i: usize, j: usize, k: usize| i + nx * (j + ny * k);
    let mut conn = Vec::with_capacity(n[0] * n[1] * n[2] * 8);
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                conn.extend_from_slice(&[
                    id(i, j, k),
                    id(i + 1, j, k),
                    id(i + 1, j + 1, k),
                    id(i, j + 1, k),
                    id(i, j, k + 1),
                    id(i + 1, j, k + 1),
                    id(i + 1, j + 1, k + 1),
                    id(i, j + 1, k + 1),
                ]);
            }
        }
    }
    let ncell = conn.len() / 8;
    Mesh {
        nodes,
        blocks: vec![CellBlock { kind: CellKind::Hex8, conn, tags: vec![0; ncell], ids: Vec::new() }],
        ..Default::default()
    }
}

/// The six tets (local hex node indices) of the Kuhn/Freudenthal split of a hex along its 0-6
/// diagonal. On the unit cube in VTK order every one has (x1−x0)×(x2−x0)·(x3−x0) = +1 (volume
/// 1/6, positive VTK orientation). Each hex face is cut along the diagonal from its lowest to its
/// highest (i, j, k) corner, so neighbouring hexes of `box_hex8` get matching triangles
/// (checked by `hex_to_tet_is_positive_and_conforming` in tests/elements.rs).
pub const KUHN_SPLIT: [[usize; 4]; 6] =
    [[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]];

/// Split every hex of a structured hex mesh into 6 tetrahedra ([`KUHN_SPLIT`]; conforming
/// between neighbours for the VTK node order of `box_hex8`, positively oriented wherever the hex
/// is not too distorted for it).
pub fn hex_to_tet(mesh: &Mesh) -> Mesh {
    const SPLIT: [[usize; 4]; 6] = KUHN_SPLIT;
    let mut out = Mesh { nodes: mesh.nodes.clone(), node_sets: mesh.node_sets.clone(), ..Default::default() };
    for b in &mesh.blocks {
        if b.kind != CellKind::Hex8 {
            out.blocks.push(b.clone());
            continue;
        }
        let mut conn = Vec::with_capacity(b.len() * 24);
        let mut tags = Vec::with_capacity(b.len() * 6);
        for c in 0..b.len() {
            let h = b.cell(c);
            for t in SPLIT {
                conn.extend(t.iter().map(|&a| h[a]));
                tags.push(b.tags[c]);
            }
        }
        out.blocks.push(CellBlock { kind: CellKind::Tet4, conn, tags, ids: Vec::new() });
    }
    out
}

/// Rounding t of the ellipsoid's core (0: a sharp cube, 1: a ball); see [`ellipsoid_hex8`].
const ELLIPSOID_CORE_ROUNDING: f64 = 0.75;

/// A structured all-hex ellipsoid x²/a² + y²/b² + z²/c² ≤ 1 centred at the origin: the
/// "cube-sphere" (butterfly) topology of a core block of `n_core³` hexes and six shell blocks of
/// `n_core² × n_shell` hexes between the core and the surface, mapped from the unit sphere by
/// scaling with the semi-axes. `n_core³ + 6 n_core² n_shell` cells,
/// `(n_core+1)³ + (6 n_core² + 2) n_shell` nodes: (10, 2) gives the reference's 2200 / 2535.
///
/// Construction in the unit ball, for a point q of the cube [−1, 1]³ (grid n_core) with
/// ρ = ‖q‖∞: the equiangular direction e(s) = g(s)/‖g(s)‖, g(x) = tan(πx/4) per coordinate
/// (g(±1) = ±1, so it is consistent across the cube's faces, edges and corners, and spaces the
/// surface nodes evenly in angle). The core node is p = r_c ρ [(1 − t) q/ρ + t e(q/ρ)]: nested
/// rounded cubes, so the core's corners stay well inside the sphere (a sharp cube of half-size
/// r_c would put them at r_c√3); t = 0.75. The core half-size r_c = n_core / (n_core + 2 n_shell)
/// makes the shell layers at a face centre as thick as a core cell, (1 − r_c)/n_shell =
/// 2 r_c/n_core. Shell layer l of the core surface node q is (1 − τ) p_core(q) + τ e(q),
/// τ = l / n_shell, so the outer layer lies on the sphere. Node order: core nodes
/// (i + (n+1)(j + (n+1)k)), then the shell nodes layer by layer. Every cell is oriented positively
/// (VTK order; a mirrored cell is flipped). Node set "surface": the outer layer.
pub fn ellipsoid_hex8(semi_axes: [f64; 3], n_core: usize, n_shell: usize) -> Mesh {
    let (n, m) = (n_core.max(1), n_shell.max(1));
    let t = ELLIPSOID_CORE_ROUNDING;
    let r_core = n as f64 / (n + 2 * m) as f64;
    let n1 = n + 1;
    let cube = |i: usize| 2.0 * i as f64 / n as f64 - 1.0;
    let dir = |s: [f64; 3]| {
        let g = s.map(|x| (std::f64::consts::FRAC_PI_4 * x).tan());
        let l = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        g.map(|x| x / l)
    };
    let core_point = |i: usize, j: usize, k: usize| -> [f64; 3] {
        let q = [cube(i), cube(j), cube(k)];
        let rho = q.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if rho == 0.0 {
            return [0.0; 3];
        }
        let s = q.map(|v| v / rho);
        let e = dir(s);
        std::array::from_fn(|d| r_core * rho * ((1.0 - t) * s[d] + t * e[d]))
    };
    let on_surface = |i: usize, j: usize, k: usize| [i, j, k].iter().any(|&v| v == 0 || v == n);
    let core_id = |i: usize, j: usize, k: usize| i + n1 * (j + n1 * k);
    let mut nodes: Vec<[f64; 3]> = Vec::with_capacity(n1 * n1 * n1 + (6 * n * n + 2) * m);
    for k in 0..n1 {
        for j in 0..n1 {
            for i in 0..n1 {
                nodes.push(core_point(i, j, k));
            }
        }
    }
    // shell[l − 1][core_id] = node of layer l above core surface node (i, j, k).
    let mut shell = vec![vec![u32::MAX; n1 * n1 * n1]; m];
    for (l, layer) in shell.iter_mut().enumerate() {
        let tau = (l + 1) as f64 / m as f64;
        for k in 0..n1 {
            for j in 0..n1 {
                for i in 0..n1 {
                    if !on_surface(i, j, k) {
                        continue;
                    }
                    let inner = core_point(i, j, k);
                    let outer = dir([cube(i), cube(j), cube(k)]);
                    layer[core_id(i, j, k)] = nodes.len() as u32;
                    nodes.push(std::array::from_fn(|d| (1.0 - tau) * inner[d] + tau * outer[d]));
                }
            }
        }
    }
    let id = |l: usize, c: [usize; 3]| -> usize {
        let ci = core_id(c[0], c[1], c[2]);
        if l == 0 {
            ci
        } else {
            shell[l - 1][ci] as usize
        }
    };
    let mut conn: Vec<usize> = Vec::with_capacity((n * n * n + 6 * n * n * m) * 8);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let c = |a: usize, b: usize, d: usize| [i + a, j + b, k + d];
                for cc in
                    [c(0, 0, 0), c(1, 0, 0), c(1, 1, 0), c(0, 1, 0), c(0, 0, 1), c(1, 0, 1), c(1, 1, 1), c(0, 1, 1)]
                {
                    conn.push(id(0, cc));
                }
            }
        }
    }
    // Shell blocks: face `axis` at cube index `side` (0 or n), cells over the face's (u, v) grid
    // and the layers; the bottom quad of a cell is at layer l, its top at l + 1 (outwards).
    for axis in 0..3 {
        let (ua, va) = ((axis + 1) % 3, (axis + 2) % 3);
        for side in [0, n] {
            for l in 0..m {
                for v in 0..n {
                    for u in 0..n {
                        let at = |du: usize, dv: usize| {
                            let mut c = [0; 3];
                            c[axis] = side;
                            c[ua] = u + du;
                            c[va] = v + dv;
                            c
                        };
                        let quad = [at(0, 0), at(1, 0), at(1, 1), at(0, 1)];
                        for c in quad {
                            conn.push(id(l, c));
                        }
                        for c in quad {
                            conn.push(id(l + 1, c));
                        }
                    }
                }
            }
        }
    }
    for x in nodes.iter_mut() {
        for d in 0..3 {
            x[d] *= semi_axes[d];
        }
    }
    // Orientation: the sign of the cell's centre Jacobian (edges from the centre-point
    // derivative); a mirrored cell (the shell blocks on one side of each axis) is flipped.
    for cell in conn.chunks_mut(8) {
        let p: [[f64; 3]; 8] = std::array::from_fn(|a| nodes[cell[a]]);
        let axis_vec = |plus: [usize; 4], minus: [usize; 4]| -> [f64; 3] {
            std::array::from_fn(|d| {
                plus.iter().map(|&a| p[a][d]).sum::<f64>() - minus.iter().map(|&a| p[a][d]).sum::<f64>()
            })
        };
        let dx = axis_vec([1, 2, 5, 6], [0, 3, 4, 7]);
        let dy = axis_vec([2, 3, 6, 7], [0, 1, 4, 5]);
        let dz = axis_vec([4, 5, 6, 7], [0, 1, 2, 3]);
        let det = dx[0] * (dy[1] * dz[2] - dy[2] * dz[1]) - dx[1] * (dy[0] * dz[2] - dy[2] * dz[0])
            + dx[2] * (dy[0] * dz[1] - dy[1] * dz[0]);
        if det < 0.0 {
            cell.swap(1, 3);
            cell.swap(5, 7);
        }
    }
    let ncell = conn.len() / 8;
    let mut surface: Vec<usize> = shell[m - 1].iter().filter(|&&v| v != u32::MAX).map(|&v| v as usize).collect();
    surface.sort_unstable();
    let mut node_sets = std::collections::BTreeMap::new();
    node_sets.insert("surface".to_string(), surface);
    Mesh {
        nodes,
        blocks: vec![CellBlock { kind: CellKind::Hex8, conn, tags: vec![0; ncell], ids: Vec::new() }],
        node_sets,
        ..Default::default()
    }
}
