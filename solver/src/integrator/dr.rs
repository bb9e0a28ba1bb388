//! Adaptive Dynamic Relaxation (docs/algorithms.md §3): the steady state of `M ü + c M u̇ + F(u) = R`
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
//! every A0 refresh (every `refresh_every` iterations) the bound is recomputed in the current
//! configuration, for every formulation: hex8_ui from its own tangent bound, hex8_full and the
//! tets as the initial bound times the growth of the pointwise tangent ([`super::bound`]); every
//! element whose bound exceeds Am gets its density raised to 1.1 k_e(u)/Am (10 % headroom, so
//! slowly growing elements are not raised at every check). Before, hex8_full had no re-check:
//! a near-incompressible cube compressed to half its length stopped with NaN for most
//! `load_iterations` (tests/dr_guard.rs). The same refresh checks the hex8_full corners for
//! inversion ([`corner_inversion`]), as does the end of the run.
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
//! accepted one is floored at 1e-12 Am (A0 ≤ 0 would give ρ ≥ 1: no damping, divergence). A
//! quotient above Am is no estimate of the slowest mode at all: no Rayleigh quotient of M⁻¹K
//! exceeds its largest eigenvalue, so Am is exceeded (a bound too low for the deformed state,
//! or a window too short for the high modes to decay). Clamping A0 to Am there, as before,
//! set ρ = 0 and made the termination estimate vanish: a false "converged". Instead every
//! density is multiplied by 1.1 q/Am (reported as `quotient_mass_raises`), and the window does
//! not count for termination. The initial A0, before the first quotient, is [`initial_a0`].
//! With f32 forces (the wgpu loop) the increments reach their round-off long before f64's 1e-10
//! guard: the quotient then climbs instead of falling, and A0 would follow it up until the
//! estimate claims convergence. That loop therefore stops with a diagnosis (naming a tolerance it
//! can reach) at the first window after loading whose quotient exceeds 4× the smallest accepted
//! after loading ([`super::control::Quotient::PrecisionFloor`]).
//! The rules live in one state machine, [`super::control::DrControl`], which the CPU loop here
//! and the wgpu loop both drive.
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

use super::control::{Decision, DrControl, Quotient};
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
    /// Raises of every density after a Rayleigh quotient above Am.
    pub quotient_raises: usize,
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
const RECHECK_HEADROOM: f64 = super::control::HEADROOM;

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
    /// Per block: None where the block has a current-configuration bound of its own; otherwise
    /// its re-check multiplies the initial bound by the growth of [`super::bound::bound_growth`].
    growth: Vec<Option<Growth>>,
}

/// What the re-check of a block without a current-configuration bound of its own needs.
#[derive(Debug, Clone)]
struct Growth {
    /// Initial bound coefficients (times `bound_factor`).
    initial: Vec<f64>,
    /// The reference part of the growth measure, built once.
    reference: super::bound::Reference,
}

/// The first element (lowest global index) of a block with a corner check (hex8_full: see
/// [`crate::element::Kernel::corner_jacobian`]) whose corner Jacobian is ≤ 0 or not finite,
/// as a failed element check; None if every corner is positive. hex8_full's Gauss points do not see a
/// hex folded at a corner ([`crate::element::inversion`]). hex8_ui is left out: its one-point
/// kinematics has no corners, and the folds of its hourglass modes are the business of the
/// hourglass-energy warnings ([`super::result_warnings`]; a coarse bending or bi-material mesh
/// folds corners transiently and still converges to the right answer).
pub fn corner_inversion(model: &Model, u: &[[f64; 3]]) -> Option<ElementCheck> {
    for b in &model.blocks {
        if let Some((j, e)) = b.corner_jacobian(&model.nodes, u) {
            if !(j > 0.0) && e != usize::MAX {
                return Some(ElementCheck { min_j: j, element: b.first_element() + e, finite: j.is_finite() });
            }
        }
    }
    None
}

impl FictitiousMass {
    /// Densities for the configuration `u0` (normally the initial state): the larger of the
    /// reference and the tangent bound, times `bound_factor`, divided by Am.
    pub fn new(model: &Model, u0: &[[f64; 3]], bound_factor: f64) -> Result<Self> {
        let mut bounds: Vec<Vec<f64>> = model.blocks.iter().map(|b| vec![0.0; b.len()]).collect();
        let mut cur: Vec<Vec<f64>> = bounds.clone();
        let mut own_bound = Vec::with_capacity(model.blocks.len());
        let mut am = f64::INFINITY;
        for ((b, k), kc) in model.blocks.iter().zip(bounds.iter_mut()).zip(cur.iter_mut()) {
            b.eigenvalue_bound_coefficients(k);
            own_bound.push(b.current_eigenvalue_bound_coefficients(u0, kc));
            let rho = b.material().elastic.density;
            for (e, (ke, &kce)) in k.iter_mut().zip(kc.iter()).enumerate() {
                *ke = ke.max(kce) * bound_factor;
                if !(*ke > 0.0 && ke.is_finite()) {
                    return Err(Error::msg(format!(
                        "{} (block '{}') has no finite positive eigenvalue bound ({ke:e}): it is degenerate or inverted at the start",
                        model.element_label(b.first_element() + e),
                        b.name()
                    )));
                }
                am = am.min(*ke / rho);
            }
        }
        let density = bounds.iter().map(|k| k.iter().map(|ke| ke / am).collect()).collect();
        let growth = (model.blocks.iter().zip(&bounds).zip(own_bound))
            .map(|((b, k), own)| {
                (!own).then(|| Growth {
                    initial: k.clone(),
                    reference: super::bound::Reference::new(&b.material().law, &model.nodes, b.cells()),
                })
            })
            .collect();
        let mut fm = FictitiousMass { am, density, mass: vec![0.0; model.num_nodes()], bounds, bound_factor, growth };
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
            let factor = match &self.growth[bi] {
                None => {
                    b.current_eigenvalue_bound_coefficients(u, &mut self.bounds[bi]);
                    self.bound_factor
                }
                Some(gr) => {
                    let law = &b.material().law;
                    super::bound::bound_growth(law, &gr.reference, &model.nodes, u, b.cells(), &mut self.bounds[bi]);
                    for (g, k0) in self.bounds[bi].iter_mut().zip(&gr.initial) {
                        *g *= k0;
                    }
                    1.0
                }
            };
            for (k, rho) in self.bounds[bi].iter().zip(self.density[bi].iter_mut()) {
                let k = k * factor;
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
    diagnose_at(model, check, iteration, load, mass, None)
}

/// [`diagnose`] with the displacement field of the failing state, when the loop has it: a fold
/// in a nearly homogeneous field is then not blamed on the mesh.
pub fn diagnose_at(
    model: &Model,
    check: &ElementCheck,
    iteration: usize,
    load: usize,
    mass: &MassReport,
    u: Option<&[[f64; 3]]>,
) -> Diagnostic {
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
    let mut msg =
        format!("DR stopped at iteration {iteration} ({phase}): {what} in {}", model.element_label(check.element));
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
    } else if loading || mass.global_raises + mass.quotient_raises > 0 {
        // A slower ramp keeps each iteration's increment, and so the deformed-state stiffening
        // between two bound re-checks, smaller. (Not "refine the mesh": a state one element
        // represents exactly fails the same way on any mesh.)
        let raises = mass.global_raises + mass.quotient_raises;
        let cause = if raises > 0 {
            format!(
                "the deformed state outgrew the eigenvalue bound Am between re-checks (masses raised {raises} times) while the displacements ramped over {load} iterations"
            )
        } else {
            format!("loading too fast for the mesh (the displacements ramp over {load} iterations)")
        };
        let slower = (4 * load.max(250)).next_multiple_of(100);
        (cause, format!("set solver.load_iterations = {slower} (4× the ramp), or a shorter solver.refresh_every"))
    } else if let Some(dev) = u.map(|u| affine_deviation(&model.nodes, u)).filter(|&d| d < NEARLY_AFFINE) {
        // A nearly homogeneous state folds no element on a finer mesh either.
        (
            format!(
                "the iteration folded an element of a nearly homogeneous state (RMS deviation from the best affine field {:.1} %): not a mesh-resolution problem",
                100.0 * dev
            ),
            format!(
                "set solver.load_iterations = {} (a slower ramp) or a shorter solver.refresh_every, or check the boundary conditions",
                (4 * load.max(250)).next_multiple_of(100)
            ),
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

/// RMS deviation below which [`diagnose`] calls a displacement field nearly homogeneous, as a
/// share of the RMS displacement.
const NEARLY_AFFINE: f64 = 0.1;

/// RMS |u − (A X + b)| / RMS |u| for the least-squares affine field A X + b (0 for a
/// homogeneous deformation; NaN for u = 0 or a degenerate node cloud).
pub fn affine_deviation(nodes: &[[f64; 3]], u: &[[f64; 3]]) -> f64 {
    // normal equations of the fit in the basis (X − X̄, 1), one 4 × 4 solve for all three components
    let n = nodes.len().max(1) as f64;
    let mean: [f64; 3] = std::array::from_fn(|d| nodes.iter().map(|x| x[d]).sum::<f64>() / n);
    let mut ata = nalgebra::Matrix4::<f64>::zeros();
    let mut atu = nalgebra::Matrix4x3::<f64>::zeros();
    for (x, ui) in nodes.iter().zip(u) {
        let p = nalgebra::Vector4::new(x[0] - mean[0], x[1] - mean[1], x[2] - mean[2], 1.0);
        ata += p * p.transpose();
        for d in 0..3 {
            for r in 0..4 {
                atu[(r, d)] += p[r] * ui[d];
            }
        }
    }
    let Some(inv) = ata.try_inverse() else { return f64::NAN };
    let coef = inv * atu;
    let (mut res, mut norm) = (0.0, 0.0);
    for (x, ui) in nodes.iter().zip(u) {
        let p = nalgebra::Vector4::new(x[0] - mean[0], x[1] - mean[1], x[2] - mean[2], 1.0);
        for d in 0..3 {
            let fit: f64 = (0..4).map(|r| p[r] * coef[(r, d)]).sum();
            res += (ui[d] - fit).powi(2);
            norm += ui[d] * ui[d];
        }
    }
    (res / norm).sqrt()
}

/// The controller for this run; a fixed A0 outside (0, Am) is refused naming `solver.a0`.
pub(crate) fn controller(params: &DrParams, am: f64, load: usize) -> Result<DrControl> {
    DrControl::new(params, am, load).map_err(|a| {
        Error::one(
            Diagnostic::new(format!(
                "a0 = {a:e} 1/s² must lie in (0, Am) with Am = {am:e} 1/s² for this mesh and material"
            ))
            .at("solver.a0")
            .hint("run the adaptive variant (no solver.a0) once: its summary reports A0 and Am"),
        )
    })
}

/// The diagnosis of [`Quotient::PrecisionFloor`] at the refresh of iteration `it`: the error
/// estimate there (with the A0 of the last batch, which may already be somewhat above the slowest
/// mode's: the estimate is then low, hence the factor 10) and a tolerance the loop can reach,
/// 10× that estimate rounded up to one digit.
fn precision_floor(ctl: &DrControl, smallest: f64, it: usize) -> Diagnostic {
    let x = 10.0 * ctl.estimate;
    let digit = 10f64.powf(x.log10().floor());
    let reachable = (x / digit).ceil() * digit;
    Diagnostic::new(format!(
        "DR stopped at iteration {it}: the increments reached the precision floor of the GPU backend's f32 forces before the error estimate reached ε = {:e} m: the Rayleigh quotient of the last window is {:.3e} 1/s², {:.1}× the smallest after loading ({:.3e} 1/s², the slowest mode), which is the mark of round-off, not of a mode (with that quotient as A0 the estimate would fall and claim a convergence that did not happen); the error estimate at this floor is {:.2e} m",
        ctl.tolerance(),
        ctl.rayleigh,
        ctl.rayleigh / smallest,
        smallest,
        ctl.estimate
    ))
    .at("solver.tolerance")
    .hint(format!(
        "run the case on the CPU backend (--backend cpu, f64), or set solver.tolerance = {reachable:.0e} (10× the estimate at the floor) for the GPU backend"
    ))
}

/// One A0 refresh at the state (u, F(u)) against the window's fixed point (u_k, f_k), shared by
/// the CPU and wgpu loops: the corner-inversion check, the Rayleigh quotient over the free DOFs
/// (handed to the controller, which may ask for heavier masses), and the element bound
/// re-check. Returns the number of elements the re-check raised. `w`, `f_w`: scratch.
#[allow(clippy::too_many_arguments)]
pub(crate) fn refresh(
    model: &Model,
    ctl: &mut DrControl,
    fm: &mut FictitiousMass,
    mass: &mut MassReport,
    u: &[[f64; 3]],
    f: &[[f64; 3]],
    u_k: &[[f64; 3]],
    f_k: &[[f64; 3]],
    free: &[[f64; 3]],
    w: &mut [[f64; 3]],
    f_w: &mut [[f64; 3]],
    ws: &mut crate::model::Workspace,
) -> Result<usize> {
    let it = ctl.next_refresh;
    if let Some(bad) = corner_inversion(model, u) {
        return Err(Error::one(diagnose_at(model, &bad, it, ctl.load, mass, Some(u))));
    }
    if !ctl.window_valid() {
        return Ok(0);
    }
    // While the prescribed DOFs moved in the window, F(u^n) − F(u^k) also holds K_fc Δu_c,
    // which is no part of the free-DOF spectrum: take the force difference at w = u^n with the
    // prescribed DOFs held at their u^k values instead (one extra force evaluation per refresh
    // during loading).
    let cons = &model.constraints;
    let mut f_num: &[[f64; 3]] = f;
    if ctl.window_in_loading() {
        w.copy_from_slice(u);
        for k in 0..cons.len() {
            let (i, d) = (cons.node[k] as usize, cons.dof[k] as usize);
            w[i][d] = u_k[i][d];
        }
        if model.internal_forces_into(w, ws, f_w).ok() {
            f_num = f_w;
        }
    }
    // Rayleigh quotient over the free DOFs, serial in node order (deterministic).
    let (mut num, mut den, mut zmax, mut umax) = (0.0, 0.0, 0.0f64, 0.0f64);
    for i in 0..u.len() {
        for d in 0..3 {
            let z = free[i][d] * (u[i][d] - u_k[i][d]);
            num += z * (f_num[i][d] - f_k[i][d]);
            den += fm.mass[i] * z * z;
            zmax = zmax.max(z.abs());
            umax = umax.max(u[i][d].abs());
        }
    }
    match ctl.quotient(num, den, zmax, umax) {
        Quotient::BoundExceeded { factor } => {
            fm.scale(model, factor);
            mass.quotient_raises += 1;
        }
        Quotient::PrecisionFloor { smallest } => return Err(Error::one(precision_floor(ctl, smallest, it))),
        Quotient::Accepted | Quotient::Discarded => {}
    }
    let raised = fm.recheck(model, u);
    mass.element_raises += raised;
    Ok(raised)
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
    let mut ctl = controller(params, am, load)?;

    let nchunks = n.div_ceil(NODE_CHUNK);
    let mut chunk_red = vec![(0.0f64, 0.0f64); nchunks];
    let mut ws = model.workspace();
    // Grown as it fills: max_iterations is a limit, not a plan (1e9 would preallocate gigabytes).
    let mut history = Vec::with_capacity((params.max_iterations / params.refresh_every.max(1) + 2).min(1024));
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
            return Err(Error::one(diagnose_at(model, &check, it, load, &mass, Some(&u))));
        }
        if crate::interrupt::requested() {
            return Err(Error::one(crate::interrupt::diagnostic(&format!("DR iteration {it}"))));
        }
        if ctl.refresh_due(it) {
            let raised_now = refresh(
                model,
                &mut ctl,
                &mut fm,
                &mut mass,
                &u,
                &f,
                &u_k,
                &f_k,
                &free,
                &mut u_next,
                &mut f_w,
                &mut ws,
            )?;
            u_k.copy_from_slice(&u);
            f_k.copy_from_slice(&f);
            history.push(ctl.open_window(it, raised_now));
        }

        // u^{n+1} = u^n + β (u^n − u^{n−1}) − α F(u^n)/m on the free DOFs, fused with
        // ‖u^{n+1} − u^n‖∞ and Δu^{n+1}·Δu^n (per node chunk; max and the chunk-ordered sum are
        // independent of the thread count).
        let m_ref = &fm.mass;
        let (alpha, beta) = (ctl.alpha, ctl.beta);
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
        // Mirror symmetry: the update projected onto the symmetric fields (round-off asymmetry
        // removed; the constraints are mirror-symmetric, so they stay imposed), and the step's
        // norms those of the projected update.
        if let Some(m) = model.mirror.as_deref() {
            m.project(&mut u_next);
            for (ch, r) in chunk_red.iter_mut().enumerate() {
                *r = step_norms(ch, &u_next, &u, &u_prev, &free);
            }
        }
        // Contact: penetrating slave nodes back onto the master; the step's norms are then
        // those of the corrected update (a node held by the master does not count as moving).
        if let (Some(c), Some(cs)) = (model.contact.as_deref(), contact_state.as_mut()) {
            if c.enforce(cs, &model.nodes, &mut u_next).corrected > 0 {
                for (ch, r) in chunk_red.iter_mut().enumerate() {
                    *r = step_norms(ch, &u_next, &u, &u_prev, &free);
                }
            }
        }
        let max_du = chunk_red.iter().map(|r| r.0).fold(0.0, f64::max);
        let dot: f64 = chunk_red.iter().map(|r| r.1).sum();
        iterations = it + 1;
        std::mem::swap(&mut u_prev, &mut u);
        std::mem::swap(&mut u, &mut u_next);
        let decision = ctl.iteration(iterations, max_du, dot);
        if iterations == load.max(1) {
            estimate_after_load = ctl.estimate;
        }
        match decision {
            Decision::Continue | Decision::Converged => {}
            Decision::NonFinite => {
                return Err(Error::one(diagnose(
                    model,
                    &ElementCheck { min_j: check.min_j, element: check.element, finite: false },
                    it,
                    load,
                    &mass,
                )));
            }
            Decision::Watchdog { factor } => {
                fm.scale(model, factor);
                mass.global_raises += 1;
                // Restart from rest at the current displacement.
                u_prev.copy_from_slice(&u);
            }
        }

        if let Some(p) = progress.as_mut() {
            if it % progress_every == 0 {
                let estimate = ctl.estimate;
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
        if decision == Decision::Converged {
            status = Status::Converged;
            break;
        }
    }
    let loop_seconds = t0.elapsed().as_secs_f64();
    history.push(ctl.sample(iterations, 0));
    // Forces at the final state, for reactions.
    let check = model.internal_forces_into(&u, &mut ws, &mut f);
    if !check.ok() {
        return Err(Error::one(diagnose_at(model, &check, iterations, load, &mass, Some(&u))));
    }
    if let Some(bad) = corner_inversion(model, &u) {
        return Err(Error::one(diagnose_at(model, &bad, iterations, load, &mass, Some(&u))));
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
        error_estimate: ctl.estimate,
        max_du: ctl.max_du,
        am,
        a0: ctl.a0,
        rho: ctl.rho,
        rho_c: ctl.rho_c,
        rho_inf: ctl.rho_inf,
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
