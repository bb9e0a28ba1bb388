//! Shared builders for the integration tests.
#![allow(dead_code)]

use tled::element::{Block, Formulation, MaterialLaw, MaterialSpec};
use tled::material::{Elastic, NeoHookean, StVenantKirchhoff};
use tled::mesh::generate::box_hex8;
use tled::mesh::FileIds;
use tled::mesh::Mesh;
use tled::model::{Constraints, Curve, LoadedSet, Model};

pub fn brain(nu: f64) -> Elastic {
    Elastic { youngs_modulus: 3000.0, poisson_ratio: nu, density: 1000.0 }
}

pub fn neo(e: Elastic) -> MaterialSpec {
    MaterialSpec { law: MaterialLaw::NeoHookean(NeoHookean::from_elastic(&e)), elastic: e }
}

pub fn svk(e: Elastic) -> MaterialSpec {
    MaterialSpec { law: MaterialLaw::StVenantKirchhoff(StVenantKirchhoff::from_elastic(&e)), elastic: e }
}

pub fn hex_model(mesh: &Mesh, material: MaterialSpec, kappa: f64, cons: Constraints, loaded: Vec<LoadedSet>) -> Model {
    let b = Block::from_mesh(Formulation::Hex8Ui, "body", mesh, material, kappa).expect("valid mesh");
    Model::new(mesh.nodes.clone(), vec![b], cons, loaded)
}

/// Deterministic pseudo-random numbers in [−1, 1) (a 64-bit LCG; no dependency).
pub struct Lcg(pub u64);
impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// Move every interior node of a structured box mesh randomly by up to `amount` × cell size.
pub fn distort_interior(mesh: &mut Mesh, h: f64, amount: f64, seed: u64) {
    let (lo, hi) = mesh.bounds();
    let mut rng = Lcg(seed);
    for x in &mut mesh.nodes {
        let interior = (0..3).all(|d| x[d] > lo[d] + 1e-12 && x[d] < hi[d] - 1e-12);
        if interior {
            for v in x.iter_mut() {
                *v += amount * h * rng.next();
            }
        }
    }
}

pub fn is_boundary(x: &[f64; 3], lo: [f64; 3], hi: [f64; 3]) -> bool {
    (0..3).any(|d| (x[d] - lo[d]).abs() < 1e-12 || (x[d] - hi[d]).abs() < 1e-12)
}

/// Largest eigenvalue of M⁻¹K by power iteration with finite-difference stiffness products.
pub fn max_eigenvalue(model: &tled::model::Model, u0: &[[f64; 3]]) -> f64 {
    let n = model.num_nodes();
    let mut ws = model.workspace();
    let mut f0 = vec![[0.0; 3]; n];
    let mut f1 = vec![[0.0; 3]; n];
    model.internal_forces_into(u0, &mut ws, &mut f0);
    let mut rng = Lcg(11);
    let mut v: Vec<[f64; 3]> = (0..n).map(|_| [rng.next(), rng.next(), rng.next()]).collect();
    let mut lambda = 0.0;
    for _ in 0..400 {
        let norm = v.iter().flatten().map(|x| x * x).sum::<f64>().sqrt();
        let eps = 1e-7 / norm;
        let up: Vec<[f64; 3]> =
            u0.iter().zip(&v).map(|(a, b)| [a[0] + eps * b[0], a[1] + eps * b[1], a[2] + eps * b[2]]).collect();
        model.internal_forces_into(&up, &mut ws, &mut f1);
        let w: Vec<[f64; 3]> =
            (0..n).map(|i| std::array::from_fn(|d| (f1[i][d] - f0[i][d]) / eps / model.mass[i])).collect();
        // Rayleigh quotient in the M-inner product (M⁻¹K is M-symmetric).
        let num: f64 = (0..n).map(|i| model.mass[i] * (0..3).map(|d| v[i][d] * w[i][d]).sum::<f64>()).sum();
        let den: f64 = (0..n).map(|i| model.mass[i] * (0..3).map(|d| v[i][d] * v[i][d]).sum::<f64>()).sum();
        lambda = num / den;
        let wn = w.iter().flatten().map(|x| x * x).sum::<f64>().sqrt();
        v = w.iter().map(|x| [x[0] / wn, x[1] / wn, x[2] / wn]).collect();
    }
    lambda
}

/// Lateral stretch λt of the homogeneous uniaxial state of the decoupled neo-Hookean material
/// (zero lateral stress) for an axial stretch λ1, and the axial first Piola–Kirchhoff stress.
pub fn uniaxial_neo_hookean(mu: f64, kappa: f64, l1: f64) -> (f64, f64) {
    let p = |l1: f64, lt: f64, own: f64| {
        let j = l1 * lt * lt;
        let tr_c = l1 * l1 + 2.0 * lt * lt;
        mu * j.powf(-2.0 / 3.0) * (own - tr_c / (3.0 * own)) + kappa * (j - 1.0) * j / own
    };
    // bisection on P_22(λt) = 0, monotone increasing in λt
    let (mut a, mut b) = (0.2, 2.0);
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if p(l1, m, m) > 0.0 {
            b = m
        } else {
            a = m
        }
    }
    let lt = 0.5 * (a + b);
    (lt, p(l1, lt, l1))
}

/// A cube of n³ hex8 with roller supports on the faces x = 0, y = 0, z = 0 and the face x = l
/// pulled to the stretch λ1 with the 3-4-5 curve: the homogeneous uniaxial state of
/// [`uniaxial_neo_hookean`]. Loaded set "pulled".
pub fn roller_block(n: usize, l: f64, stretch: f64, duration: f64) -> (tled::mesh::Mesh, Constraints, Vec<LoadedSet>) {
    let mesh = box_hex8([0.0; 3], [l, l, l], [n, n, n]);
    let mut cons = Constraints::default();
    let mut pulled = Vec::new();
    for (i, x) in mesh.nodes.iter().enumerate() {
        for d in 0..3 {
            if x[d].abs() < 1e-12 {
                cons.push(i, d, 0.0, Curve::Constant);
            }
        }
        if (x[0] - l).abs() < 1e-12 {
            cons.push(i, 0, (stretch - 1.0) * l, Curve::Smooth345 { duration });
            pulled.push(i);
        }
    }
    (mesh, cons, vec![LoadedSet { name: "pulled".into(), nodes: pulled }])
}

/// A model of one block of `formulation` over all cells of its kind in `mesh`.
pub fn single_model(
    mesh: &Mesh,
    formulation: tled::element::Formulation,
    material: MaterialSpec,
    cons: Constraints,
    loaded: Vec<LoadedSet>,
) -> Model {
    let kind = formulation.cell_kind();
    let conn: Vec<usize> = mesh.blocks.iter().filter(|b| b.kind == kind).flat_map(|b| b.conn.iter().copied()).collect();
    sets_model(mesh, &[(formulation, material, conn)], cons, loaded)
}

/// A model of several blocks sharing the mesh's nodes: (formulation, material, flat connectivity).
/// Hourglass control κ = 0.075 for hex8_ui blocks.
pub fn sets_model(
    mesh: &Mesh,
    sets: &[(tled::element::Formulation, MaterialSpec, Vec<usize>)],
    cons: Constraints,
    loaded: Vec<LoadedSet>,
) -> Model {
    let mut blocks = Vec::new();
    let mut first = 0;
    for (k, (f, m, conn)) in sets.iter().enumerate() {
        let b = Block::new(*f, &format!("set{k}"), &mesh.nodes, conn, *m, 0.075, first, FileIds::default())
            .expect("valid mesh");
        first += b.len();
        blocks.push(b);
    }
    Model::new(mesh.nodes.clone(), blocks, cons, loaded)
}

/// Cells of `mesh` of `kind` whose centroid satisfies `pick`, as flat connectivity.
pub fn cells_where(mesh: &Mesh, kind: tled::mesh::CellKind, pick: impl Fn([f64; 3]) -> bool) -> Vec<usize> {
    let mut out = Vec::new();
    for b in mesh.blocks.iter().filter(|b| b.kind == kind) {
        for ci in 0..b.len() {
            let cell = b.cell(ci);
            let mut c = [0.0; 3];
            for &n in cell {
                for d in 0..3 {
                    c[d] += mesh.nodes[n][d] / cell.len() as f64;
                }
            }
            if pick(c) {
                out.extend_from_slice(cell);
            }
        }
    }
    out
}

/// Split the hexes of `mesh` whose centroid satisfies `pick` into 6 tets each
/// (`generate::KUHN_SPLIT`), keep the others: a mixed hex/tet mesh sharing all nodes.
pub fn split_where(mesh: &Mesh, pick: impl Fn([f64; 3]) -> bool) -> Mesh {
    use tled::mesh::{CellBlock, CellKind};
    let (mut hex, mut tet) = (Vec::new(), Vec::new());
    for b in mesh.blocks.iter().filter(|b| b.kind == CellKind::Hex8) {
        for ci in 0..b.len() {
            let cell = b.cell(ci);
            let mut c = [0.0; 3];
            for &n in cell {
                for d in 0..3 {
                    c[d] += mesh.nodes[n][d] / 8.0;
                }
            }
            if pick(c) {
                for t in tled::mesh::generate::KUHN_SPLIT {
                    tet.extend(t.iter().map(|&a| cell[a]));
                }
            } else {
                hex.extend_from_slice(cell);
            }
        }
    }
    let mut out = Mesh { nodes: mesh.nodes.clone(), ..Default::default() };
    for (kind, conn) in [(CellKind::Hex8, hex), (CellKind::Tet4, tet)] {
        if !conn.is_empty() {
            let n = conn.len() / kind.nodes_per_cell();
            out.blocks.push(CellBlock { kind, conn, tags: vec![0; n], ids: Vec::new() });
        }
    }
    out
}

/// Roller supports on the faces x = 0, y = 0, z = 0 of the cube [0, l]³ and the face x = l pulled
/// to the stretch λ1 (3-4-5 curve): [`roller_block`]'s conditions for any mesh of the cube.
pub fn roller_conditions(mesh: &Mesh, l: f64, stretch: f64, duration: f64) -> (Constraints, Vec<LoadedSet>) {
    let mut cons = Constraints::default();
    let mut pulled = Vec::new();
    for (i, x) in mesh.nodes.iter().enumerate() {
        for d in 0..3 {
            if x[d].abs() < 1e-12 {
                cons.push(i, d, 0.0, Curve::Constant);
            }
        }
        if (x[0] - l).abs() < 1e-12 {
            cons.push(i, 0, (stretch - 1.0) * l, Curve::Smooth345 { duration });
            pulled.push(i);
        }
    }
    (cons, vec![LoadedSet { name: "pulled".into(), nodes: pulled }])
}

/// Internal forces of a model at `u` (a fresh workspace).
pub fn forces(model: &Model, u: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let mut ws = model.workspace();
    let mut f = vec![[0.0; 3]; model.num_nodes()];
    assert!(model.internal_forces_into(u, &mut ws, &mut f).ok(), "an element inverted");
    f
}

/// A 12³ hex8 cube (edge 0.1 m, neo-Hookean ν = 0.49, κ_HG 0.075), bottom fixed, top sheared
/// and compressed by 1 cm along a 3-4-5 ramp of `duration`: big enough for several element and
/// node chunks (the 1- versus 2-thread determinism tests).
pub fn sheared_cube_model(duration: f64) -> Model {
    let l = 0.1;
    let mesh = box_hex8([0.0; 3], [l, l, l], [12, 12, 12]);
    let mut cons = Constraints::default();
    for (i, x) in mesh.nodes.iter().enumerate() {
        if x[2].abs() < 1e-12 {
            for d in 0..3 {
                cons.push(i, d, 0.0, Curve::Constant);
            }
        } else if (x[2] - l).abs() < 1e-12 {
            cons.push(i, 0, 0.01, Curve::Smooth345 { duration });
            cons.push(i, 2, -0.01, Curve::Smooth345 { duration });
        }
    }
    let model = hex_model(&mesh, neo(brain(0.49)), 0.075, cons, vec![]);
    assert!(model.blocks[0].num_chunks() > 1 && model.num_nodes() > tled::model::NODE_CHUNK);
    model
}
