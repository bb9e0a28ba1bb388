//! GPU backend (solver::gpu) against the f64 CPU solvers, on whatever adapter wgpu finds (in CI:
//! lavapipe, Mesa's CPU Vulkan driver). Without an adapter the tests print a skip message and
//! pass, unless TLED_REQUIRE_GPU=1 (set by scripts/test.sh, which CI runs): then a missing
//! adapter is a failure.
#![cfg(feature = "gpu")]

use std::path::PathBuf;

use tled::gpu::Gpu;
use tled::mesh::FileIds;

fn case_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join("cases").join(name).join("case.toml")
}

fn gpu(test: &str) -> Option<Gpu> {
    match Gpu::new() {
        Ok(g) => {
            eprintln!("{test}: GPU adapter {}", g.describe());
            Some(g)
        }
        Err(e) => {
            if std::env::var("TLED_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("{test}: TLED_REQUIRE_GPU=1 but {e}");
            }
            eprintln!("SKIPPED {test}: {e}");
            None
        }
    }
}

fn max_diff(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter().zip(b).flat_map(|(x, y)| (0..3).map(move |d| (x[d] - y[d]).abs())).fold(0.0, f64::max)
}

#[test]
fn column_tled_matches_the_cpu() {
    let Some(gpu) = gpu("column_tled_matches_the_cpu") else { return };
    let case = tled::case::load(&case_path("column"), Some("tled")).expect("column case");
    let cpu = tled::integrator::tled::run(&case.model, &case.tled, None).expect("CPU run");
    let dev = tled::gpu::tled_run(&gpu, &case.model, &case.tled, None).expect("GPU run");
    assert_eq!(cpu.steps, dev.steps);
    // The imposed displacement: (0.5, 0, 0.3) m on the top face.
    let imposed = (0.5f64 * 0.5 + 0.3 * 0.3).sqrt();
    let rel = max_diff(&cpu.u, &dev.u) / imposed;
    eprintln!(
        "column: {} steps, max nodal |u_gpu − u_cpu| / |imposed| = {rel:.3e}; reactions cpu {:?} gpu {:?}",
        cpu.steps, cpu.reactions, dev.reactions
    );
    // Measured on lavapipe (llvmpipe, Mesa 22.3.6, 2026-12-12): 3.7e-7 (0.2 µm), reactions within
    // 4e-5. What remains is f32 round-off of the forces (the state itself is a compensated
    // pair, gpu/mod.rs). Bound: 1e-5 of the imposed displacement (6 µm), 27× the measurement so
    // another adapter's rounding (FMA contraction, other pow) passes, yet 50× below the plain-f32
    // update's 6.4e-4 (before the compensated state): a regression there fails this test.
    assert!(rel < 1e-5, "GPU vs CPU difference {rel:e} of the imposed displacement");
    for (c, g) in cpu.reactions.iter().zip(&dev.reactions) {
        let norm = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        let diff = ((c[0] - g[0]).powi(2) + (c[1] - g[1]).powi(2) + (c[2] - g[2]).powi(2)).sqrt();
        assert!(diff < 1e-3 * norm, "reaction {g:?} against the CPU's {c:?}");
    }
    let e_rel = (cpu.final_energy.strain - dev.final_energy.strain).abs() / cpu.final_energy.strain;
    assert!(e_rel < 1e-3, "final strain energy differs by {e_rel:e}");
}

/// The coarse ellipsoid indentation by DR (with `overrides` on the case) on the device against
/// the CPU's f64 solve: both converge, to the same displacement and about as many iterations.
fn coarse_ellipsoid_dr_parity(gpu: &Gpu, overrides: &[tled::case::Override], label: &str) {
    let case = tled::case::load_with(&case_path("ellipsoid"), Some("coarse"), overrides).expect("ellipsoid case");
    let cpu = tled::integrator::dr::run(&case.model, &case.dr, None).expect("CPU run");
    let dev = tled::gpu::dr_run(gpu, &case.model, &case.dr, None).expect("GPU run");
    assert!(cpu.converged() && dev.converged(), "both converge (cpu {:?}, gpu {:?})", cpu.status, dev.status);
    // The imposed indentation is 2 cm.
    let rel = max_diff(&cpu.u, &dev.u) / 0.02;
    let it_rel = (dev.iterations as f64 - cpu.iterations as f64).abs() / cpu.iterations as f64;
    eprintln!(
        "coarse ellipsoid{label}: iterations cpu {} gpu {} ({:.2} %), A0 cpu {:.4e} gpu {:.4e}, max nodal |u_gpu − u_cpu| / 2 cm = {rel:.3e}",
        cpu.iterations,
        dev.iterations,
        100.0 * it_rel,
        cpu.a0,
        dev.a0
    );
    // Measured on lavapipe (2026-12-12, hex8_ui): 995 (CPU) against 996 iterations, the same A0
    // to five digits, max nodal difference 8.4e-6 of the indentation (0.17 µm); hex8_ps
    // (2026-12-22): 1,124 against 1,125, 7.1e-6. Both stop once the estimated error is below
    // ε = 1e-5 m (5e-4 of the indentation), so a difference of a few iterations is legitimate;
    // the bound is 1e-4 of the indentation (2 µm: 12× the measurement, 5× under ε).
    assert!(rel < 1e-4, "GPU vs CPU difference {rel:e} of the indentation");
    // Iteration counts: within 5 % (50 of ~1000; measured 0.1 %). The termination test reads
    // f32 Δu, which may shift the stop by a few iterations, never by a refresh window.
    assert!(it_rel < 0.05, "iteration counts differ by {:.1} %", 100.0 * it_rel);
}

#[test]
fn coarse_ellipsoid_dr_matches_the_cpu() {
    let Some(gpu) = gpu("coarse_ellipsoid_dr_matches_the_cpu") else { return };
    coarse_ellipsoid_dr_parity(&gpu, &[], "");
}

/// hex8_ps on the device (gpu/hex8_ps.wgsl, f32) against the CPU's f64 kernel: the coarse
/// ellipsoid indentation by DR and the column's damped TLED scene, both with the case's element
/// set switched to hex8_ps.
#[test]
fn hex8_ps_matches_the_cpu() {
    let Some(gpu) = gpu("hex8_ps_matches_the_cpu") else { return };
    let ps = [tled::case::Override::new("element_sets.0.formulation", toml::Value::String("hex8_ps".into()))];
    let case = tled::case::load_with(&case_path("ellipsoid"), Some("coarse"), &ps).expect("ellipsoid case");
    assert_eq!(case.model.blocks[0].formulation(), tled::element::Formulation::Hex8Ps);
    coarse_ellipsoid_dr_parity(&gpu, &ps, ", hex8_ps");

    let case = tled::case::load_with(&case_path("column"), Some("tled"), &ps).expect("column case");
    assert_eq!(case.model.blocks[0].formulation(), tled::element::Formulation::Hex8Ps);
    let cpu = tled::integrator::tled::run(&case.model, &case.tled, None).expect("CPU run");
    let dev = tled::gpu::tled_run(&gpu, &case.model, &case.tled, None).expect("GPU run");
    assert_eq!(cpu.steps, dev.steps);
    let imposed = (0.5f64 * 0.5 + 0.3 * 0.3).sqrt();
    let rel = max_diff(&cpu.u, &dev.u) / imposed;
    eprintln!("column TLED, hex8_ps: {} steps, max nodal |u_gpu − u_cpu| / |imposed| = {rel:.3e}", cpu.steps);
    // The bound of column_tled_matches_the_cpu (hex8_ui).
    assert!(rel < 1e-5, "GPU vs CPU difference {rel:e} of the imposed displacement");
}

/// The column's DR to ε = 1e-7 m is below what f32 forces resolve on a 0.5 m stretch: the run
/// must stop at the precision floor with a diagnosis (before, it reported convergence 8e-6 m
/// from the f64 answer), and the tolerance its hint names must then converge to within that
/// tolerance of the CPU's f64 solution.
#[test]
fn dr_stops_at_the_f32_precision_floor_and_names_a_tolerance_that_works() {
    let Some(gpu) = gpu("dr_stops_at_the_f32_precision_floor_and_names_a_tolerance_that_works") else { return };
    let case = tled::case::load(&case_path("column"), Some("tension")).expect("column case");
    assert_eq!(case.dr.tolerance, 1e-7);
    let err = tled::gpu::dr_run(&gpu, &case.model, &case.dr, None).expect_err("below the f32 floor");
    let msg = format!("{err}");
    eprintln!("{msg}");
    assert!(msg.contains("precision floor"), "{msg}");
    let key = "set solver.tolerance = ";
    let at = msg.find(key).unwrap_or_else(|| panic!("no tolerance named: {msg}")) + key.len();
    let named: f64 = msg[at..].split_whitespace().next().unwrap().parse().expect("a number");
    assert!(named > case.dr.tolerance && named < 1e-3, "named tolerance {named}");

    let set = [tled::case::Override::new("solver.tolerance", toml::Value::Float(named))];
    let loose = tled::case::load_with(&case_path("column"), Some("tension"), &set).expect("column case");
    let dev = tled::gpu::dr_run(&gpu, &loose.model, &loose.dr, None).expect("GPU run at the named tolerance");
    assert!(dev.converged(), "{:?}", dev.status);
    let cpu = tled::integrator::dr::run(&case.model, &case.dr, None).expect("CPU run");
    let diff = max_diff(&cpu.u, &dev.u);
    eprintln!(
        "column DR on the GPU at ε = {named:e} m: {} iterations, max nodal |u_gpu − u_cpu(ε = 1e-7)| = {diff:.3e} m",
        dev.iterations
    );
    assert!(diff < named, "the GPU's answer is {diff:e} m from the f64 one, above its tolerance {named:e}");
}

#[test]
fn the_gpu_backend_is_deterministic() {
    let Some(gpu) = gpu("the_gpu_backend_is_deterministic") else { return };
    let model = tled::bench::block_model(6);
    let (dt_cr, _) = model.critical_dt();
    let params = tled::integrator::tled::TledParams { end_time: 0.9 * dt_cr * 300.0, ..Default::default() };
    let a = tled::gpu::tled_run(&gpu, &model, &params, None).expect("first run");
    let b = tled::gpu::tled_run(&gpu, &model, &params, None).expect("second run");
    assert!(a.u.iter().flatten().any(|v| *v != 0.0));
    // No atomics in the assembly: bit-for-bit the same.
    assert_eq!(a.u, b.u);
}

#[test]
fn unsupported_features_are_refused_by_name() {
    // No adapter needed: the check is on the model.
    let case = tled::case::load(&case_path("cylinder"), None).expect("cylinder case");
    let why = tled::gpu::unsupported(&case.model).expect("hex8_full is not on the GPU");
    assert!(why.contains("hex8_full"), "{why}");
    let column = tled::case::load(&case_path("column"), None).expect("column case");
    assert_eq!(tled::gpu::unsupported(&column.model), None);
    // The CPU-only formulation (tet4_vanp), by name.
    let mesh = tled::mesh::generate::box_hex8([0.0; 3], [0.1, 0.1, 0.1], [2, 2, 2]);
    for (f, m) in [(tled::element::Formulation::Tet4Vanp, tled::mesh::generate::hex_to_tet(&mesh))] {
        let model = crate::common::single_model(
            &m,
            f,
            crate::common::neo(crate::common::brain(0.49)),
            tled::model::Constraints::default(),
            vec![],
        );
        let why = tled::gpu::unsupported(&model).expect("CPU only");
        assert!(why.contains(&format!("formulation {} is not implemented", f.name())), "{why}");
    }
}

/// A 0.1 m cube: the lower half hex8_ui, the upper half tets of two materials (split at
/// z = 0.075) with `formulation`; bottom fixed, top pushed down 1 cm and sideways 5 mm (3-4-5
/// over 0.2 s), damped.
fn mixed_model(formulation: tled::element::Formulation) -> tled::model::Model {
    use tled::element::{Block, Formulation, MaterialLaw, MaterialSpec};
    use tled::material::{Elastic, NeoHookean};
    use tled::model::{Constraints, Curve, Model};
    let spec = |e: f64, nu: f64| {
        let elastic = Elastic { youngs_modulus: e, poisson_ratio: nu, density: 1000.0 };
        MaterialSpec { law: MaterialLaw::NeoHookean(NeoHookean::from_elastic(&elastic)), elastic }
    };
    let mesh = tled::mesh::generate::box_hex8([0.0; 3], [0.1, 0.1, 0.1], [4, 4, 4]);
    let tets = tled::mesh::generate::hex_to_tet(&mesh);
    let centre_z = |conn: &[usize]| conn.iter().map(|&n| mesh.nodes[n][2]).sum::<f64>() / conn.len() as f64;
    let hex_conn: Vec<usize> =
        mesh.blocks[0].conn.chunks(8).filter(|c| centre_z(c) < 0.05).flatten().copied().collect();
    let (mut soft, mut stiff) = (Vec::new(), Vec::new());
    for c in tets.blocks[0].conn.chunks(4) {
        let z = centre_z(c);
        if z > 0.075 {
            stiff.extend_from_slice(c);
        } else if z > 0.05 {
            soft.extend_from_slice(c);
        }
    }
    let hex = Block::new(
        Formulation::Hex8Ui,
        "hex",
        &mesh.nodes,
        &hex_conn,
        spec(3000.0, 0.49),
        0.075,
        0,
        FileIds::default(),
    )
    .unwrap();
    let n_hex = hex.len();
    let soft_b =
        Block::new(formulation, "soft", &mesh.nodes, &soft, spec(3000.0, 0.49), 0.0, n_hex, FileIds::default())
            .unwrap();
    let n_soft = soft_b.len();
    let stiff_b = Block::new(
        formulation,
        "stiff",
        &mesh.nodes,
        &stiff,
        spec(30000.0, 0.48),
        0.0,
        n_hex + n_soft,
        FileIds::default(),
    )
    .unwrap();
    let mut cons = Constraints::default();
    for (i, x) in mesh.nodes.iter().enumerate() {
        if x[2] == 0.0 {
            for d in 0..3 {
                cons.push(i, d, 0.0, Curve::Constant);
            }
        } else if (x[2] - 0.1).abs() < 1e-12 {
            cons.push(i, 2, -0.01, Curve::Smooth345 { duration: 0.2 });
            cons.push(i, 0, 0.005, Curve::Smooth345 { duration: 0.2 });
        }
    }
    Model::new(mesh.nodes.clone(), vec![hex, soft_b, stiff_b], cons, vec![])
}

#[test]
fn tet_formulations_match_the_cpu() {
    use tled::element::Formulation;
    let Some(gpu) = gpu("tet_formulations_match_the_cpu") else { return };
    for formulation in [Formulation::Tet4, Formulation::Tet4Anp, Formulation::Tet4Ianp] {
        let model = mixed_model(formulation);
        assert_eq!(tled::gpu::unsupported(&model), None);
        let params = tled::integrator::tled::TledParams { end_time: 0.5, damping: 20.0, ..Default::default() };
        let cpu = tled::integrator::tled::run(&model, &params, None).expect("CPU run");
        let dev = tled::gpu::tled_run(&gpu, &model, &params, None).expect("GPU run");
        // Against the largest imposed displacement component (1 cm).
        let rel = max_diff(&cpu.u, &dev.u) / 0.01;
        let umax = cpu.u.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        eprintln!(
            "{}: {} steps, max |u| {umax:.3e} m, max nodal |u_gpu − u_cpu| / 1 cm = {rel:.3e}",
            formulation.name(),
            cpu.steps
        );
        // Measured on lavapipe (2026-12-12): tet4 9.4e-7, tet4_anp 3.5e-6, tet4_ianp 1.2e-6 (the
        // averaged ones add an f32 nodal pass and J̃ − J cancellation). Bound 3e-5 of the imposed
        // displacement (0.3 µm): 9× the worst measurement, 20× under the plain-f32 error level.
        assert!(rel < 3e-5, "{}: GPU vs CPU difference {rel:e} of the imposed displacement", formulation.name());
    }
}

#[test]
fn dr_growth_watchdog_works_on_the_device() {
    // Every element bound × 0.2 (as tests/dr.rs): the iteration diverges until the device-side
    // watchdog stops the batch and the host raises the masses; both backends must recover.
    let Some(gpu) = gpu("dr_growth_watchdog_works_on_the_device") else { return };
    let case = tled::case::load(&case_path("ellipsoid"), Some("coarse")).expect("ellipsoid case");
    let params = tled::integrator::dr::DrParams { bound_factor: 0.2, ..case.dr.clone() };
    let cpu = tled::integrator::dr::run(&case.model, &params, None).expect("CPU run");
    let dev = tled::gpu::dr_run(&gpu, &case.model, &params, None).expect("GPU run");
    let rel = max_diff(&cpu.u, &dev.u) / 0.02;
    eprintln!(
        "watchdog: mass raises cpu {} gpu {}, iterations cpu {} gpu {}, max difference / 2 cm {rel:.3e}",
        cpu.mass.global_raises, dev.mass.global_raises, cpu.iterations, dev.iterations
    );
    assert!(dev.mass.global_raises >= 1 && dev.converged());
    // Measured on lavapipe (2026-12-12): one raise each, 910 (CPU) and 911 iterations, 9.5e-6.
    // Bound as for the plain DR test: 1e-4 of the indentation.
    assert_eq!(dev.mass.global_raises, cpu.mass.global_raises);
    assert!(rel < 1e-4, "GPU vs CPU difference {rel:e} of the indentation after the watchdog");
}

#[test]
fn a_two_step_run_is_not_taken_for_an_energy_blow_up() {
    // Two steps of the column: the energies are near zero, and the device's f32 round-off of
    // them lies above the CPU loop's energy floor (the energy of a strain of 3e-8). With that
    // floor the GPU run stopped with "energy grows without input" where the CPU run finished;
    // the device loop's floor is scaled to f32 (gpu/mod.rs).
    let Some(gpu) = gpu("a_two_step_run_is_not_taken_for_an_energy_blow_up") else { return };
    let case = tled::case::load(&case_path("column"), Some("tled")).expect("column case");
    let mut params = case.tled.clone();
    let (dt, _, _) = tled::integrator::tled::choose_dt(&case.model, &params).expect("dt");
    params.end_time = 2.0 * dt;
    params.check_every = 1;
    let cpu = tled::integrator::tled::run(&case.model, &params, None).expect("CPU run");
    let dev = tled::gpu::tled_run(&gpu, &case.model, &params, None)
        .unwrap_or_else(|e| panic!("GPU two-step run failed where the CPU's finished: {e}"));
    assert_eq!(cpu.steps, dev.steps);
    let scale = cpu.u.iter().flat_map(|x| x.iter().map(|v| v.abs())).fold(0.0, f64::max);
    let diff = max_diff(&cpu.u, &dev.u);
    // Measured on lavapipe (2026-12-18): max |u| 5.1e-10 m after two steps, the GPU 9.5e-12 m
    // off (f32 round-off). Bound as for the whole run: 1e-5 of the imposed displacement.
    let imposed = (0.5f64 * 0.5 + 0.3 * 0.3).sqrt();
    eprintln!("two steps: max |u| = {scale:.3e} m, GPU vs CPU {diff:.3e} m");
    assert!(scale > 0.0 && diff < 1e-5 * imposed, "GPU vs CPU difference {diff:e} m");
}
