//! The element force kernels against plain reference implementations (the formulas of each
//! element module written out with nalgebra, one element at a time), and their determinism:
//! bit-identical on 1 and 2 threads and between the portable and the wide-vector builds.

use crate::common::*;
use nalgebra::{Matrix3, Vector3};
use tled::element::{hex8::Hex8Ui, hex8_full::Hex8Full, hex8_ps::Hex8Ps, tet4::Tet4, Block, ElementBlock, Formulation};
use tled::material::{cofactor, Material, NeoHookean, StVenantKirchhoff};
use tled::mesh::generate::{box_hex8, hex_to_tet};
use tled::model::{Constraints, Model};

/// A distorted 12×10×8 block of `formulation` (tets: 6 per hex) with a non-trivial u.
fn setup(formulation: Formulation, svk_law: bool) -> (Model, Vec<[f64; 3]>) {
    let mut mesh = box_hex8([0.0; 3], [0.06, 0.05, 0.04], [12, 10, 8]);
    distort_interior(&mut mesh, 0.005, 0.15, 7);
    if formulation.cell_kind() == tled::mesh::CellKind::Tet4 {
        mesh = hex_to_tet(&mesh);
    }
    let m = if svk_law { svk(brain(0.45)) } else { neo(brain(0.45)) };
    let block = Block::from_mesh(formulation, "body", &mesh, m, 0.075).expect("valid mesh");
    let model = Model::new(mesh.nodes.clone(), vec![block], Constraints::default(), vec![]);
    let mut rng = Lcg(11);
    let u = mesh
        .nodes
        .iter()
        .map(|x| {
            let r = [rng.next(), rng.next(), rng.next()];
            [0.1 * x[1] + 2e-4 * r[0], -0.05 * x[2] + 2e-4 * r[1], 0.08 * x[0] + 2e-4 * r[2]]
        })
        .collect();
    (model, u)
}

fn slots(model: &Model, u: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let mut ws = model.workspace();
    let mut f = vec![[0.0; 3]; model.num_nodes()];
    assert!(model.internal_forces_into(u, &mut ws, &mut f).ok());
    ws.slots
}

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(f)
}

fn v(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn grad(u: &[Vector3<f64>], g: &[Vector3<f64>]) -> Matrix3<f64> {
    Matrix3::identity() + u.iter().zip(g).map(|(ua, ga)| ua * ga.transpose()).sum::<Matrix3<f64>>()
}

/// Reference forces of every element, NODES per element, as the element modules define them.
fn reference<M: Material + std::fmt::Debug>(model: &Model, u: &[[f64; 3]]) -> Vec<Vector3<f64>> {
    let b = &model.blocks[0];
    let mut out = Vec::new();
    if let Some(h) = b.downcast::<Hex8Ui, M>() {
        for (c, p) in h.conn.iter().zip(&h.pre) {
            let ue: Vec<_> = c.iter().map(|&n| v(u[n as usize])).collect();
            let g: Vec<_> = p.dhdx().iter().map(|&d| v(d)).collect();
            let pk = h.material.pk1(&grad(&ue, &g));
            let gamma = p.gamma();
            for a in 0..8 {
                let mut f = pk * g[a] * p.v0;
                for al in 0..4 {
                    let q: Vector3<f64> = (0..8).map(|bn| ue[bn] * gamma[bn][al]).sum();
                    f += q * (p.k_hg * gamma[a][al]);
                }
                out.push(f);
            }
        }
    } else if let Some(h) = b.downcast::<Hex8Full, M>() {
        for (c, p) in h.conn.iter().zip(&h.pre) {
            let ue: Vec<_> = c.iter().map(|&n| v(u[n as usize])).collect();
            let fs: Vec<_> = (0..8).map(|g| grad(&ue, &p.gradients(g).map(v))).collect();
            let jbar = (0..8).map(|g| p.w[g] * fs[g].determinant()).sum::<f64>() / p.v0;
            let mut f = [Vector3::zeros(); 8];
            for (g, fg) in fs.iter().enumerate() {
                let ph = h.material.pk1(fg)
                    + cofactor(fg) * (h.material.pressure(jbar) - h.material.pressure(fg.determinant()));
                for (a, d) in p.gradients(g).iter().enumerate() {
                    f[a] += ph * v(*d) * p.w[g];
                }
            }
            out.extend(f);
        }
    } else if let Some(h) = b.downcast::<Hex8Ps, M>() {
        // f_a = (V0 P − Σ_α t_α ⊗ q̃_α) b_a + Σ_α γ_aα t_α, t_α = F⁻ᵀ R0 ∂W_s/∂q̂_α,
        // q̃_α = F⁻¹ Σ_a γ_aα u_a, q̂_α = R0ᵀ q̃_α, W_s the quadratic form of the module docs.
        for (c, p) in h.conn.iter().zip(&h.pre) {
            let ue: Vec<_> = c.iter().map(|&n| v(u[n as usize])).collect();
            let g: Vec<_> = (0..8).map(|a| Vector3::new(p.dh[0][a], p.dh[1][a], p.dh[2][a])).collect();
            let gamma = p.gamma_rows();
            let k = h.kernel.stiffness(p);
            let f = grad(&ue, &g);
            let finv = f.try_inverse().expect("invertible F");
            let qt: Vec<Vector3<f64>> =
                (0..4).map(|al| finv * (0..8).map(|a| ue[a] * gamma[al][a]).sum::<Vector3<f64>>()).collect();
            let qh: Vec<Vector3<f64>> = qt.iter().map(|q| p.r0.transpose() * q).collect();
            let mut gs = vec![Vector3::zeros(); 4];
            for ax in 0..3 {
                let (j, l) = ((ax + 1) % 3, (ax + 2) % 3);
                let [ca, cb, cc] = k.bend[ax];
                gs[l][j] = ca * qh[l][j] + cc * qh[j][l];
                gs[j][l] = cb * qh[j][l] + cc * qh[l][j];
            }
            for al in 0..3 {
                gs[al][al] = k.twist[al] * qh[al][al];
            }
            for i in 0..3 {
                gs[3][i] = k.warp[i] * qh[3][i];
            }
            let t: Vec<Vector3<f64>> = gs.iter().map(|s| finv.transpose() * (p.r0 * s)).collect();
            let mut ptot = h.material.pk1(&f) * p.v0;
            for al in 0..4 {
                ptot -= t[al] * qt[al].transpose();
            }
            for a in 0..8 {
                out.push(ptot * g[a] + (0..4).map(|al| t[al] * gamma[al][a]).sum::<Vector3<f64>>());
            }
        }
    } else if let Some(t) = b.downcast::<Tet4, M>() {
        let n = model.num_nodes();
        // Nodal averages written out: J_a = Σ V0 J / Σ V0 (ANP), p_a = Σ V0 p / Σ V0 (IANP),
        // e_a = Σ V0 √κ (J − 1) / Σ V0 (VANP).
        let fs: Vec<_> = t
            .conn
            .iter()
            .zip(&t.pre)
            .map(|(c, p)| {
                let ue: Vec<_> = c.iter().map(|&i| v(u[i as usize])).collect();
                grad(&ue, &p.gradients().map(v))
            })
            .collect();
        let (mut num, mut den) = (vec![0.0; n], vec![0.0; n]);
        use tled::element::tet4::Volumetric;
        let root = t.material.bulk_modulus().sqrt();
        let value = |j: f64| match t.kernel.volumetric {
            Volumetric::NodalPressure => t.material.pressure(j),
            Volumetric::NodalStrain => root * (j - 1.0),
            _ => j,
        };
        for ((c, p), f) in t.conn.iter().zip(&t.pre).zip(&fs) {
            let j = f.determinant();
            for &i in c {
                num[i as usize] += p.v0 * value(j);
                den[i as usize] += p.v0;
            }
        }
        for ((c, p), f) in t.conn.iter().zip(&t.pre).zip(&fs) {
            let mut pk = t.material.pk1(f);
            if t.kernel.volumetric != Volumetric::Element {
                let mean = c.iter().map(|&i| num[i as usize] / den[i as usize]).sum::<f64>() / 4.0;
                let jt = match t.kernel.volumetric {
                    Volumetric::NodalPressure => mean / t.material.bulk_modulus() + 1.0,
                    Volumetric::NodalStrain => mean / root + 1.0,
                    _ => mean,
                };
                pk += cofactor(f) * (t.material.pressure(jt) - t.material.pressure(f.determinant()));
            }
            out.extend(p.gradients().iter().map(|&g| pk * v(g) * p.v0));
        }
    } else {
        panic!("no reference for {}", b.formulation().name());
    }
    out
}

#[test]
fn kernels_match_the_reference_formulas() {
    for (name, f) in Formulation::ALL {
        for svk_law in [false, true] {
            let (model, u) = setup(f, svk_law);
            let got = slots(&model, &u);
            let want =
                if svk_law { reference::<StVenantKirchhoff>(&model, &u) } else { reference::<NeoHookean>(&model, &u) };
            assert_eq!(got.len(), want.len());
            let scale = want.iter().map(|w| w.norm()).fold(0.0, f64::max);
            let worst = got.iter().zip(&want).map(|(g, w)| (v(*g) - w).norm()).fold(0.0, f64::max) / scale;
            eprintln!("{name} svk={svk_law}: max |f − f_ref| / max |f_ref| = {worst:.2e}");
            assert!(scale > 0.0 && worst < 1e-13, "{name} svk={svk_law}: {worst:e}");
        }
    }
}

/// Forces and the element check (smallest J and its element) of every element. The wide-vector
/// build of hex8_ui is explicit AVX2 code, the portable one plain Rust: both laws, so that the
/// material's lane form (neo-Hookean) and the default one (Saint Venant–Kirchhoff) are covered.
#[test]
fn kernels_are_bit_identical_on_1_and_2_threads_and_both_builds() {
    for (name, f) in Formulation::ALL {
        for svk_law in [false, true] {
            let (model, u) = setup(f, svk_law);
            assert!(model.blocks[0].num_chunks() > 1, "{name}: the test needs several chunks");
            let run = || {
                let mut ws = model.workspace();
                let mut f = vec![[0.0; 3]; model.num_nodes()];
                let check = model.internal_forces_into(&u, &mut ws, &mut f);
                assert!(check.ok());
                (ws.slots, check.min_j.to_bits(), check.element)
            };
            let one = in_pool(1, run);
            let two = in_pool(2, run);
            tled::element::set_wide_vectors(false);
            let portable = in_pool(2, run);
            tled::element::set_wide_vectors(true);
            let bits = |s: &(Vec<[f64; 3]>, u64, usize)| {
                (s.0.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>(), s.1, s.2)
            };
            assert!(bits(&one) == bits(&two), "{name} svk={svk_law}: 1 vs 2 threads differ");
            assert!(
                bits(&one) == bits(&portable),
                "{name} svk={svk_law}: the portable and the wide-vector builds differ"
            );
        }
    }
}

/// The block layer is generic: a block built directly as `ElementBlock<K, M>` behaves as the
/// registered one.
#[test]
fn element_block_built_directly_matches_the_registry() {
    let (model, u) = setup(Formulation::Tet4, false);
    let b = model.blocks[0].downcast::<Tet4, NeoHookean>().expect("tet4 with neo-Hookean");
    let conn: Vec<usize> = b.conn.iter().flatten().map(|&n| n as usize).collect();
    let direct =
        ElementBlock::new(b.kernel, b.material, b.spec, "direct", &model.nodes, &conn, 0, Default::default()).unwrap();
    assert_eq!(direct.pre, b.pre);
    use tled::element::ElementOps;
    assert_eq!(direct.energies(&u, &[]), model.blocks[0].energies(&u, &[]));
}

/// The tet4 kernels, hex8_ps and hex8_ui's AVX2 kernel take the elements in groups of 8 and evaluate the
/// stress of a group with the elements as lanes: an element's forces must not depend on its
/// place in a group or on the group being full. The same elements in another order (rotated by
/// 3, the first 2 left out, so each lands 5 lanes over and the block ends mid-group) give each
/// element the same forces, bit for bit, for every tet formulation and hex8_ui and both laws (the
/// averaged ones with the same nodal values: they are per node, so independent of the element
/// order).
#[test]
fn grouped_forces_do_not_depend_on_the_place_in_a_group() {
    let grouped = |f: Formulation| {
        f.cell_kind() == tled::mesh::CellKind::Tet4 || f == Formulation::Hex8Ui || f == Formulation::Hex8Ps
    };
    for (name, f) in Formulation::ALL.into_iter().filter(|(_, f)| grouped(*f)) {
        for svk_law in [false, true] {
            let (model, u) = setup(f, svk_law);
            let b = &model.blocks[0];
            let nodal: Vec<f64> = if b.nodal_average().is_some() {
                (0..model.num_nodes()).map(|n| 1.0 + 0.01 * (n as f64).sin()).collect()
            } else {
                vec![]
            };
            let nodes = b.nodes_per_element();
            let forces = |block: &Block| {
                let mut slots = vec![[0.0; 3]; block.len() * nodes];
                let mut checks = vec![tled::element::ElementCheck::NONE; block.num_chunks()];
                assert!(block.forces_into(&u, &nodal, &mut slots, &mut checks).ok());
                slots
            };
            let all = forces(b);
            let n = b.len();
            assert!((n - 2) % 8 != 0, "{name}: the subset must end mid-group");
            let order: Vec<usize> = (0..n).map(|k| (k + 3) % n).skip(2).collect();
            let conn: Vec<usize> = order.iter().flat_map(|&e| b.element_nodes(e).iter().map(|&i| i as usize)).collect();
            let moved =
                Block::new(f, "moved", &model.nodes, &conn, *b.material(), 0.075, 0, Default::default()).unwrap();
            let got = forces(&moved);
            for (k, &e) in order.iter().enumerate() {
                for a in 0..nodes {
                    let (x, y) = (got[nodes * k + a], all[nodes * e + a]);
                    assert!(
                        x.iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits()),
                        "{name} svk={svk_law}: element {e} node {a} in lane {} (was {}): {x:?} vs {y:?}",
                        k % 8,
                        e % 8
                    );
                }
            }
        }
    }
}

/// The per-node gather with and without its software prefetch (taken on large models,
/// `model::PREFETCH_SLOT_BYTES`) gives the same forces bit for bit, on 1 and 2 threads, and
/// they are the sums of each node's element forces. A block of more than one node chunk
/// (3,315 nodes), so that the prefetch runs up to chunk ends and the model's end.
#[test]
fn gather_with_prefetch_gives_the_same_forces() {
    let mut mesh = box_hex8([0.0; 3], [0.08, 0.07, 0.06], [16, 14, 12]);
    distort_interior(&mut mesh, 0.005, 0.15, 3);
    for f in [Formulation::Hex8Ui, Formulation::Tet4] {
        let mesh = if f == Formulation::Tet4 { hex_to_tet(&mesh) } else { mesh.clone() };
        let block = Block::from_mesh(f, "body", &mesh, neo(brain(0.45)), 0.075).expect("valid mesh");
        let model = Model::new(mesh.nodes.clone(), vec![block], Constraints::default(), vec![]);
        assert!(model.num_nodes() > tled::model::NODE_CHUNK, "the test needs several node chunks");
        let u: Vec<[f64; 3]> =
            mesh.nodes.iter().map(|x| [0.1 * x[1], -0.05 * x[2] + 0.02 * x[0], 0.08 * x[0]]).collect();
        let s = slots(&model, &u);
        let gather = |prefetch: bool| {
            let mut f = vec![[0.0; 3]; model.num_nodes()];
            model.gather_with(&s, &mut f, prefetch);
            f.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>()
        };
        let plain = in_pool(1, || gather(false));
        assert!(in_pool(1, || gather(true)) == plain, "{f:?}: the prefetching gather differs on 1 thread");
        assert!(in_pool(2, || gather(true)) == plain, "{f:?}: the prefetching gather differs on 2 threads");
        // Against the element-by-element sums (any order: to round-off).
        let b = &model.blocks[0];
        let nodes = b.nodes_per_element();
        let mut sum = vec![[0.0f64; 3]; model.num_nodes()];
        let mut scale = 0.0f64;
        for e in 0..b.len() {
            for (a, &n) in b.element_nodes(e).iter().enumerate() {
                for d in 0..3 {
                    sum[n as usize][d] += s[nodes * e + a][d];
                    scale = scale.max(s[nodes * e + a][d].abs());
                }
            }
        }
        let worst = plain
            .chunks(3)
            .zip(&sum)
            .map(|(g, r)| (0..3).map(|d| (f64::from_bits(g[d]) - r[d]).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        assert!(
            scale > 0.0 && worst <= 1e-12 * scale,
            "{f:?}: gathered forces off the element sums by {worst:e} (scale {scale:e})"
        );
    }
}
