//! The structured ellipsoid generator (`mesh::generate::ellipsoid_hex8`): the reference's
//! counts, positive Jacobians, the volume against 4/3 π abc, a closed (watertight) boundary on
//! the ellipsoid.

use std::collections::HashMap;

use tled::mesh::generate::ellipsoid_hex8;
use tled::mesh::Mesh;

const AXES: [f64; 3] = [0.075, 0.06, 0.05];

/// Edges at each hex corner (VTK order) whose triple product is the corner Jacobian.
const CORNER_EDGES: [[usize; 3]; 8] =
    [[1, 3, 4], [2, 0, 5], [3, 1, 6], [0, 2, 7], [7, 5, 0], [4, 6, 1], [5, 7, 2], [6, 4, 3]];

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn triple(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0])
}
fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Smallest scaled corner Jacobian (triple product of the unit edge vectors) over the mesh.
fn min_scaled_jacobian(mesh: &Mesh) -> f64 {
    let b = &mesh.blocks[0];
    let mut worst = f64::INFINITY;
    for c in 0..b.len() {
        let cell = b.cell(c);
        for (a, e) in CORNER_EDGES.iter().enumerate() {
            let x = mesh.nodes[cell[a]];
            let v = e.map(|k| sub(mesh.nodes[cell[k]], x));
            worst = worst.min(triple(v[0], v[1], v[2]) / (norm(v[0]) * norm(v[1]) * norm(v[2])));
        }
    }
    worst
}

fn volume(mesh: &Mesh) -> f64 {
    let b = &mesh.blocks[0];
    (0..b.len())
        .map(|c| {
            let x: [[f64; 3]; 8] = std::array::from_fn(|a| mesh.nodes[b.cell(c)[a]]);
            tled::element::hex8::uniform_gradient(&x).expect("positive Jacobian at every Gauss point").1
        })
        .sum()
}

#[test]
fn reference_resolution_has_the_reference_counts() {
    let mesh = ellipsoid_hex8(AXES, 10, 2);
    assert_eq!(mesh.num_cells(), 2200);
    assert_eq!(mesh.num_nodes(), 2535);
}

#[test]
fn jacobians_are_positive_and_volume_converges() {
    let exact = 4.0 / 3.0 * std::f64::consts::PI * AXES.iter().product::<f64>();
    let mut errors = Vec::new();
    for (n, m) in [(5, 1), (10, 2), (20, 4)] {
        let mesh = ellipsoid_hex8(AXES, n, m);
        let sj = min_scaled_jacobian(&mesh);
        let v = volume(&mesh);
        let err = (exact - v) / exact;
        eprintln!(
            "n_core {n}, n_shell {m}: {} cells, min scaled Jacobian {sj:.3}, volume error {:.3} %",
            mesh.num_cells(),
            100.0 * err
        );
        assert!(sj > 0.2, "({n}, {m}): min scaled Jacobian {sj}");
        // Inscribed facets: the mesh volume is below the ellipsoid's.
        assert!(err > 0.0);
        errors.push(err);
    }
    assert!(errors[2] < 0.01, "fine-mesh volume error {:e}", errors[2]);
    // Second order in h: the error falls by about 4 per halving.
    assert!(errors[1] / errors[2] > 3.0 && errors[0] / errors[1] > 3.0, "{errors:?}");
    // The element precomputation accepts every cell.
    let mesh = ellipsoid_hex8(AXES, 10, 2);
    let e = tled::material::Elastic { youngs_modulus: 3000.0, poisson_ratio: 0.49, density: 1000.0 };
    let mat = tled::element::MaterialSpec {
        law: tled::element::MaterialLaw::NeoHookean(tled::material::NeoHookean::from_elastic(&e)),
        elastic: e,
    };
    tled::element::Block::from_mesh(tled::element::Formulation::Hex8Ui, "brain", &mesh, mat, 0.075)
        .expect("valid hex mesh");
}

#[test]
fn boundary_is_watertight_and_on_the_ellipsoid() {
    for (n, m) in [(3, 1), (10, 2)] {
        let mesh = ellipsoid_hex8(AXES, n, m);
        let b = &mesh.blocks[0];
        // Faces (VTK hex), counted by their sorted node sets.
        const FACES: [[usize; 4]; 6] =
            [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]];
        let mut faces: HashMap<[usize; 4], (usize, [usize; 4])> = HashMap::new();
        let mut used = vec![false; mesh.num_nodes()];
        for c in 0..b.len() {
            let cell = b.cell(c);
            for &v in cell {
                used[v] = true;
            }
            for f in FACES {
                let q = f.map(|a| cell[a]);
                let mut k = q;
                k.sort_unstable();
                faces.entry(k).or_insert((0, q)).0 += 1;
            }
        }
        assert!(used.iter().all(|&u| u), "unused nodes");
        assert!(faces.values().all(|(c, _)| *c <= 2), "a face shared by more than two cells");
        let boundary: Vec<[usize; 4]> = faces.values().filter(|(c, _)| *c == 1).map(|(_, q)| *q).collect();
        // Every boundary edge is shared by exactly two boundary faces, traversed in opposite
        // directions (closed, consistently oriented), and V − E + F = 2 (a sphere).
        let mut edges: HashMap<(usize, usize), i32> = HashMap::new();
        for q in &boundary {
            for a in 0..4 {
                let (p, r) = (q[a], q[(a + 1) % 4]);
                *edges.entry((p.min(r), p.max(r))).or_insert(0) += if p < r { 1 } else { -1 };
            }
        }
        let mut count: HashMap<(usize, usize), usize> = HashMap::new();
        for q in &boundary {
            for a in 0..4 {
                let (p, r) = (q[a], q[(a + 1) % 4]);
                *count.entry((p.min(r), p.max(r))).or_insert(0) += 1;
            }
        }
        assert!(count.values().all(|&c| c == 2), "open boundary edge");
        assert!(edges.values().all(|&s| s == 0), "inconsistently oriented boundary");
        let mut bnodes: Vec<usize> = boundary.iter().flatten().copied().collect();
        bnodes.sort_unstable();
        bnodes.dedup();
        let euler = bnodes.len() as i64 - count.len() as i64 + boundary.len() as i64;
        assert_eq!(euler, 2, "({n}, {m}): Euler characteristic {euler}");
        // The boundary is the "surface" node set, and it lies on the ellipsoid.
        assert_eq!(bnodes, mesh.node_sets["surface"]);
        for &v in &bnodes {
            let x = mesh.nodes[v];
            let r: f64 = (0..3).map(|d| (x[d] / AXES[d]).powi(2)).sum();
            assert!((r - 1.0).abs() < 1e-12, "surface node {v} at x²/a²+… = {r}");
        }
        // No two nodes coincide.
        let mut keys: Vec<[i64; 3]> = mesh.nodes.iter().map(|x| x.map(|v| (v * 1e9).round() as i64)).collect();
        keys.sort_unstable();
        assert!(keys.windows(2).all(|w| w[0] != w[1]), "duplicate nodes");
    }
}

#[test]
fn ellipsoid_case_converges_within_tolerance_and_adaptive_beats_fixed() {
    // cases/ellipsoid at the reference size: the DR result against its 100× tighter scene, and
    // the iterations against the fixed-parameter scene (A0 10× the adaptive one).
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../cases/ellipsoid/case.toml");
    let run = |scene: &str| {
        let case = tled::case::load(&p, Some(scene)).unwrap();
        let r = tled::integrator::dr::run(&case.model, &case.dr, None).unwrap();
        assert!(r.converged(), "{scene}: not converged");
        (case, r)
    };
    let (case, r) = run("reference");
    assert_eq!((case.model.num_elements(), case.model.num_nodes()), (2200, 2535));
    let (_, tight) = run("tight");
    let (_, fixed) = run("fixed_a0");
    let err = r.u.iter().zip(&tight.u).map(|(a, b)| norm(sub(*a, *b))).fold(0.0, f64::max);
    eprintln!(
        "ellipsoid: {} iterations (fixed A0: {}), estimate {:.2e} m, error against the tight run {err:.2e} m, top reaction {:.3} N",
        r.iterations, fixed.iterations, r.error_estimate, r.reactions[1][2]
    );
    assert!(err <= case.dr.tolerance, "error {err:e} above ε");
    assert!(fixed.iterations > 2 * r.iterations, "fixed {} vs adaptive {}", fixed.iterations, r.iterations);
    // Equilibrium: the reactions of the two caps balance.
    assert!((r.reactions[0][2] + r.reactions[1][2]).abs() < 1e-2 * r.reactions[1][2].abs());
}
