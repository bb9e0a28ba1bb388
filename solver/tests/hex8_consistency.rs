//! Consistency tests of the under-integrated hex8 with hourglass control: patch test on a
//! distorted mesh, rigid rotation, and the conservativeness of the critical time step.

use crate::common::*;

use nalgebra::{Matrix3, Rotation3, Vector3};
use tled::element::hex8::{centre_point_gradient, uniform_gradient, Hex8Pre};
use tled::mesh::generate::box_hex8;
use tled::model::Constraints;

fn linear_field(a: &Matrix3<f64>, b: [f64; 3], x: &[f64; 3]) -> [f64; 3] {
    let v = a * Vector3::new(x[0], x[1], x[2]);
    [v[0] + b[0], v[1] + b[1], v[2] + b[2]]
}

#[test]
fn patch_test_distorted_mesh_constant_strain_and_zero_interior_force() {
    let mut mesh = box_hex8([0.0; 3], [0.1, 0.1, 0.1], [4, 4, 4]);
    distort_interior(&mut mesh, 0.025, 0.3, 7);
    let model = hex_model(&mesh, neo(brain(0.49)), 0.1, Constraints::default(), vec![]);
    let a = Matrix3::new(0.05, 0.02, -0.01, 0.01, -0.03, 0.04, 0.02, 0.01, 0.06);
    let u: Vec<[f64; 3]> = mesh.nodes.iter().map(|x| linear_field(&a, [0.001, -0.002, 0.003], x)).collect();
    let mut ws = model.workspace();
    let mut f = vec![[0.0; 3]; mesh.num_nodes()];
    let check = model.internal_forces_into(&u, &mut ws, &mut f);
    assert!(check.ok());
    // Constant strain: J of every element equals det(I + A).
    let (j, _) = model.element_fields(&u);
    let j_exact = (Matrix3::identity() + a).determinant();
    for je in &j {
        assert!((je - j_exact).abs() < 1e-12, "J = {je}, exact {j_exact}");
    }
    // Zero residual at interior nodes, relative to the boundary nodal forces.
    let (lo, hi) = mesh.bounds();
    let scale = f.iter().map(|v| v.iter().map(|c| c.abs()).fold(0.0, f64::max)).fold(0.0, f64::max);
    assert!(scale > 0.0);
    let mut worst: f64 = 0.0;
    for (x, fi) in mesh.nodes.iter().zip(&f) {
        if !is_boundary(x, lo, hi) {
            worst = worst.max(fi.iter().map(|c| c.abs()).fold(0.0, f64::max));
        }
    }
    assert!(worst < 1e-10 * scale, "interior residual {worst:e} vs boundary force {scale:e}");
    // and the hourglass energy of a linear field is zero
    let en = model.energies(&u);
    assert!(en.hourglass.abs() < 1e-14 * en.strain, "hourglass energy {:e}", en.hourglass);
}

#[test]
fn centre_point_gradient_fails_patch_test_on_distorted_hex() {
    // Why the uniform gradient is used (module docs of element::hex8): on a non-parallelepiped
    // hex, V0·∂h/∂X at the centre differs from the exact ∫∂h/∂X dV.
    let mut x: [[f64; 3]; 8] = std::array::from_fn(|a| {
        let n = tled::mesh::HEX8_NATURAL[a];
        [0.5 * (n[0] + 1.0), 0.5 * (n[1] + 1.0), 0.5 * (n[2] + 1.0)]
    });
    x[6] = [1.3, 1.2, 1.4];
    let (b_mean, v) = uniform_gradient(&x).unwrap();
    let (b_ctr, v8) = centre_point_gradient(&x);
    let diff: f64 = (0..8)
        .flat_map(|a| (0..3).map(move |i| (a, i)))
        .map(|(a, i)| (b_mean[a][i] * v - b_ctr[a][i] * v8).abs())
        .sum();
    assert!(diff > 1e-3, "centre-point and uniform gradient coincide ({diff:e}) — test is not probing a distorted hex");
    // For a parallelepiped they coincide, as the spec's V0 = 8 det J0 assumes.
    let y: [[f64; 3]; 8] = std::array::from_fn(|a| {
        let n = tled::mesh::HEX8_NATURAL[a];
        [n[0] + 0.3 * n[1], n[1] + 0.2 * n[2], 1.5 * n[2]]
    });
    let (bm, vm) = uniform_gradient(&y).unwrap();
    let (bc, vc) = centre_point_gradient(&y);
    assert!((vm - vc).abs() < 1e-12 * vm);
    for a in 0..8 {
        for i in 0..3 {
            assert!((bm[a][i] - bc[a][i]).abs() < 1e-12);
        }
    }
}

#[test]
fn rigid_rotation_by_90_degrees_gives_zero_stress_and_force() {
    let mut mesh = box_hex8([0.0; 3], [0.1, 0.2, 0.3], [3, 4, 5]);
    distort_interior(&mut mesh, 0.03, 0.25, 3);
    let model = hex_model(&mesh, neo(brain(0.49)), 0.1, Constraints::default(), vec![]);
    for r in [
        Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
        Rotation3::from_euler_angles(0.3, -1.1, 2.0),
    ] {
        let u: Vec<[f64; 3]> = mesh
            .nodes
            .iter()
            .map(|x| {
                let y = r * Vector3::new(x[0], x[1], x[2]);
                [y[0] - x[0] + 0.5, y[1] - x[1], y[2] - x[2]]
            })
            .collect();
        let mut ws = model.workspace();
        let mut f = vec![[0.0; 3]; mesh.num_nodes()];
        assert!(model.internal_forces_into(&u, &mut ws, &mut f).ok());
        let fmax = f.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
        // Scale: the force of a 1 % strain on the same mesh.
        let e = brain(0.49);
        let typical = e.youngs_modulus * 0.01 * 0.03 * 0.03;
        // The hourglass term is linear in u, so a large rotation makes small hourglass forces
        // on distorted elements: allow them at 1e-2 of a 1 % strain force. Without distortion it is
        // round-off (checked below).
        assert!(fmax < 1e-2 * typical, "rotation force {fmax:e} vs typical {typical:e}");
        let (j, vm) = model.element_fields(&u);
        for (je, s) in j.iter().zip(&vm) {
            assert!((je - 1.0).abs() < 1e-12);
            assert!(s.abs() < 1e-9 * e.youngs_modulus, "von Mises {s:e}");
        }
    }
    // Undistorted mesh: exact zero force (to round-off) under a 90° rotation, hourglass included.
    let mesh = box_hex8([0.0; 3], [0.1, 0.2, 0.3], [3, 4, 5]);
    let model = hex_model(&mesh, neo(brain(0.49)), 0.1, Constraints::default(), vec![]);
    let r = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
    let u: Vec<[f64; 3]> = mesh
        .nodes
        .iter()
        .map(|x| {
            let y = r * Vector3::new(x[0], x[1], x[2]);
            [y[0] - x[0], y[1] - x[1], y[2] - x[2]]
        })
        .collect();
    let mut ws = model.workspace();
    let mut f = vec![[0.0; 3]; mesh.num_nodes()];
    model.internal_forces_into(&u, &mut ws, &mut f);
    let fmax = f.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
    assert!(fmax < 1e-10, "force {fmax:e}");
}

#[test]
fn courant_length_is_conservative() {
    // The free, undeformed mesh: Δt_cr from the element bound must satisfy Δt_cr ≤ 2/ω_max.
    for (nu, kappa, distort) in [(0.49, 0.075, 0.0), (0.3, 0.0, 0.0), (0.45, 0.1, 0.2), (0.499, 0.05, 0.0)] {
        let mut mesh = box_hex8([0.0; 3], [0.08, 0.08, 0.08], [4, 4, 4]);
        if distort > 0.0 {
            distort_interior(&mut mesh, 0.02, distort, 5);
        }
        let model = hex_model(&mesh, neo(brain(nu)), kappa, Constraints::default(), vec![]);
        let u0 = vec![[0.0; 3]; mesh.num_nodes()];
        let lam = max_eigenvalue(&model, &u0);
        let dt_exact = 2.0 / lam.sqrt();
        let (dt_cr, _) = model.critical_dt();
        eprintln!("ν={nu} κ={kappa} distort={distort}: Δt_cr/(2/ω_max) = {:.3}", dt_cr / dt_exact);
        assert!(dt_cr <= dt_exact * (1.0 + 1e-6), "ν={nu} κ={kappa}: Δt_cr {dt_cr:e} > 2/ω_max {dt_exact:e}");
        // and not wastefully small
        assert!(dt_cr > 0.5 * dt_exact, "ν={nu}: Δt_cr {dt_cr:e} ≪ 2/ω_max {dt_exact:e}");
        if nu == 0.49 {
            // V/A_max (= the edge h for a cube) would NOT be conservative here.
            let h = 0.02;
            let c = brain(nu).wave_speed();
            assert!(h / c > dt_exact, "expected the edge-length estimate to be unsafe for ν = 0.49");
        }
    }
}

#[test]
fn hourglass_stiffness_matches_formula() {
    let x: [[f64; 3]; 8] = std::array::from_fn(|a| {
        let n = tled::mesh::HEX8_NATURAL[a];
        [0.01 * (n[0] + 1.0), 0.015 * (n[1] + 1.0), 0.02 * (n[2] + 1.0)]
    });
    let e = brain(0.49);
    let p = Hex8Pre::new(&x, e.p_modulus(), 0.1).unwrap();
    let sum_sq: f64 = p.dhdx().iter().flatten().map(|v| v * v).sum();
    assert!((p.k_hg - 0.1 * e.p_modulus() * p.v0 * sum_sq / 8.0).abs() < 1e-15 * p.k_hg);
    assert!((p.v0 - 0.02 * 0.03 * 0.04).abs() < 1e-15);
    // γ is orthogonal to linear fields: Σ_a γ_aα X_a = 0, Σ_a γ_aα = 0.
    let g = p.gamma();
    for al in 0..4 {
        assert!((0..8).map(|a| g[a][al]).sum::<f64>().abs() < 1e-13);
        for i in 0..3 {
            assert!((0..8).map(|a| g[a][al] * x[a][i]).sum::<f64>().abs() < 1e-13);
        }
    }
}
