//! Adaptive Dynamic Relaxation (ALGORITHMS.md §3): the steady state of `M ü + c M u̇ + F(u) = R`
//! by the damped central-difference iteration
//! u^{n+1} = u^n + β (u^n − u^{n−1}) + α M⁻¹ (R − F(u^n)),
//! β = ρ², α = 4 / (√Am + √A0)², ρ = (√Am − √A0) / (√Am + √A0),
//! with A0 and Am the smallest and largest eigenvalues of M⁻¹K. R = 0 here (all loads are
//! prescribed displacements); F(u) comes from [`Model::internal_forces_into`], never a matrix.
//!
//! **Fictitious mass (Am).** Only the end state matters, so M is chosen for convergence: each
//! element gets the density ρ_e = k_e / Am, with k_e the element's eigenvalue bound coefficient
//! ([`ElementOps::eigenvalue_bound_coefficients`](crate::element::ElementOps::eigenvalue_bound_coefficients): λ_max(M_e⁻¹K_e) ≤ k_e/ρ_e). Then every element bound
//! equals Am, and Am bounds the assembled maximum (Irons: xᵀKx = Σ_e x_eᵀK_e x_e ≤
//! Am Σ_e x_eᵀM_e x_e = Am xᵀMx; restricting to the free DOFs only lowers it). The reference
//! bound is the larger of the Flanagan–Belytschko bound and the tangent bound at the initial state
//! ([`ElementOps::current_eigenvalue_bound_coefficients`](crate::element::ElementOps::current_eigenvalue_bound_coefficients)). Am itself is a free scale (α M⁻¹ is
//! invariant under M → sM, Am → Am/s); it is set to the smallest element bound at the physical
//! density, so no element is lighter than its physical mass and A0, Am are in 1/s².
//!
//! **Re-check as elements deform.** Compression and stiffening raise element eigenvalues. At
//! every A0 refresh (every `refresh_every` iterations) the tangent bound is recomputed in the
//! current configuration and every element whose bound exceeds Am gets its density raised to
//! 1.1 k_e(u)/Am (10 % headroom, so slowly growing elements are not raised at every check).
//! Behind it, a watchdog for any bound that is still too low (a block without a tangent bound, a
//! sudden change between checks): a mode above the stability limit Am + A0 has a real negative
//! root z < −1, so it grows geometrically while alternating sign. At least 3 consecutive
//! iterations in which ‖Δu‖∞ grows by more than 1.2× with Δu^{n+1}·Δu^n < 0, and by more than
//! 100× in all, trigger it: the mode's eigenvalue follows from the last growth ratio g (z = −g
//! in z² − (1 + β − αλ) z + β = 0 gives λ = (1 + β + g + β/g)/α; g of a mixture of modes
//! under-estimates it), every density is multiplied by max(4, 2λ/Am), A0 is divided by the same
//! factor, and the motion restarts from rest at the current displacement (reported as
//! `global_mass_raises`). The margin is generous on purpose: a mode left just below the limit
//! barely decays and spoils the Rayleigh quotient (and with it the termination estimate).
//!
//! **A0 (adaptive).** Against a fixed point u^k refreshed every N = `refresh_every` iterations,
//! the Rayleigh quotient A0 ≈ z·(F(u^n) − F(u^k)) / (z·M z), z = u^n − u^k over the free DOFs
//! (during loading F(u^n) is evaluated with the prescribed DOFs held at u^k, see the loop):
//! as the iteration damps the high modes, z turns into the slowest mode and the quotient
//! approaches λ_min from above. Guard: a quotient that is not finite, ≤ 0 (negative curvature:
//! buckling, a softening material), or computed from a z at
//! round-off level (max |z| ≤ 1e-10 max |u|) is discarded and the previous estimate kept; an
//! accepted one is clamped to [1e-12 Am, Am]: A0 ≤ 0 would give ρ ≥ 1 (no damping, divergence)
//! and A0 > Am a negative ρ; at A0 = Am the step is a safe steepest descent (ρ = 0). The
//! initial A0, before the first quotient, is [`initial_a0`].
//! **Fixed A0** (`A0Mode::Fixed`): α, β, ρ stay those of the given A0; the quotients are still
//! computed, but only for the error estimate.
//!
//! **Loading.** The prescribed displacements follow their own curves (3-4-5 etc.) in a pseudo
//! time t_n = T_load · n / L: T_load is the longest curve duration among the boundary conditions,
//! L = `load_iterations`; so every curve keeps its shape and all are complete at iteration L.
//! With no timed curve (all `constant`), the displacements are applied at once (L = 0).
//!
//! **Termination.** The error decays by the iteration's spectral radius ρc per iteration, so
//! ‖u* − u^n‖∞ ≈ ρ∞/(1 − ρ∞) ‖u^n − u^{n−1}‖∞ with ρ∞ = ρc + ζ(1 − ρc). ρc is the largest root
//! modulus of z² − (1 + β − α λ0) z + β = 0 for the slowest mode λ0 (the latest accepted Rayleigh
//! quotient): with the adaptive parameters (A0 = λ0) that is ρ itself; with a fixed A0 it is the
//! rate the slowest mode really has (real roots when A0 over-estimates λ0), so the estimate
//! stays honest for a poor A0. The run has converged when the estimate is below ε
//! (`tolerance`, m) for `hold_iterations` consecutive iterations, counted only after loading and
//! after one A0 refresh window entirely after loading. `max_iterations` ends it with
//! [`Status::NotConverged`] and the current estimate.

use std::time::Instant;

use super::{Progress, Status};
use crate::element::ElementCheck;
use crate::error::{Diagnostic, Error, Result};
use crate::model::{Model, NODE_CHUNK};
use rayon::prelude::*;

/// How A0 is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum A0Mode {
    /// Rayleigh-quotient estimate, refreshed every `refresh_every` iterations.
    Adaptive,
    /// A given A0 [1/s²] (must be in (0, Am)); the fixed-parameter DR of the comparison.
    Fixed(f64),
}

#[derive(Debug, Clone, PartialEq)]
pub struct DrParams {
    /// ε: the error estimate must fall below this [m].
    pub tolerance: f64,
    /// Iteration limit; reaching it ends the run as not converged.
    pub max_iterations: usize,
    /// Iterations over which the prescribed displacements are applied (module docs).
    pub load_iterations: usize,
    /// N: A0 estimate, fixed-point refresh and Am re-check interval [iterations].
    pub refresh_every: usize,
    pub a0: A0Mode,
    /// ζ of the corrected radius ρ∞ = ρc + ζ(1 − ρc).
    pub zeta: f64,
    /// Consecutive iterations the estimate must stay below ε.
    pub hold_iterations: usize,
    /// Multiplies every element eigenvalue bound. 1 in case files; tests set it below 1 to
    /// model a bound that under-estimates (the watchdog must then catch the instability).
    pub bound_factor: f64,
}

impl Default for DrParams {
    fn default() -> Self {
        DrParams {
            tolerance: 1e-5,
            max_iterations: 100_000,
            load_iterations: 500,
            refresh_every: 100,
            a0: A0Mode::Adaptive,
            zeta: 0.2,
            hold_iterations: 10,
            bound_factor: 1.0,
        }
    }
}

/// One row of the DR history (every refresh, and the last iteration).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DrSample {
    pub iteration: usize,
    /// A0 used by the iteration [1/s²].
    pub a0: f64,
    /// ρ of the iteration parameters.
    pub rho: f64,
    /// The latest Rayleigh quotient as computed (NaN before the first, or if discarded) [1/s²].
    pub rayleigh_quotient: f64,
    /// ρ∞/(1 − ρ∞) ‖u^n − u^{n−1}‖∞ [m].
    pub error_estimate: f64,
    /// ‖u^n − u^{n−1}‖∞ over the free DOFs [m].
    pub max_du: f64,
    /// Elements whose density the re-check raised at this refresh.
    pub raised_elements: usize,
}

/// The fictitious-mass bookkeeping of a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct MassReport {
    /// Σ physical lumped mass [kg].
    pub physical: f64,
    /// Σ fictitious lumped mass at the end [kg].
    pub fictitious: f64,
    /// Element density raises by the re-check (an element raised twice counts twice).
    pub element_raises: usize,
    /// Doublings of every density by the growth watchdog.
    pub global_raises: usize,
}

#[derive(Debug, Clone)]
pub struct DrResult {
    pub status: Status,
    pub u: Vec<[f64; 3]>,
    /// Internal forces at the final state (for reactions).
    pub f_int: Vec<[f64; 3]>,
    pub reactions: Vec<[f64; 3]>,
    /// Updates performed.
    pub iterations: usize,
    /// The termination estimate at the end [m].
    pub error_estimate: f64,
    pub max_du: f64,
    pub am: f64,
    pub a0: f64,
    pub rho: f64,
    /// ρc and ρ∞ of the final estimate.
    pub rho_c: f64,
    pub rho_inf: f64,
    pub load_iterations: usize,
    pub history: Vec<DrSample>,
    pub mass: MassReport,
    pub wall_seconds: f64,
    pub ns_per_element_iteration: f64,
    /// Contact statistics (None without `[contact]`).
    pub contact: Option<crate::contact::ContactReport>,
}

impl DrResult {
    pub fn converged(&self) -> bool {
        self.status == Status::Converged
    }
}

/// α, β, ρ for the bounds (A0, Am).
pub fn coefficients(a0: f64, am: f64) -> (f64, f64, f64) {
    let (s0, sm) = (a0.sqrt(), am.sqrt());
    let rho = (sm - s0) / (sm + s0);
    (4.0 / ((sm + s0) * (sm + s0)), rho * rho, rho)
}

/// Largest root modulus of z² − (1 + β − αλ) z + β = 0: the per-iteration decay of the mode with
/// eigenvalue λ under the parameters (α, β).
pub fn mode_radius(alpha: f64, beta: f64, lambda: f64) -> f64 {
    let b = 1.0 + beta - alpha * lambda;
    let disc = b * b - 4.0 * beta;
    if disc <= 0.0 {
        beta.sqrt()
    } else {
        0.5 * (b.abs() + disc.sqrt())
    }
}

/// Initial A0 of the adaptive iteration, before the first Rayleigh quotient: 1e-3 Am (between
/// the two extremes; measured on the test problems, 1e-5 Am to 1e-1 Am changed the iteration
/// count by under 7 %, since the loading phase and the first refresh window dominate).
pub fn initial_a0(am: f64) -> f64 {
    1e-3 * am
}

/// Lowest A0 the guard accepts, as a share of Am.
pub(crate) const A0_FLOOR: f64 = 1e-12;
/// Density headroom of the re-check.
const RECHECK_HEADROOM: f64 = 1.1;
/// Watchdog: growth ratio per iteration, the shortest run, and the total growth that trigger it.
const GROWTH_RATIO: f64 = 1.2;
const GROWTH_RUN: usize = 3;
const GROWTH_TOTAL: f64 = 100.0;

/// Per-element fictitious densities (ρ_e = k_e / Am) and the lumped nodal masses they give.
#[derive(Debug, Clone)]
pub struct FictitiousMass {
    /// Am [1/s²]: the bound every element's eigenvalue is held at or below.
    pub am: f64,
    /// Density of each element, per block.
    pub density: Vec<Vec<f64>>,
    /// Lumped nodal mass [kg].
    pub mass: Vec<f64>,
    /// Scratch: bound coefficients per block (allocated once).
    bounds: Vec<Vec<f64>>,
    bound_factor: f64,
    /// False for a block without a current-configuration bound.
    pub current_bound: Vec<bool>,
}

impl FictitiousMass {
    /// Densities for the configuration `u0` (normally the initial state): the larger of the
    /// reference and the tangent bound, times `bound_factor`, divided by Am.
    pub fn new(model: &Model, u0: &[[f64; 3]], bound_factor: f64) -> Result<Self> {
        let mut bounds: Vec<Vec<f64>> = model.blocks.iter().map(|b| vec![0.0; b.len()]).collect();
        let mut cur: Vec<Vec<f64>> = bounds.clone();
        let mut current_bound = Vec::with_capacity(model.blocks.len());
        let mut am = f64::INFINITY;
        for ((b, k), kc) in model.blocks.iter().zip(bounds.iter_mut()).zip(cur.iter_mut()) {
            b.eigenvalue_bound_coefficients(k);
            current_bound.push(b.current_eigenvalue_bound_coefficients(u0, kc));
            let rho = b.material().elastic.density;
            for (e, (ke, &kce)) in k.iter_mut().zip(kc.iter()).enumerate() {
                *ke = ke.max(kce) * bound_factor;
                if !(*ke > 0.0 && ke.is_finite()) {
                    return Err(Error::msg(format!(
                        "element {} (block '{}') has no finite positive eigenvalue bound ({ke:e}): it is degenerate or inverted at the start",
                        b.first_element() + e,
                        b.name()
                    )));
                }
                am = am.min(*ke / rho);
            }
        }
        let density = bounds.iter().map(|k| k.iter().map(|ke| ke / am).collect()).collect();
        let mut fm =
            FictitiousMass { am, density, mass: vec![0.0; model.num_nodes()], bounds, bound_factor, current_bound };
        fm.assemble(model);
        Ok(fm)
    }

    fn assemble(&mut self, model: &Model) {
        self.mass.fill(0.0);
        for (b, d) in model.blocks.iter().zip(&self.density) {
            b.accumulate_mass_with_density(d, &mut self.mass);
        }
    }

    /// Re-check the bound in the configuration `u`: raise the density of every element whose
    /// bound exceeds Am to 1.1 k_e(u)/Am. Returns how many were raised (masses reassembled if any).
    pub fn recheck(&mut self, model: &Model, u: &[[f64; 3]]) -> usize {
        let mut raised = 0;
        for (bi, b) in model.blocks.iter().enumerate() {
            if !self.current_bound[bi] {
                continue;
            }
            b.current_eigenvalue_bound_coefficients(u, &mut self.bounds[bi]);
            for (k, rho) in self.bounds[bi].iter().zip(self.density[bi].iter_mut()) {
                let k = k * self.bound_factor;
                // A non-finite bound (an element near inversion) is left to the force check.
                if k.is_finite() && k > *rho * self.am {
                    *rho = RECHECK_HEADROOM * k / self.am;
                    raised += 1;
                }
            }
        }
        if raised > 0 {
            self.assemble(model);
        }
        raised
    }

    /// Multiply every density by `factor`.
    pub fn scale(&mut self, model: &Model, factor: f64) {
        for d in self.density.iter_mut().flatten() {
            *d *= factor;
        }
        self.assemble(model);
    }
}

/// Pseudo time of iteration n for the load curves (module docs) and the loading length L.
pub(crate) fn load_schedule(model: &Model, params: &DrParams) -> (f64, usize) {
    let t_load = model.constraints.curve.iter().map(|c| c.duration()).fold(0.0, f64::max);
    if t_load > 0.0 && params.load_iterations > 0 {
        (t_load / params.load_iterations as f64, params.load_iterations)
    } else {
        (0.0, 0)
    }
}

/// A failed element check during DR, as a diagnosis naming the iteration, the element and the
/// likely cause (the DR counterpart of [`super::diagnose`]).
pub fn diagnose(model: &Model, check: &ElementCheck, iteration: usize, load: usize, mass: &MassReport) -> Diagnostic {
    let what = if !check.finite {
        "a non-finite (NaN or infinite) nodal force appeared".to_string()
    } else {
        format!("element inverted: J = det F = {:.3e} ≤ 0", check.min_j)
    };
    // The state of iteration L is the first with the full load: a blow-up there is the loading's.
    let loading = load > 0 && iteration <= load;
    let phase = if loading {
        format!("loading, {:.0} % applied", 100.0 * iteration as f64 / load as f64)
    } else {
        "relaxation".to_string()
    };
    let mut msg = format!("DR stopped at iteration {iteration} ({phase}): {what} in element {}", check.element);
    let mut hourglass_off = false;
    if let Some((bi, _)) = model.locate_element(check.element) {
        msg.push_str(&format!(" (block '{}')", model.blocks[bi].name()));
        hourglass_off = model.blocks[bi].hourglass_control_off();
    }
    let (cause, fix) = if hourglass_off {
        (
            "hourglassing (under-integrated hex8 with hourglass control off)".to_string(),
            "set solver.hourglass_kappa to 0.05–0.1".to_string(),
        )
    } else if mass.global_raises > 0 {
        (
            format!(
                "the eigenvalue bound Am was exceeded (the growth watchdog doubled the masses {} times)",
                mass.global_raises
            ),
            "report this case: an element's eigenvalue bound is too low".to_string(),
        )
    } else if loading {
        (
            format!("loading too fast for the mesh (the displacements ramp over {load} iterations)"),
            "raise solver.load_iterations, or refine the mesh where the element inverts".to_string(),
        )
    } else {
        (
            "excessive local deformation (mesh too coarse or distorted for this load, or a load beyond the material's range)".to_string(),
            "refine the mesh where the element inverts, reduce the load, or check the boundary conditions".to_string(),
        )
    };
    msg.push_str(&format!("; likely cause: {cause}"));
    Diagnostic::new(msg).hint(fix)
}

/// Run DR to convergence or `max_iterations`. A blow-up (NaN, J ≤ 0) returns an error with the
/// diagnosis; reaching the limit returns the state with [`Status::NotConverged`].
pub fn run(model: &Model, params: &DrParams, progress: Option<Progress>) -> Result<DrResult> {
    let n = model.num_nodes();
    let cons = &model.constraints;
    let (dtau, load) = load_schedule(model, params);
    // Pseudo time of iteration k; with no loading phase every curve is at its end value.
    let time_of = |k: usize| if load == 0 { f64::INFINITY } else { dtau * k as f64 };
    let mut u_prev = vec![[0.0; 3]; n];
    let mut u = vec![[0.0; 3]; n];
    let mut u_next = vec![[0.0; 3]; n];
    let mut f = vec![[0.0; 3]; n];
    let mut u_k = vec![[0.0; 3]; n];
    let mut f_k = vec![[0.0; 3]; n];
    let mut f_w = vec![[0.0; 3]; n];
    cons.apply(time_of(0), &mut u);
    u_prev.copy_from_slice(&u);
    // 0/1 weight per DOF: constrained DOFs are excluded from the update's norms and the quotient.
    let free: Vec<[f64; 3]> = model
        .constraints
        .mask(n)
        .iter()
        .map(|m| [f64::from(u8::from(!m[0])), f64::from(u8::from(!m[1])), f64::from(u8::from(!m[2]))])
        .collect();

    let mut fm = FictitiousMass::new(model, &u, params.bound_factor)?;
    if let Some(i) = fm.mass.iter().position(|&m| !(m > 0.0)) {
        return Err(Error::msg(format!("node {i} has no mass: it belongs to no element")));
    }
    let am = fm.am;
    let mut mass = MassReport { physical: model.mass.iter().sum(), ..Default::default() };
    let mut a0 = match params.a0 {
        A0Mode::Fixed(a) => {
            if !(a > 0.0 && a < am) {
                return Err(Error::one(
                    Diagnostic::new(format!(
                        "a0 = {a:e} 1/s² must lie in (0, Am) with Am = {am:e} 1/s² for this mesh and material"
                    ))
                    .at("solver.a0")
                    .hint("run the adaptive variant (no solver.a0) once: its summary reports A0 and Am"),
                ));
            }
            a
        }
        A0Mode::Adaptive => initial_a0(am),
    };
    // λ0: the slowest mode's eigenvalue as last estimated (for ρc).
    let mut lambda0 = a0;
    let mut rayleigh = f64::NAN;
    let (mut alpha, mut beta, mut rho) = coefficients(a0, am);

    let nchunks = n.div_ceil(NODE_CHUNK);
    let mut chunk_red = vec![(0.0f64, 0.0f64); nchunks];
    let mut ws = model.workspace();
    let refresh = params.refresh_every.max(1);
    // Grown as it fills: max_iterations is a limit, not a plan (1e9 would preallocate gigabytes).
    let mut history = Vec::with_capacity((params.max_iterations / refresh + 2).min(1024));
    let mut next_refresh = 0usize;
    // The Rayleigh window [k, n] is usable (false right after a watchdog restart).
    let mut window_valid = false;
    // Termination is allowed once a refresh window lies entirely after loading.
    let mut window_start = 0usize;
    let mut settled = false;
    let mut hold = 0usize;
    let mut max_du = 0.0f64;
    let (mut growth_run, mut growth_total) = (0usize, 1.0f64);
    let mut estimate = f64::INFINITY;
    let (mut rho_c, mut rho_inf) = (rho, rho);
    let mut status = Status::NotConverged;
    let mut iterations = 0usize;
    // Progress: during loading the fraction loaded, then log-progress of the estimate to ε.
    let mut progress = progress;
    let progress_every = 50usize;
    let mut estimate_after_load = f64::NAN;
    let mut contact_state = model.contact.as_ref().map(|c| c.state(n));
    let t0 = Instant::now();

    for it in 0..params.max_iterations {
        let check = model.internal_forces_into(&u, &mut ws, &mut f);
        if !check.ok() {
            return Err(Error::one(diagnose(model, &check, it, load, &mass)));
        }
        if crate::interrupt::requested() {
            return Err(Error::one(crate::interrupt::diagnostic(&format!("DR iteration {it}"))));
        }
        if it == next_refresh {
            let mut raised_now = 0;
            if window_valid {
                // While the prescribed DOFs moved in the window, F(u^n) − F(u^k) also holds
                // K_fc Δu_c, which is no part of the free-DOF spectrum: take the force difference
                // at w = u^n with the prescribed DOFs held at their u^k values instead (one
                // extra force evaluation per refresh during loading; u_next is free scratch here).
                let mut f_num = &f;
                if window_start < load {
                    u_next.copy_from_slice(&u);
                    for k in 0..cons.len() {
                        let (i, d) = (cons.node[k] as usize, cons.dof[k] as usize);
                        u_next[i][d] = u_k[i][d];
                    }
                    if model.internal_forces_into(&u_next, &mut ws, &mut f_w).ok() {
                        f_num = &f_w;
                    }
                }
                // Rayleigh quotient over the free DOFs, serial in node order (deterministic).
                let (mut num, mut den, mut zmax, mut umax) = (0.0, 0.0, 0.0f64, 0.0f64);
                for i in 0..n {
                    for d in 0..3 {
                        let z = free[i][d] * (u[i][d] - u_k[i][d]);
                        num += z * (f_num[i][d] - f_k[i][d]);
                        den += fm.mass[i] * z * z;
                        zmax = zmax.max(z.abs());
                        umax = umax.max(u[i][d].abs());
                    }
                }
                let q = num / den;
                rayleigh = q;
                if q.is_finite() && q > 0.0 && den > 0.0 && zmax > 1e-10 * umax {
                    lambda0 = q.clamp(A0_FLOOR * am, am);
                    if params.a0 == A0Mode::Adaptive {
                        a0 = lambda0;
                        (alpha, beta, rho) = coefficients(a0, am);
                    }
                } else {
                    rayleigh = f64::NAN;
                }
                if window_start >= load {
                    settled = true;
                }
                raised_now = fm.recheck(model, &u);
                mass.element_raises += raised_now;
            }
            u_k.copy_from_slice(&u);
            f_k.copy_from_slice(&f);
            window_valid = true;
            window_start = it;
            next_refresh = it + refresh;
            history.push(DrSample {
                iteration: it,
                a0,
                rho,
                rayleigh_quotient: rayleigh,
                error_estimate: estimate,
                max_du,
                raised_elements: raised_now,
            });
        }

        // u^{n+1} = u^n + β (u^n − u^{n−1}) − α F(u^n)/m on the free DOFs, fused with
        // ‖u^{n+1} − u^n‖∞ and Δu^{n+1}·Δu^n (per node chunk; max and the chunk-ordered sum are
        // independent of the thread count).
        let m_ref = &fm.mass;
        let update = |c: usize, un: &mut [[f64; 3]]| -> (f64, f64) {
            let first = c * NODE_CHUNK;
            let (mut dmax, mut dot) = (0.0f64, 0.0f64);
            for (k, out) in un.iter_mut().enumerate() {
                let i = first + k;
                let a_m = alpha / m_ref[i];
                for d in 0..3 {
                    let du_old = u[i][d] - u_prev[i][d];
                    let du = free[i][d] * (beta * du_old - a_m * f[i][d]);
                    out[d] = u[i][d] + du;
                    dmax = dmax.max(du.abs());
                    dot += du * du_old;
                }
            }
            (dmax, dot)
        };
        if rayon::current_num_threads() == 1 || nchunks == 1 {
            for (c, (un, r)) in u_next.chunks_mut(NODE_CHUNK).zip(chunk_red.iter_mut()).enumerate() {
                *r = update(c, un);
            }
        } else {
            u_next
                .par_chunks_mut(NODE_CHUNK)
                .zip(chunk_red.par_iter_mut())
                .enumerate()
                .for_each(|(c, (un, r))| *r = update(c, un));
        }
        cons.apply(time_of(it + 1), &mut u_next);
        // Contact: penetrating slave nodes back onto the master; the step's norms are then
        // those of the corrected update (a node held by the master does not count as moving).
        if let (Some(c), Some(cs)) = (model.contact.as_deref(), contact_state.as_mut()) {
            if c.enforce(cs, &model.nodes, &mut u_next).corrected > 0 {
                for (ch, r) in chunk_red.iter_mut().enumerate() {
                    *r = step_norms(ch, &u_next, &u, &u_prev, &free);
                }
            }
        }
        let prev_max_du = if it == 0 { 0.0 } else { max_du };
        max_du = chunk_red.iter().map(|r| r.0).fold(0.0, f64::max);
        let dot: f64 = chunk_red.iter().map(|r| r.1).sum();
        iterations = it + 1;

        rho_c = mode_radius(alpha, beta, lambda0);
        rho_inf = rho_c + params.zeta * (1.0 - rho_c);
        estimate = rho_inf / (1.0 - rho_inf) * max_du;
        if !estimate.is_finite() {
            return Err(Error::one(diagnose(
                model,
                &ElementCheck { min_j: check.min_j, element: check.element, finite: false },
                it,
                load,
                &mass,
            )));
        }
        if iterations == load.max(1) {
            estimate_after_load = estimate;
        }
        if settled && iterations >= load {
            hold = if estimate < params.tolerance { hold + 1 } else { 0 };
        }

        // Watchdog (module docs): geometric, sign-alternating growth of Δu.
        let ratio = if prev_max_du > 0.0 { max_du / prev_max_du } else { 0.0 };
        if ratio > GROWTH_RATIO && dot < 0.0 {
            growth_run += 1;
            growth_total *= ratio;
        } else {
            (growth_run, growth_total) = (0, 1.0);
        }
        std::mem::swap(&mut u_prev, &mut u);
        std::mem::swap(&mut u, &mut u_next);
        if growth_run >= GROWTH_RUN && growth_total > GROWTH_TOTAL {
            let lambda_unstable = (1.0 + beta + ratio + beta / ratio) / alpha;
            let factor = (2.0 * lambda_unstable / am).max(4.0);
            fm.scale(model, factor);
            mass.global_raises += 1;
            // Heavier masses lower every eigenvalue by `factor`; a fixed A0 keeps its place in
            // the spectrum.
            a0 = (a0 / factor).max(A0_FLOOR * am);
            lambda0 = (lambda0 / factor).max(A0_FLOOR * am);
            (alpha, beta, rho) = coefficients(a0, am);
            // Restart from rest at the current displacement; a new Rayleigh window.
            u_prev.copy_from_slice(&u);
            (growth_run, growth_total) = (0, 1.0);
            hold = 0;
            window_valid = false;
            settled = false;
            next_refresh = it + 1;
        }

        if let Some(p) = progress.as_mut() {
            if it % progress_every == 0 {
                let frac = if iterations < load {
                    0.2 * iterations as f64 / load as f64
                } else if estimate_after_load > params.tolerance && estimate > 0.0 {
                    let done = (estimate_after_load / estimate).ln() / (estimate_after_load / params.tolerance).ln();
                    0.2 + 0.8 * done.clamp(0.0, 1.0)
                } else {
                    0.99
                };
                p(
                    frac,
                    &format!("iteration {iterations}, error estimate {estimate:.2e} m (ε = {:.1e})", params.tolerance),
                );
            }
        }
        if hold >= params.hold_iterations.max(1) {
            status = Status::Converged;
            break;
        }
    }
    let loop_seconds = t0.elapsed().as_secs_f64();
    history.push(DrSample {
        iteration: iterations,
        a0,
        rho,
        rayleigh_quotient: rayleigh,
        error_estimate: estimate,
        max_du,
        raised_elements: 0,
    });
    // Forces at the final state, for reactions.
    let check = model.internal_forces_into(&u, &mut ws, &mut f);
    if !check.ok() {
        return Err(Error::one(diagnose(model, &check, iterations, load, &mass)));
    }
    mass.fictitious = fm.mass.iter().sum();
    let contact = match (model.contact.as_deref(), &contact_state) {
        (Some(c), Some(cs)) => Some(cs.report(c, &model.nodes, &u, loop_seconds)),
        _ => None,
    };
    let reactions = model.reactions(&f);
    Ok(DrResult {
        status,
        u,
        f_int: f,
        reactions,
        iterations,
        error_estimate: estimate,
        max_du,
        am,
        a0,
        rho,
        rho_c,
        rho_inf,
        load_iterations: load,
        history,
        mass,
        wall_seconds: loop_seconds,
        ns_per_element_iteration: loop_seconds * 1e9 / (iterations.max(1) as f64 * model.num_elements().max(1) as f64),
        contact,
    })
}

/// ‖u^{n+1} − u^n‖∞ and Δu^{n+1}·Δu^n over the free DOFs of node chunk `c` (the update's
/// reductions, recomputed after a contact correction).
fn step_norms(c: usize, u_next: &[[f64; 3]], u: &[[f64; 3]], u_prev: &[[f64; 3]], free: &[[f64; 3]]) -> (f64, f64) {
    let first = c * NODE_CHUNK;
    let last = (first + NODE_CHUNK).min(u.len());
    let (mut dmax, mut dot) = (0.0f64, 0.0f64);
    for i in first..last {
        for d in 0..3 {
            let du = free[i][d] * (u_next[i][d] - u[i][d]);
            dmax = dmax.max(du.abs());
            dot += du * (u[i][d] - u_prev[i][d]);
        }
    }
    (dmax, dot)
}
