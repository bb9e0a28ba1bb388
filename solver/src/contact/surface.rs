//! The rigid master surface: a triangulation checked for topology and orientation, with the
//! unit normals of its faces and the pseudo-normals of its edges and vertices.
//!
//! Topology (each undirected edge): two faces traversing it in opposite directions is a
//! consistently oriented manifold edge; one face is a boundary edge (an open surface, accepted
//! only when the case says `open = true`); two faces in the same direction is an inconsistent
//! orientation; three or more is non-manifold. The last two, and degenerate (zero-area) faces,
//! are always errors. A closed surface is turned so that its normals point out of the volume it
//! encloses (signed volume > 0; a file with every face inverted is accepted and flipped, the
//! flip is reported). An open surface keeps its right-hand normals (vertex order a, b, c:
//! n ∝ (b − a) × (c − a)); they say which side is "outside".
//!
//! Pseudo-normals (Bærentzen & Aanæs 2005): of an edge, the sum of its faces' unit normals; of a
//! vertex, the angle-weighted sum of its faces' unit normals. With q the closest surface point
//! to p, the sign of (p − q)·n, n the pseudo-normal of the feature q lies on (face, edge or
//! vertex), tells whether p is outside (> 0) or inside (< 0) a closed surface.

use std::collections::HashMap;

use super::geometry::{cross, dot, norm, scale, sub};
use crate::mesh::{CellKind, Mesh};

#[derive(Debug, Clone)]
pub struct MasterSurface {
    pub vertices: Vec<[f64; 3]>,
    pub triangles: Vec<[u32; 3]>,
    /// Unit normal per face.
    pub face_normals: Vec<[f64; 3]>,
    /// Per face, the pseudo-normal of its local edges k = (v_k, v_{k+1}).
    pub edge_normals: Vec<[[f64; 3]; 3]>,
    /// Angle-weighted pseudo-normal per vertex.
    pub vertex_normals: Vec<[f64; 3]>,
    /// No boundary edge.
    pub closed: bool,
    /// Number of boundary edges (open surfaces).
    pub boundary_edges: usize,
    /// Every face was reversed to make the normals of a closed surface point outwards.
    pub flipped: bool,
    /// Longest edge [m].
    pub max_edge: f64,
    /// Mean edge length [m].
    pub mean_edge: f64,
}

impl MasterSurface {
    /// Check and build from vertices and triangles. `open_allowed`: accept boundary edges.
    /// Errors are messages without a location (the caller names file and field).
    pub fn new(vertices: Vec<[f64; 3]>, triangles: Vec<[usize; 3]>, open_allowed: bool) -> Result<Self, String> {
        if triangles.is_empty() {
            return Err("the surface has no triangles".into());
        }
        let nv = vertices.len();
        if let Some(v) = vertices.iter().find(|v| v.iter().any(|x| !x.is_finite())) {
            return Err(format!("vertex {v:?} is not finite"));
        }
        let mut tris: Vec<[u32; 3]> = Vec::with_capacity(triangles.len());
        for (i, t) in triangles.iter().enumerate() {
            if t.iter().any(|&v| v >= nv) {
                return Err(format!("triangle {i} refers to a vertex beyond the {nv} vertices: {t:?}"));
            }
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                return Err(format!("triangle {i} repeats a vertex: {t:?}"));
            }
            tris.push([t[0] as u32, t[1] as u32, t[2] as u32]);
        }
        // Edge topology.
        let mut edges: HashMap<(u32, u32), (u32, i32)> = HashMap::with_capacity(tris.len() * 2);
        for (fi, t) in tris.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let key = (a.min(b), a.max(b));
                let dir = if a < b { 1 } else { -1 };
                let e = edges.entry(key).or_insert((0, 0));
                e.0 += 1;
                e.1 += dir;
                if e.0 > 2 {
                    return Err(format!(
                        "edge ({}, {}) is shared by more than two triangles (non-manifold; triangle {fi} is the third)",
                        key.0, key.1
                    ));
                }
            }
        }
        let mut boundary = 0usize;
        let mut first_boundary = None;
        let mut bad_orientation = None;
        for (&key, &(count, dirs)) in &edges {
            if count == 1 {
                boundary += 1;
                first_boundary = first_boundary.min(Some(key)).or(Some(key));
            } else if dirs != 0 {
                bad_orientation = bad_orientation.min(Some(key)).or(Some(key));
            }
        }
        if let Some((a, b)) = bad_orientation {
            return Err(format!(
                "inconsistently oriented: the two triangles at edge ({a}, {b}) traverse it in the same direction (their normals point to opposite sides)"
            ));
        }
        if boundary > 0 && !open_allowed {
            let (a, b) = first_boundary.unwrap_or_default();
            return Err(format!(
                "the surface is open: {boundary} edges belong to one triangle only (e.g. edge ({a}, {b}) between vertices {:?} and {:?})",
                vertices[a as usize], vertices[b as usize]
            ));
        }
        let mut face_normals = Vec::with_capacity(tris.len());
        for (i, t) in tris.iter().enumerate() {
            let [a, b, c] = t.map(|v| vertices[v as usize]);
            let n = cross(sub(b, a), sub(c, a));
            let l = norm(n);
            let size = norm(sub(b, a)).max(norm(sub(c, a)));
            if l <= 1e-12 * size * size || !l.is_finite() {
                return Err(format!("triangle {i} {t:?} is degenerate (zero area)"));
            }
            face_normals.push(scale(n, 1.0 / l));
        }
        let mut s = MasterSurface {
            vertices,
            triangles: tris,
            face_normals,
            edge_normals: Vec::new(),
            vertex_normals: Vec::new(),
            closed: boundary == 0,
            boundary_edges: boundary,
            flipped: false,
            max_edge: 0.0,
            mean_edge: 0.0,
        };
        if s.closed {
            // A closed surface folded flat (two sheets back to back) has no inside: refused, as
            // its orientation (and so the contact side) would be arbitrary.
            let area: f64 = s
                .triangles
                .iter()
                .map(|t| {
                    let [a, b, c] = t.map(|v| s.vertices[v as usize]);
                    0.5 * norm(cross(sub(b, a), sub(c, a)))
                })
                .sum();
            let vol = s.signed_volume();
            if !(vol.abs() > 1e-9 * area.powf(1.5)) {
                return Err(format!(
                    "the surface is closed but encloses no volume (volume {vol:.3e} m³ for a surface area of {area:.3e} m²): it is folded flat"
                ));
            }
        }
        if s.closed && s.signed_volume() < 0.0 {
            for t in &mut s.triangles {
                t.swap(1, 2);
            }
            for n in &mut s.face_normals {
                *n = scale(*n, -1.0);
            }
            s.flipped = true;
        }
        s.pseudo_normals();
        Ok(s)
    }

    /// Volume enclosed (divergence theorem; meaningful for a closed surface).
    pub fn signed_volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| self.vertices[v as usize]);
                dot(a, cross(b, c)) / 6.0
            })
            .sum()
    }

    fn pseudo_normals(&mut self) {
        let mut edge_sum: HashMap<(u32, u32), [f64; 3]> = HashMap::with_capacity(self.triangles.len() * 2);
        let mut vn = vec![[0.0; 3]; self.vertices.len()];
        let (mut max_edge, mut sum_edge, mut n_edge) = (0.0f64, 0.0, 0usize);
        for (t, n) in self.triangles.iter().zip(&self.face_normals) {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let e = edge_sum.entry((a.min(b), a.max(b))).or_insert([0.0; 3]);
                for d in 0..3 {
                    e[d] += n[d];
                }
                // Interior angle at vertex k.
                let p = self.vertices[t[k] as usize];
                let u = sub(self.vertices[t[(k + 1) % 3] as usize], p);
                let w = sub(self.vertices[t[(k + 2) % 3] as usize], p);
                let ang = (dot(u, w) / (norm(u) * norm(w))).clamp(-1.0, 1.0).acos();
                for d in 0..3 {
                    vn[t[k] as usize][d] += ang * n[d];
                }
                let l = norm(u);
                max_edge = max_edge.max(l);
                sum_edge += l;
                n_edge += 1;
            }
        }
        self.edge_normals = self
            .triangles
            .iter()
            .map(|t| std::array::from_fn(|k| edge_sum[&(t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]))]))
            .collect();
        self.vertex_normals = vn;
        self.max_edge = max_edge;
        self.mean_edge = sum_edge / n_edge.max(1) as f64;
    }
}

/// A closed triangulated ellipsoid: the "cube sphere" with `divisions` × `divisions` cells on
/// each cube face, equal-angle mapping (direction ∝ tan(π/4 · s) for the cube coordinates s),
/// scaled by the semi-axes and shifted to the centre; every vertex lies on the ellipsoid. Each
/// cell is split along its shorter diagonal; 12 d² triangles, 6 d² + 2 vertices.
pub fn ellipsoid_triangulation(
    center: [f64; 3],
    semi_axes: [f64; 3],
    divisions: usize,
) -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
    let n = divisions.max(1);
    let mut index: HashMap<[usize; 3], usize> = HashMap::with_capacity(6 * n * n + 2);
    let mut vertices = Vec::with_capacity(6 * n * n + 2);
    let mut vertex = |c: [usize; 3], vertices: &mut Vec<[f64; 3]>| -> usize {
        *index.entry(c).or_insert_with(|| {
            let g = c.map(|i| (std::f64::consts::FRAC_PI_4 * (2.0 * i as f64 / n as f64 - 1.0)).tan());
            let l = norm(g);
            vertices.push(std::array::from_fn(|d| center[d] + semi_axes[d] * g[d] / l));
            vertices.len() - 1
        })
    };
    let mut triangles = Vec::with_capacity(12 * n * n);
    for axis in 0..3 {
        let (ua, va) = ((axis + 1) % 3, (axis + 2) % 3);
        for side in [0, n] {
            for v in 0..n {
                for u in 0..n {
                    let at = |du: usize, dv: usize| {
                        let mut c = [0; 3];
                        c[axis] = side;
                        c[ua] = u + du;
                        c[va] = v + dv;
                        c
                    };
                    let q = [at(0, 0), at(1, 0), at(1, 1), at(0, 1)].map(|c| vertex(c, &mut vertices));
                    let x = q.map(|i| vertices[i]);
                    let (t1, t2) = if norm(sub(x[2], x[0])) <= norm(sub(x[3], x[1])) {
                        ([q[0], q[1], q[2]], [q[0], q[2], q[3]])
                    } else {
                        ([q[0], q[1], q[3]], [q[1], q[2], q[3]])
                    };
                    for mut t in [t1, t2] {
                        // Outward: the normal points away from the centre (convex surface).
                        let [a, b, c] = t.map(|i| vertices[i]);
                        let nrm = cross(sub(b, a), sub(c, a));
                        if dot(nrm, sub(a, center)) < 0.0 {
                            t.swap(1, 2);
                        }
                        triangles.push(t);
                    }
                }
            }
        }
    }
    (vertices, triangles)
}

/// Largest distance between the triangulated ellipsoid and the analytic one, sampled at 12
/// points of each triangle (a barycentric grid of step 1/4, vertices excluded: they lie on the
/// ellipsoid), with the exact point–ellipsoid distance. The sag of a flat triangle under a
/// smooth surface is a near-quadratic bump, so the grid's maximum is within a few percent of the
/// true one.
pub fn ellipsoid_chord_error(
    vertices: &[[f64; 3]],
    triangles: &[[usize; 3]],
    center: [f64; 3],
    semi_axes: [f64; 3],
) -> f64 {
    let mut worst = 0.0f64;
    for t in triangles {
        let [a, b, c] = t.map(|v| sub(vertices[v], center));
        for i in 0..=4usize {
            for j in 0..=(4 - i) {
                let k = 4 - i - j;
                if i == 4 || j == 4 || k == 4 {
                    continue;
                }
                let (wa, wb, wc) = (i as f64 / 4.0, j as f64 / 4.0, k as f64 / 4.0);
                let p: [f64; 3] = std::array::from_fn(|d| wa * a[d] + wb * b[d] + wc * c[d]);
                // A sample whose distance is at most the largest so far does not change the
                // maximum: an upper bound first (exact root along the gradient line, below),
                // the exact distance (an iteration) only where the bound exceeds it.
                if ellipsoid_distance_bound(p, semi_axes) * (1.0 + 1e-9) < worst {
                    continue;
                }
                let (_, dist) = super::geometry::ellipsoid_closest_point(p, semi_axes);
                worst = worst.max(dist.abs());
            }
        }
    }
    worst
}

/// An upper bound of the distance from p to the ellipsoid g(x) = Σ (x_i/a_i)² − 1 = 0
/// (centred at the origin): along the line through p in the gradient's direction n, g is
/// exactly the quadratic g(p) + |∇g| s + (Σ n_i²/a_i²) s², whose root nearest to s = 0 is a
/// point of the ellipsoid, |s| from p. Infinite where that line misses the ellipsoid.
fn ellipsoid_distance_bound(p: [f64; 3], a: [f64; 3]) -> f64 {
    let g = (0..3).map(|d| (p[d] / a[d]).powi(2)).sum::<f64>() - 1.0;
    let grad: [f64; 3] = std::array::from_fn(|d| 2.0 * p[d] / (a[d] * a[d]));
    let gn = (grad[0] * grad[0] + grad[1] * grad[1] + grad[2] * grad[2]).sqrt();
    if gn == 0.0 {
        return f64::INFINITY;
    }
    let c = (0..3).map(|d| (grad[d] / gn / a[d]).powi(2)).sum::<f64>();
    let disc = gn * gn - 4.0 * c * g;
    if disc < 0.0 {
        return f64::INFINITY;
    }
    // The root of smaller magnitude, in the cancellation-free form −2g / (|∇g| + √disc).
    (2.0 * g / (gn + disc.sqrt())).abs()
}

/// Local faces of a hex8 (VTK order) and a tet4, each ordered so that its right-hand normal
/// points out of the cell.
const HEX8_FACES: [[usize; 4]; 6] =
    [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]];
const TET4_FACES: [[usize; 3]; 4] = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]];

/// The boundary of a volume mesh: the cell faces that belong to one cell only, quads split
/// into two triangles, oriented out of the mesh volume; vertices renumbered to those used.
pub fn mesh_boundary(mesh: &Mesh) -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
    let mut faces: HashMap<Vec<usize>, (usize, Vec<usize>)> = HashMap::new();
    for b in &mesh.blocks {
        for ci in 0..b.len() {
            let cell = b.cell(ci);
            let local: Vec<Vec<usize>> = match b.kind {
                CellKind::Hex8 => HEX8_FACES.iter().map(|f| f.iter().map(|&k| cell[k]).collect()).collect(),
                CellKind::Tet4 => TET4_FACES.iter().map(|f| f.iter().map(|&k| cell[k]).collect()).collect(),
            };
            for f in local {
                let mut key = f.clone();
                key.sort_unstable();
                let e = faces.entry(key).or_insert((0, f));
                e.0 += 1;
            }
        }
    }
    let mut boundary: Vec<Vec<usize>> = faces.into_values().filter(|(c, _)| *c == 1).map(|(_, f)| f).collect();
    boundary.sort();
    let mut renumber: HashMap<usize, usize> = HashMap::new();
    let mut vertices = Vec::new();
    let mut id = |v: usize, vertices: &mut Vec<[f64; 3]>| {
        *renumber.entry(v).or_insert_with(|| {
            vertices.push(mesh.nodes[v]);
            vertices.len() - 1
        })
    };
    let mut triangles = Vec::new();
    for f in boundary {
        let g: Vec<usize> = f.iter().map(|&v| id(v, &mut vertices)).collect();
        if g.len() == 3 {
            triangles.push([g[0], g[1], g[2]]);
        } else {
            triangles.push([g[0], g[1], g[2]]);
            triangles.push([g[0], g[2], g[3]]);
        }
    }
    (vertices, triangles)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipsoid_is_closed_outward_and_on_the_surface() {
        let (v, t) = ellipsoid_triangulation([0.01, 0.0, -0.02], [0.08, 0.065, 0.065], 8);
        assert_eq!(t.len(), 12 * 64);
        assert_eq!(v.len(), 6 * 64 + 2);
        let s = MasterSurface::new(v.clone(), t.clone(), false).unwrap();
        assert!(s.closed && !s.flipped);
        let exact = 4.0 / 3.0 * std::f64::consts::PI * 0.08 * 0.065 * 0.065;
        let vol = s.signed_volume();
        assert!(vol > 0.97 * exact && vol < exact, "{vol} vs {exact}");
        let e = ellipsoid_chord_error(&v, &t, [0.01, 0.0, -0.02], [0.08, 0.065, 0.065]);
        // Finer by 2: the chord error drops about 4×.
        let (v2, t2) = ellipsoid_triangulation([0.01, 0.0, -0.02], [0.08, 0.065, 0.065], 16);
        let e2 = ellipsoid_chord_error(&v2, &t2, [0.01, 0.0, -0.02], [0.08, 0.065, 0.065]);
        assert!(e2 < 0.3 * e && e2 > 0.2 * e, "{e} {e2}");
    }

    #[test]
    fn topology_errors() {
        let (v, t) = ellipsoid_triangulation([0.0; 3], [1.0; 3], 2);
        // Open: drop a triangle.
        let e = MasterSurface::new(v.clone(), t[1..].to_vec(), false).unwrap_err();
        assert!(e.contains("open") && e.contains("3 edges"), "{e}");
        assert!(MasterSurface::new(v.clone(), t[1..].to_vec(), true).is_ok());
        // Inconsistent: reverse one triangle.
        let mut bad = t.clone();
        bad[3].swap(1, 2);
        let e = MasterSurface::new(v.clone(), bad, false).unwrap_err();
        assert!(e.contains("inconsistently oriented"), "{e}");
        // All reversed: accepted and flipped back.
        let rev: Vec<[usize; 3]> = t.iter().map(|x| [x[0], x[2], x[1]]).collect();
        let s = MasterSurface::new(v.clone(), rev, false).unwrap();
        assert!(s.flipped && s.signed_volume() > 0.0);
        // Non-manifold: a triangle repeated.
        let mut nm = t.clone();
        nm.push(t[0]);
        let e = MasterSurface::new(v, nm, true).unwrap_err();
        assert!(e.contains("non-manifold"), "{e}");
    }

    #[test]
    fn mesh_boundary_of_a_box_is_closed_and_outward() {
        let m = crate::mesh::generate::box_hex8([0.0; 3], [1.0, 2.0, 3.0], [2, 3, 4]);
        let (v, t) = mesh_boundary(&m);
        let s = MasterSurface::new(v, t, false).unwrap();
        assert!(!s.flipped && (s.signed_volume() - 6.0).abs() < 1e-12);
        let tm = crate::mesh::generate::hex_to_tet(&m);
        let (v, t) = mesh_boundary(&tm);
        let s = MasterSurface::new(v, t, false).unwrap();
        assert!(!s.flipped && (s.signed_volume() - 6.0).abs() < 1e-12);
    }
}
