//! TLED integrator tests: homogeneous uniaxial stretch against the closed form, energy
//! conservation when undamped, the stable/unstable time step, determinism across thread counts.

use crate::common::*;

use tled::integrator::tled::{run, TimeStep, TledParams};
use tled::mesh::generate::box_hex8;
use tled::model::{Constraints, Curve, Model};

#[test]
fn homogeneous_uniaxial_stretch_matches_closed_form() {
    for (stretch, nu) in [(1.2, 0.49), (0.8, 0.45), (1.5, 0.49)] {
        let l = 0.1;
        let (mesh, cons, loaded) = roller_block(2, l, stretch, 1.0);
        let e = brain(nu);
        let model = hex_model(&mesh, neo(e), 0.075, cons, loaded);
        let params = TledParams { end_time: 5.0, damping: 20.0, ..Default::default() };
        let r = run(&model, &params, None).expect("stable run");
        let (lt, p11) = uniaxial_neo_hookean(e.mu(), e.kappa(), stretch);
        let corner = mesh.nodes.iter().position(|x| x.iter().all(|&v| (v - l).abs() < 1e-12)).unwrap();
        let uy = r.u[corner][1];
        let uy_exact = (lt - 1.0) * l;
        assert!((uy - uy_exact).abs() < 1e-6 * uy_exact.abs(), "λ1={stretch}: u_y {uy:e} vs {uy_exact:e}");
        let fx = r.reactions[0][0];
        let fx_exact = p11 * l * l;
        assert!((fx - fx_exact).abs() < 1e-5 * fx_exact.abs(), "λ1={stretch}: F_x {fx:e} vs {fx_exact:e}");
        assert!(r.final_energy.hourglass.abs() < 1e-12 * r.final_energy.strain);
    }
}

fn shaken_block(damping: f64) -> (Model, TledParams) {
    let l = 0.1;
    let mesh = box_hex8([0.0; 3], [l, l, l], [4, 4, 4]);
    let mut cons = Constraints::default();
    for (i, x) in mesh.nodes.iter().enumerate() {
        if x[2].abs() < 1e-12 {
            for d in 0..3 {
                cons.push(i, d, 0.0, Curve::Constant);
            }
        } else if (x[2] - l).abs() < 1e-12 {
            cons.push(i, 0, 0.01, Curve::Smooth345 { duration: 0.1 });
            cons.push(i, 1, 0.0, Curve::Constant);
            cons.push(i, 2, 0.0, Curve::Constant);
        }
    }
    let model = hex_model(&mesh, neo(brain(0.45)), 0.075, cons, vec![]);
    (model, TledParams { end_time: 1.0, damping, history_every: 1, ..Default::default() })
}

#[test]
fn undamped_vibration_conserves_energy() {
    let (model, params) = shaken_block(0.0);
    let r = run(&model, &params, None).unwrap();
    // After the load ramp (t > 0.1 s) the supports do no work: KE + SE must stay constant.
    let held: Vec<f64> = r.history.iter().filter(|s| s.time > 0.12).map(|s| s.kinetic + s.strain).collect();
    let mean = held.iter().sum::<f64>() / held.len() as f64;
    let dev = held.iter().map(|e| (e - mean).abs()).fold(0.0, f64::max);
    // Central differences conserve a shadow energy; the computed KE + SE oscillates by O((ωΔt)²)
    // of the energy in the highest excited modes, which a smooth load leaves small.
    assert!(dev < 5e-3 * mean, "energy drift {:.3e} of {mean:.3e}", dev / mean);
    // There is real vibration to conserve: kinetic energy is a sizeable share.
    let ke_max = r.history.iter().filter(|s| s.time > 0.12).map(|s| s.kinetic).fold(0.0, f64::max);
    assert!(ke_max > 0.1 * mean, "block does not vibrate: KE max {ke_max:e} vs E {mean:e}");
    // and the balance with the supports' work holds over the whole run
    let last = r.history.last().unwrap();
    assert!((last.kinetic + last.strain - last.external_work).abs() < 1e-2 * mean);
}

#[test]
fn damping_dissipates_energy_to_rest() {
    let (model, mut params) = shaken_block(30.0);
    params.end_time = 2.0;
    let r = run(&model, &params, None).unwrap();
    let last = r.history.last().unwrap();
    assert!(last.kinetic < 1e-12 * last.strain, "KE {:e} SE {:e}", last.kinetic, last.strain);
    assert!((last.strain + last.damping_dissipation - last.external_work).abs() < 2e-2 * last.external_work);
}

#[test]
fn time_step_at_0_9_critical_is_stable_and_1_5_is_stopped() {
    let (model, mut params) = shaken_block(0.0);
    let (dt_cr, _) = model.critical_dt();
    params.history_every = 0;
    params.end_time = 4000.0 * dt_cr;
    params.time_step = TimeStep::Explicit(0.9 * dt_cr);
    let r = run(&model, &params, None).expect("0.9 Δt_cr must be stable");
    assert!(r.u.iter().flatten().all(|v| v.abs() < 0.05));
    // 1.5 Δt_cr is refused up front ...
    params.time_step = TimeStep::Explicit(1.5 * dt_cr);
    let e = run(&model, &params, None).err().expect("expected the run to be stopped");
    assert!(e.mentions("above the stable limit") && e.mentions("solver.dt"), "{e}");
    // ... and when forced, the run is stopped with a diagnosis naming the time step. Δt_cr is the
    // element (Flanagan–Belytschko) bound, a guaranteed but conservative limit (the assembled
    // mesh's own limit 2/ω_max is ~1.5 Δt_cr here, see courant_length_is_conservative), so 1.5 Δt_cr
    // itself can still be stable: force 1.5 × the measured limit, which is 1.5 Δt_cr or more.
    let u0 = vec![[0.0; 3]; model.num_nodes()];
    let dt_true = 2.0 / max_eigenvalue(&model, &u0).sqrt();
    assert!(dt_true >= dt_cr);
    params.time_step = TimeStep::Explicit(1.5 * dt_true);
    params.allow_unstable_dt = true;
    let e = run(&model, &params, None).err().expect("expected the run to be stopped");
    assert!(e.mentions("run stopped at step") && e.mentions("time step too large"), "{e}");
}

#[test]
fn same_result_bit_for_bit_on_1_and_2_threads() {
    let model = sheared_cube_model(0.05);
    let params = TledParams { end_time: 0.2, damping: 5.0, ..Default::default() };
    let go = |t: usize| {
        rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap().install(|| run(&model, &params, None).unwrap())
    };
    let (a, b) = (go(1), go(2));
    assert!(a.steps > 100);
    for (x, y) in a.u.iter().flatten().zip(b.u.iter().flatten()) {
        assert_eq!(x.to_bits(), y.to_bits());
    }
    assert_eq!(a.final_energy.kinetic.to_bits(), b.final_energy.kinetic.to_bits());
}
