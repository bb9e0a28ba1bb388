//! Time-stepping loops: explicit dynamics (TLED) and dynamic relaxation (DR).

pub mod bound;
pub mod control;
pub mod dr;
pub mod newton;
pub mod tled;

use crate::element::ElementCheck;
use crate::error::Diagnostic;
use crate::model::Model;

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// TLED reached its end time.
    Completed,
    /// DR: the error estimate stayed below the tolerance for the required iterations.
    Converged,
    /// DR: the iteration limit was reached first. Never a success: the state is not the
    /// steady state to the requested tolerance.
    NotConverged,
}

/// Called periodically with (fraction done, message) so a front end can show progress.
pub type Progress<'a> = &'a mut dyn FnMut(f64, &str);

/// Turn a failed element check into a diagnosis: which element, which step, the likely cause.
pub fn diagnose(model: &Model, check: &ElementCheck, step: usize, time: f64, dt: f64, dt_cr: f64) -> Diagnostic {
    let what = if !check.finite {
        "a non-finite (NaN or infinite) nodal force appeared".to_string()
    } else {
        format!("element inverted: J = det F = {:.3e} ≤ 0", check.min_j)
    };
    let mut msg =
        format!("run stopped at step {step} (t = {time:.6e} s): {what} in {}", model.element_label(check.element));
    if let Some((bi, _)) = model.locate_element(check.element) {
        msg.push_str(&format!(" (block '{}')", model.blocks[bi].name()));
    }
    let (cause, fix) = likely_cause(model, check.element, dt, dt_cr);
    msg.push_str(&format!("; likely cause: {cause}"));
    Diagnostic::new(msg).hint(fix)
}

/// Rank the usual causes of an explicit-dynamics blow-up for this run.
pub fn likely_cause(model: &Model, element: usize, dt: f64, dt_cr: f64) -> (String, String) {
    if dt > dt_cr {
        return (
            format!("time step too large (Δt = {dt:.4e} s > Δt_cr = {dt_cr:.4e} s, ratio {:.2})", dt / dt_cr),
            "use solver.dt_safety ≤ 0.9 instead of an explicit solver.dt, or enable mass scaling".into(),
        );
    }
    if let Some((bi, _)) = model.locate_element(element) {
        if model.blocks[bi].hourglass_control_off() {
            return (
                "hourglassing (under-integrated hex8 with hourglass control off)".into(),
                "set solver.hourglass_kappa to 0.05–0.1".into(),
            );
        }
    }
    // Load rate: the fastest prescribed DOF velocity against the slowest wave speed.
    let c = &model.constraints;
    let v_max = (0..c.len()).map(|k| c.value[k].abs() * c.curve[k].max_rate()).fold(0.0, f64::max);
    let c_min = model.blocks.iter().map(|b| b.material().elastic.wave_speed()).fold(f64::INFINITY, f64::min);
    let mu_min = model
        .blocks
        .iter()
        .map(|b| (b.material().elastic.mu() / b.material().elastic.density).sqrt())
        .fold(f64::INFINITY, f64::min);
    if v_max > 0.1 * mu_min {
        return (
            format!(
                "too-large load rate (prescribed velocity up to {v_max:.3e} m/s against a shear wave speed of {mu_min:.3e} m/s and dilatational {c_min:.3e} m/s)"
            ),
            "lengthen the load curve's duration".into(),
        );
    }
    (
        "excessive local deformation (mesh too coarse or distorted for this load, or a load beyond the material's range)".into(),
        "refine the mesh where the element inverts, reduce the load, or check the boundary conditions".into(),
    )
}

/// Hourglass energy share above which a finished run carries a warning (see [`result_warnings`]).
pub const HOURGLASS_SHARE_WARN: f64 = 0.10;

/// The same limit within one block of a model with several (see [`result_warnings`]): twice the
/// model's, as a block that holds little of the model's strain energy moves the answer less. On the
/// bi-material column (reports/stability.md) the stiff block holds 49 % at 1:100 (5.4 % off
/// Q1/P0), 22 % at 1:10 (3.3 % off) and 10.2 % at 1:100 with κ_HG = 0.005 (0.46 % off).
pub const BLOCK_HOURGLASS_SHARE_WARN: f64 = 0.20;

/// Warnings for a finished run's final state `u` (TLED and DR; written to `summary.json` as
/// `warnings` and printed by the CLI). The run is not stopped: these are answers that may be
/// wrong without any instability (reports/stability.md):
/// - hourglass control holds more than [`HOURGLASS_SHARE_WARN`] of the strain energy: the answer
///   depends on the artificial stiffness κ_HG (ν → 0.5, where the control ∝ λ + 2μ over-stiffens;
///   bending on a coarse mesh; an instability resolved at the element scale);
/// - with several blocks, more than [`BLOCK_HOURGLASS_SHARE_WARN`] within one block (a stiff
///   block beside a soft one, whose interface layer the soft block bends);
/// - a hex8_ui block without hourglass control whose hourglass modes would hold more than that
///   share at the default κ_HG: the uncontrolled modes polluted the answer.
pub fn result_warnings(model: &Model, u: &[[f64; 3]]) -> Vec<String> {
    let mut out = Vec::new();
    let parts = model.block_energies(u);
    let en = crate::element::Energies::total(&parts);
    if en.strain > 0.0 && en.hourglass > HOURGLASS_SHARE_WARN * en.strain {
        out.push(format!(
            "hourglass control holds {:.1} % of the strain energy (above {:.0} %): the answer depends on the artificial hourglass stiffness; check with a lower solver.hourglass_kappa, a finer mesh or hex8_full",
            100.0 * en.hourglass / en.strain,
            100.0 * HOURGLASS_SHARE_WARN
        ));
    } else if model.blocks.len() > 1 {
        // Several materials: a block's hourglass share is hidden in the model's total when the
        // block holds little of the strain energy (the stiff half of the 1:100 column).
        for (b, e) in model.blocks.iter().zip(&parts) {
            if e.strain > 0.0 && e.hourglass > BLOCK_HOURGLASS_SHARE_WARN * e.strain {
                out.push(format!(
                    "block '{}': hourglass control holds {:.1} % of the block's strain energy (above {:.0} %; {:.1} % of the model's): the answer in this block depends on the artificial hourglass stiffness; check with a lower solver.hourglass_kappa, a finer mesh or hex8_full",
                    b.name(),
                    100.0 * e.hourglass / e.strain,
                    100.0 * BLOCK_HOURGLASS_SHARE_WARN,
                    100.0 * en.hourglass / en.strain.max(f64::MIN_POSITIVE)
                ));
            }
        }
    }
    let kappa_ref = crate::element::hex8::DEFAULT_KAPPA_HG;
    for b in &model.blocks {
        if b.hourglass_control_off() {
            let e_hg = b.hourglass_energy_at(u, kappa_ref);
            let total = en.strain + e_hg;
            if total > 0.0 && e_hg > HOURGLASS_SHARE_WARN * total {
                out.push(format!(
                    "block '{}' ({}) has hourglass control off and its hourglass modes are excited: at κ_HG = {kappa_ref} they would hold {:.1} % of the strain energy: the answer is polluted by zero-energy modes; set solver.hourglass_kappa (e.g. {kappa_ref})",
                    b.name(),
                    b.formulation().name(),
                    100.0 * e_hg / total
                ));
            }
        }
    }
    out
}
