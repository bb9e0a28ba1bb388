//! Explicit dynamics, central difference with mass-proportional damping (docs/algorithms.md §2):
//! u^{n+1} = A (R^n − F(u^n)) + B u^n + C u^{n−1} per DOF, with
//! A = 1 / (M/Δt² + αM/(2Δt)), B = 2 M A / Δt², C = α M A / (2Δt) − B/2.
//! Prescribed displacements are imposed on u^{n+1}; the reaction at a constrained DOF is its
//! internal force (R = 0 in the cases here: all loads are prescribed displacements).
//!
//! Energy bookkeeping for the stability check: kinetic energy of the free DOFs from the central
//! velocity v^n = (u^{n+1} − u^{n−1}) / (2Δt), work of the supports against the internal force
//! W += F(u^n)·(u^{n+1} − u^{n−1})/2 over the prescribed DOFs, damping dissipation of the free DOFs
//! D += α Σ m v² Δt; strain energy every `check_every` steps. Balance: KE + SE = W − D (the
//! prescribed DOFs' own kinetic energy is supplied by the supports' inertial force and excluded on
//! both sides). A stored energy ten times above the net energy put in is an instability.

use std::time::Instant;

use super::{diagnose, likely_cause, Progress, Status};
use crate::error::{Diagnostic, Error, Result};
use crate::model::{Model, NODE_CHUNK};
use rayon::prelude::*;

/// How Δt is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeStep {
    /// Δt = safety × Δt_cr.
    Safety(f64),
    /// A given Δt.
    Explicit(f64),
}

#[derive(Debug, Clone, PartialEq)]
pub struct TledParams {
    pub end_time: f64,
    pub time_step: TimeStep,
    /// Mass-proportional damping coefficient α [1/s].
    pub damping: f64,
    /// Accept an explicit Δt above Δt_cr (for stability studies); the run is then watched.
    pub allow_unstable_dt: bool,
    /// Strain energy and balance check every this many steps.
    pub check_every: usize,
    /// Record an energy sample every this many steps (0: only at checks).
    pub history_every: usize,
    /// Selective mass scaling (docs/algorithms.md §2) to the target Δt_cr × `mass_scaling` (1: off):
    /// every element whose own stable step is below the target gets its density raised to reach
    /// it (see [`scaled_mass`]). Inertia is then fictitious: use only for quasi-static runs and
    /// check the kinetic/strain energy ratio.
    pub mass_scaling: f64,
}

impl Default for TledParams {
    fn default() -> Self {
        TledParams {
            end_time: 1.0,
            time_step: TimeStep::Safety(0.9),
            damping: 0.0,
            allow_unstable_dt: false,
            check_every: 100,
            history_every: 0,
            mass_scaling: 1.0,
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct EnergySample {
    pub step: usize,
    pub time: f64,
    pub kinetic: f64,
    pub strain: f64,
    pub hourglass: f64,
    pub external_work: f64,
    pub damping_dissipation: f64,
}

#[derive(Debug, Clone)]
pub struct TledResult {
    pub status: Status,
    pub u: Vec<[f64; 3]>,
    /// Internal forces at the final state (for reactions).
    pub f_int: Vec<[f64; 3]>,
    pub reactions: Vec<[f64; 3]>,
    pub steps: usize,
    pub dt: f64,
    pub dt_cr: f64,
    /// Element that sets Δt_cr.
    pub dt_cr_element: usize,
    pub wall_seconds: f64,
    /// Wall time of the time loop per element and step [ns].
    pub ns_per_element_step: f64,
    pub final_energy: EnergySample,
    pub max_velocity: f64,
    pub history: Vec<EnergySample>,
    /// Mass added by `TledParams::mass_scaling` [kg] (0 without scaling).
    pub added_mass: f64,
    /// Contact statistics (None without `[contact]`).
    pub contact: Option<crate::contact::ContactReport>,
}

/// Lumped nodal masses with selective mass scaling by the factor `f` ≥ 1 on Δt_cr, and the
/// resulting Δt_cr. Each element's own stable step is Δt_e = c_b · 2 sqrt(ρ_e / k_e) (k_e of
/// [`ElementOps::eigenvalue_bound_coefficients`](crate::element::ElementOps::eigenvalue_bound_coefficients),
/// c_b calibrating the block to its own Δt_cr so that min_e Δt_e = the block's Δt_cr); with the
/// target T = f · Δt_cr every element with Δt_e < T gets ρ_e (T / Δt_e)², the others keep ρ_e.
/// On a uniform mesh of one material this is uniform scaling by f². `f = 1`: the model's masses.
pub fn scaled_mass(model: &Model, f: f64) -> (Vec<f64>, f64) {
    let (dt_cr, _) = model.critical_dt();
    if f == 1.0 {
        return (model.mass.clone(), dt_cr);
    }
    let target = f * dt_cr;
    let mut mass = vec![0.0; model.num_nodes()];
    let mut new_dt_cr = f64::INFINITY;
    for b in &model.blocks {
        let rho = b.material().elastic.density;
        let mut k = vec![0.0; b.len()];
        b.eigenvalue_bound_coefficients(&mut k);
        let dt_e: Vec<f64> = k.iter().map(|&k| 2.0 * (rho / k).sqrt()).collect();
        let c_b = b.critical_dt().0 / dt_e.iter().cloned().fold(f64::INFINITY, f64::min);
        let density: Vec<f64> = dt_e
            .iter()
            .map(|&d| {
                let d = c_b * d;
                if d < target {
                    rho * (target / d).powi(2)
                } else {
                    rho
                }
            })
            .collect();
        for (&d, &rho_e) in dt_e.iter().zip(&density) {
            new_dt_cr = new_dt_cr.min(c_b * d * (rho_e / rho).sqrt());
        }
        b.accumulate_mass_with_density(&density, &mut mass);
    }
    (mass, new_dt_cr)
}

/// The stable step of the mesh deformed to `u`, from the elements' current eigenvalue bounds
/// ([`ElementOps::current_eigenvalue_bound_coefficients`](crate::element::ElementOps::current_eigenvalue_bound_coefficients);
/// blocks without one keep their reference bound), with the same per-element mass scaling as
/// [`scaled_mass`]. Returns (Δt_cr, element).
pub fn current_critical_dt(model: &Model, u: &[[f64; 3]], mass_scaling: f64) -> (f64, usize) {
    let target = mass_scaling * model.critical_dt().0;
    let mut best = (f64::INFINITY, usize::MAX);
    for b in &model.blocks {
        let rho = b.material().elastic.density;
        let (mut k_ref, mut k_cur) = (vec![0.0; b.len()], vec![0.0; b.len()]);
        b.eigenvalue_bound_coefficients(&mut k_ref);
        b.current_eigenvalue_bound_coefficients(u, &mut k_cur);
        let dt_ref: Vec<f64> = k_ref.iter().map(|&k| 2.0 * (rho / k).sqrt()).collect();
        let c_b = b.critical_dt().0 / dt_ref.iter().cloned().fold(f64::INFINITY, f64::min);
        for (e, (&d_ref, &k)) in dt_ref.iter().zip(&k_cur).enumerate() {
            // the element's mass scaling factor on its step (1 without scaling)
            let s = (target / (c_b * d_ref)).max(1.0);
            let d = c_b * 2.0 * (rho / k).sqrt() * s;
            if d < best.0 {
                best = (d, b.first_element() + e);
            }
        }
    }
    best
}

/// On a blow-up: if Δt is above the stable step of the mesh as it was at the last passed check
/// (`u_check`, time `t_check`), that is the likely cause (elements compressed or stiffened since
/// Δt was chosen in the reference configuration); None otherwise.
fn deformed_dt_cause(model: &Model, u_check: &[[f64; 3]], t_check: f64, dt: f64, f: f64) -> Option<(String, String)> {
    let dt_ref = f * model.critical_dt().0;
    if dt > dt_ref {
        return None; // above the reference bound already: `likely_cause` says so
    }
    let (dt_now, e) = current_critical_dt(model, u_check, f);
    let e = model.element_label(e);
    (dt > dt_now).then(|| {
        (
            format!(
                "time step above the stable limit of the deformed mesh (at t = {t_check:.4e} s {e}'s current bound gives Δt_cr = {dt_now:.4e} s < Δt = {dt:.4e} s; Δt_cr = {dt_ref:.4e} s in the reference configuration: elements compressed or stiffened since)"
            ),
            format!(
                "lower solver.dt_safety to about {:.2} (0.9 × the deformed-mesh bound / the reference Δt_cr), or load less; refining the mesh makes it worse",
                0.9 * dt_now / dt_ref
            ),
        )
    })
}

/// Δt for these parameters, checked against Δt_cr.
pub fn choose_dt(model: &Model, params: &TledParams) -> Result<(f64, f64, usize)> {
    let (dt_cr, elem) = model.critical_dt();
    // Mass scaling by f² multiplies every element's Δt_cr by f.
    let dt_cr = if params.mass_scaling == 1.0 { dt_cr } else { scaled_mass(model, params.mass_scaling).1 };
    let dt = match params.time_step {
        TimeStep::Safety(s) => s * dt_cr,
        TimeStep::Explicit(dt) => dt,
    };
    if dt > dt_cr && !params.allow_unstable_dt {
        let (cause, fix) = likely_cause(model, elem, dt, dt_cr);
        return Err(Error::one(
            Diagnostic::new(format!(
                "time step Δt = {dt:.4e} s is above the stable limit Δt_cr = {dt_cr:.4e} s (set by {}): {cause}",
                model.element_label(elem)
            ))
            .at("solver.dt")
            .hint(format!("{fix}; or set solver.allow_unstable_dt = true for a stability study")),
        ));
    }
    Ok((dt, dt_cr, elem))
}

/// Run TLED to `end_time`. On a blow-up (NaN, J ≤ 0, energy growth) returns an error with the
/// diagnosis; no partial state is returned that could be mistaken for a result.
pub fn run(model: &Model, params: &TledParams, progress: Option<Progress>) -> Result<TledResult> {
    run_with_snapshots(model, params, progress, None)
}

/// A callback given the state every `every` steps: (step, time, displacement). An error
/// stops the run.
pub struct Snapshots<'a> {
    pub every: usize,
    pub take: &'a mut dyn FnMut(usize, f64, &[[f64; 3]]) -> Result<()>,
}

/// [`run`], handing the displacement to `snapshots` every `snapshots.every` steps.
pub fn run_with_snapshots(
    model: &Model,
    params: &TledParams,
    progress: Option<Progress>,
    mut snapshots: Option<Snapshots<'_>>,
) -> Result<TledResult> {
    if model.mirror.is_some() {
        // Dynamics has no symmetric branch to hold: the case layer accepts the field for DR only.
        return Err(Error::msg(
            "solver.mirror_symmetry is a dynamic-relaxation setting: the TLED loop does not hold a mirror symmetry",
        ));
    }
    let (dt0, dt_cr, dt_cr_element) = choose_dt(model, params)?;
    let steps = (params.end_time / dt0).ceil().max(1.0) as usize;
    let dt = params.end_time / steps as f64;
    let n = model.num_nodes();
    let alpha = params.damping;
    // Per-node integrator coefficients (lumped mass: the same for the three DOFs), and a 0/1
    // weight per DOF that keeps constrained DOFs out of the free-motion kinetic energy.
    let mask = model.constraints.mask(n);
    let (mass, _) = scaled_mass(model, params.mass_scaling);
    let added_mass = mass.iter().sum::<f64>() - model.mass.iter().sum::<f64>();
    let coef: Vec<[f64; 6]> = mass
        .iter()
        .zip(&mask)
        .map(|(&m, fixed)| {
            let a = 1.0 / (m / (dt * dt) + alpha * m / (2.0 * dt));
            let b = 2.0 * m * a / (dt * dt);
            let c = alpha * m * a / (2.0 * dt) - b / 2.0;
            let w = |k: usize| if fixed[k] { 0.0 } else { 1.0 };
            [a, b, c, w(0), w(1), w(2)]
        })
        .collect();
    if let Some(i) = model.mass.iter().position(|&m| !(m > 0.0)) {
        return Err(Error::msg(format!("node {i} has no mass: it belongs to no element")));
    }
    let mut u_prev = vec![[0.0; 3]; n];
    let mut u = vec![[0.0; 3]; n];
    let mut u_next = vec![[0.0; 3]; n];
    let mut f = vec![[0.0; 3]; n];
    let mut ws = model.workspace();
    let nchunks = n.div_ceil(NODE_CHUNK);
    let mut chunk_ke = vec![(0.0f64, 0.0f64); nchunks];
    let cons = &model.constraints;
    model.constraints.apply(0.0, &mut u);
    u_prev.copy_from_slice(&u);

    let mut history = Vec::new();
    let mut w_ext = 0.0;
    let mut d_damp = 0.0;
    let mut last = EnergySample::default();
    let mut max_v = 0.0;
    let check_every = params.check_every.max(1);
    // Energies below this are round-off, not motion: the energy of a strain of ~3e-8.
    let energy_floor =
        1e-15 * model.blocks.iter().map(|b| b.material().elastic.p_modulus() * b.reference_volume()).sum::<f64>();
    let progress_every = (steps / 200).max(1);
    let mut progress = progress;
    // The state at the last passed energy check (finite, J > 0): on a blow-up its deformed-mesh
    // stable step tells whether Δt was above it (see `deformed_dt_cause`).
    let mut u_check = u.clone();
    let mut t_check = 0.0;
    let mut contact_state = model.contact.as_ref().map(|c| c.state(n));
    let t0 = Instant::now();

    for step in 0..steps {
        let t = step as f64 * dt;
        let check = model.internal_forces_into(&u, &mut ws, &mut f);
        if !check.ok() {
            let mut d = diagnose(model, &check, step, t, dt, dt_cr);
            if let Some((cause, fix)) = deformed_dt_cause(model, &u_check, t_check, dt, params.mass_scaling) {
                d = Diagnostic::new(format!(
                    "{}; likely cause: {cause}",
                    d.message.split("; likely cause:").next().unwrap_or("")
                ))
                .hint(fix);
            }
            return Err(Error::one(d));
        }
        if crate::interrupt::requested() {
            return Err(Error::one(crate::interrupt::diagnostic(&format!("step {step} (t = {t:.6e} s)"))));
        }
        // Central-difference update, fused with the kinetic energy of the free motion.
        let update = |c: usize, un: &mut [[f64; 3]]| -> (f64, f64) {
            let first = c * NODE_CHUNK;
            let (mut ke2, mut vmax2) = (0.0f64, 0.0f64);
            for (k, out) in un.iter_mut().enumerate() {
                let i = first + k;
                let [a, b, cc, w0, w1, w2] = coef[i];
                for d in 0..3 {
                    out[d] = -a * f[i][d] + b * u[i][d] + cc * u_prev[i][d];
                }
                let v = [w0 * (out[0] - u_prev[i][0]), w1 * (out[1] - u_prev[i][1]), w2 * (out[2] - u_prev[i][2])];
                let v2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
                ke2 += mass[i] * v2;
                vmax2 = vmax2.max(v2);
            }
            (ke2, vmax2)
        };
        if rayon::current_num_threads() == 1 || nchunks == 1 {
            for (c, (un, r)) in u_next.chunks_mut(NODE_CHUNK).zip(chunk_ke.iter_mut()).enumerate() {
                *r = update(c, un);
            }
        } else {
            u_next
                .par_chunks_mut(NODE_CHUNK)
                .zip(chunk_ke.par_iter_mut())
                .enumerate()
                .for_each(|(c, (un, r))| *r = update(c, un));
        }
        // Impose the prescribed DOFs on u^{n+1}; work of the supports at step n (midpoint rule);
        // fastest imposed motion (diagnostic).
        let mut vmax2_fix = 0.0f64;
        for k in 0..cons.len() {
            let (i, d) = (cons.node[k] as usize, cons.dof[k] as usize);
            let imposed = cons.value[k] * cons.curve[k].value(t + dt);
            u_next[i][d] = imposed;
            w_ext += f[i][d] * 0.5 * (imposed - u_prev[i][d]);
            vmax2_fix = vmax2_fix.max((imposed - u_prev[i][d]).powi(2));
        }
        // Contact: penetrating slave nodes back onto the master, before the next force
        // evaluation (the kinetic energy above is that of the unconstrained update).
        if let (Some(c), Some(cs)) = (model.contact.as_deref(), contact_state.as_mut()) {
            c.enforce(cs, &model.nodes, &mut u_next);
        }
        let ke2: f64 = chunk_ke.iter().map(|r| r.0).sum::<f64>();
        let vmax2: f64 = chunk_ke.iter().map(|r| r.1).fold(vmax2_fix, f64::max);
        let inv = 1.0 / (4.0 * dt * dt);
        let kinetic = 0.5 * ke2 * inv;
        max_v = (vmax2 * inv).sqrt();
        d_damp += alpha * 2.0 * kinetic * dt;

        let is_check = (step + 1) % check_every == 0 || step + 1 == steps;
        let is_hist = params.history_every > 0 && step % params.history_every == 0;
        if is_hist || is_check {
            let en = model.energies_with(&u, &mut ws);
            last = EnergySample {
                step,
                time: t,
                kinetic,
                strain: en.strain,
                hourglass: en.hourglass,
                external_work: w_ext,
                damping_dissipation: d_damp,
            };
            history.push(last);
            let stored = kinetic + en.strain;
            let input = (w_ext - d_damp).max(0.0);
            if !stored.is_finite() || (is_check && stored > 10.0 * input + energy_floor) {
                let (cause, fix) = deformed_dt_cause(model, &u_check, t_check, dt, params.mass_scaling)
                    .unwrap_or_else(|| likely_cause(model, check.element, dt, dt_cr));
                return Err(Error::one(
                    Diagnostic::new(format!(
                        "run stopped at step {step} (t = {t:.6e} s): energy grows without input (kinetic + strain = {stored:.3e} J against net work in {input:.3e} J): numerical instability; likely cause: {cause}"
                    ))
                    .hint(fix),
                ));
            }
            if is_check {
                u_check.copy_from_slice(&u);
                t_check = t;
            }
        }
        if let Some(p) = progress.as_mut() {
            if step % progress_every == 0 {
                p((step + 1) as f64 / steps as f64, &format!("step {}/{steps}", step + 1));
            }
        }
        // rotate: prev ← u, u ← next
        std::mem::swap(&mut u_prev, &mut u);
        std::mem::swap(&mut u, &mut u_next);
        if let Some(s) = snapshots.as_mut().filter(|s| s.every > 0 && (step + 1) % s.every == 0) {
            (s.take)(step + 1, (step + 1) as f64 * dt, &u)?;
        }
    }
    let loop_seconds = t0.elapsed().as_secs_f64();
    // Forces at the final state, for reactions and the final energies.
    let check = model.internal_forces_into(&u, &mut ws, &mut f);
    if !check.ok() {
        return Err(Error::one(diagnose(model, &check, steps, params.end_time, dt, dt_cr)));
    }
    if u.iter().flatten().any(|v| !v.is_finite()) {
        return Err(Error::msg("the final displacement has non-finite values"));
    }
    let en = model.energies_with(&u, &mut ws);
    let final_energy =
        EnergySample { step: steps, time: params.end_time, strain: en.strain, hourglass: en.hourglass, ..last };
    let reactions = model.reactions(&f);
    let contact = match (model.contact.as_deref(), &contact_state) {
        (Some(c), Some(cs)) => Some(cs.report(c, &model.nodes, &u, loop_seconds)),
        _ => None,
    };
    Ok(TledResult {
        status: Status::Completed,
        reactions,
        u,
        f_int: f,
        steps,
        dt,
        dt_cr,
        dt_cr_element,
        wall_seconds: loop_seconds,
        ns_per_element_step: loop_seconds * 1e9 / (steps as f64 * model.num_elements().max(1) as f64),
        final_energy,
        max_velocity: max_v,
        history,
        added_mass,
        contact,
    })
}
