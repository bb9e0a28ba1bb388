//! The DR control policy as one state machine, driven by the CPU loop ([`super::dr::run`]) and
//! the wgpu loop (`gpu::dr_run`): the loops do the arithmetic (forces, updates, reductions) and
//! hand the controller samples; it answers with decisions. It owns the A0 refresh (the Rayleigh
//! quotient's guard and the bound check on it), the termination estimate and its hold count,
//! the growth watchdog's detection and its response, and the history rows. The rules are those
//! of the [`super::dr`] module docs; the loops only carry them out (scale the masses by the
//! factor they are given, restart the motion, stop).

use super::dr::{coefficients, mode_radius, A0Mode, DrParams, DrSample, A0_FLOOR};

/// Density headroom: of the re-check, and of the raise after a quotient above Am.
pub const HEADROOM: f64 = 1.1;
/// Watchdog: growth ratio per iteration, the shortest run, and the total growth that trigger it.
pub const GROWTH_RATIO: f64 = 1.2;
pub const GROWTH_RUN: usize = 3;
pub const GROWTH_TOTAL: f64 = 100.0;

/// What the controller made of a window's Rayleigh quotient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Quotient {
    /// Taken as the slowest mode's eigenvalue (and as A0 in the adaptive mode).
    Accepted,
    /// Not usable (not finite, ≤ 0, or from a window at round-off level): the previous kept.
    Discarded,
    /// Above Am, which no Rayleigh quotient of M⁻¹K can be: the bound is exceeded. The loop
    /// must multiply every density by `factor`; the window does not count for termination.
    BoundExceeded { factor: f64 },
    /// After loading, more than [`DrControl::precision_floor`] times the smallest quotient
    /// accepted after loading (`smallest`): the window's increments are the round-off of the
    /// loop's arithmetic (f32 forces on the GPU backend), not the slowest mode (which the
    /// quotient approaches from above as the faster modes decay). Nothing is changed; the loop
    /// must stop with a diagnosis (its estimate from here on would rest on a meaningless A0).
    PrecisionFloor { smallest: f64 },
}

/// What the loop does after an iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    Continue,
    /// The estimate stayed below ε for the required iterations after loading.
    Converged,
    /// Geometric sign-alternating growth: multiply every density by `factor` and restart the
    /// motion from rest at the current displacement.
    Watchdog {
        factor: f64,
    },
    /// The estimate is not finite: stop with a diagnosis.
    NonFinite,
}

#[derive(Debug, Clone)]
pub struct DrControl {
    pub am: f64,
    mode: A0Mode,
    zeta: f64,
    tolerance: f64,
    hold_needed: usize,
    /// Loading length L [iterations].
    pub load: usize,
    refresh: usize,
    pub a0: f64,
    /// λ0: the slowest mode's eigenvalue as last estimated (for ρc).
    pub lambda0: f64,
    pub alpha: f64,
    pub beta: f64,
    pub rho: f64,
    pub rho_c: f64,
    pub rho_inf: f64,
    /// The latest quotient as computed (NaN before the first or if discarded).
    pub rayleigh: f64,
    pub estimate: f64,
    pub max_du: f64,
    pub next_refresh: usize,
    window_valid: bool,
    window_start: usize,
    settled: bool,
    hold: usize,
    growth_run: usize,
    growth_total: f64,
    /// Windows whose quotient exceeded Am.
    pub bound_exceeded: usize,
    /// Some(r): a quotient after loading above r times the smallest one accepted after loading
    /// is taken for round-off ([`Quotient::PrecisionFloor`]). Set by the wgpu loop (f32 forces);
    /// None on the CPU (f64), where [`Self::quotient`]'s round-off guard on the window suffices.
    pub precision_floor: Option<f64>,
    /// The smallest quotient accepted from a window after loading (NaN: none yet).
    smallest_after_load: f64,
}

impl DrControl {
    /// A fixed A0 outside (0, Am) is refused (Err with the value; the loop names the field).
    pub fn new(params: &DrParams, am: f64, load: usize) -> std::result::Result<Self, f64> {
        let a0 = match params.a0 {
            A0Mode::Fixed(a) if !(a > 0.0 && a < am) => return Err(a),
            A0Mode::Fixed(a) => a,
            A0Mode::Adaptive => super::dr::initial_a0(am),
        };
        let (alpha, beta, rho) = coefficients(a0, am);
        Ok(DrControl {
            am,
            mode: params.a0,
            zeta: params.zeta,
            tolerance: params.tolerance,
            hold_needed: params.hold_iterations.max(1),
            load,
            refresh: params.refresh_every.max(1),
            a0,
            lambda0: a0,
            alpha,
            beta,
            rho,
            rho_c: rho,
            rho_inf: rho,
            rayleigh: f64::NAN,
            estimate: f64::INFINITY,
            max_du: 0.0,
            next_refresh: 0,
            window_valid: false,
            window_start: 0,
            settled: false,
            hold: 0,
            growth_run: 0,
            growth_total: 1.0,
            bound_exceeded: 0,
            precision_floor: None,
            smallest_after_load: f64::NAN,
        })
    }

    /// The tolerance ε [m] of the termination estimate.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }
    /// A refresh is due at iteration `it`.
    pub fn refresh_due(&self, it: usize) -> bool {
        it == self.next_refresh
    }
    /// The window [k, it] gives a quotient (false at the start and right after a restart).
    pub fn window_valid(&self) -> bool {
        self.window_valid
    }
    /// The window began during loading (its quotient needs the prescribed DOFs held).
    pub fn window_in_loading(&self) -> bool {
        self.window_start < self.load
    }
    /// Termination may count iterations (a usable window lies entirely after loading).
    pub fn settled(&self) -> bool {
        self.settled
    }
    /// ρ∞/(1 − ρ∞): the estimate is this times ‖Δu‖∞.
    pub fn estimate_factor(&self) -> f64 {
        self.rho_inf / (1.0 - self.rho_inf)
    }

    /// The Rayleigh quotient of the closing window: `num / den` with `zmax` = max |u − u^k| and
    /// `umax` = max |u| over the free DOFs.
    pub fn quotient(&mut self, num: f64, den: f64, zmax: f64, umax: f64) -> Quotient {
        let q = num / den;
        self.rayleigh = q;
        let after_load = self.window_start >= self.load;
        let out = if !(q.is_finite() && q > 0.0 && den > 0.0 && zmax > 1e-10 * umax) {
            self.rayleigh = f64::NAN;
            Quotient::Discarded
        } else if self.precision_floor.is_some_and(|r| after_load && q > r * self.smallest_after_load) {
            return Quotient::PrecisionFloor { smallest: self.smallest_after_load };
        } else if q > self.am {
            // Clamping A0 to Am would end the damping (ρ = 0) and make the estimate vanish: a
            // false convergence. Make the masses heavier so the quotient sits below Am again.
            let factor = HEADROOM * q / self.am;
            self.masses_scaled(factor);
            self.bound_exceeded += 1;
            Quotient::BoundExceeded { factor }
        } else {
            self.lambda0 = q.max(A0_FLOOR * self.am);
            if after_load {
                self.smallest_after_load = self.smallest_after_load.min(q);
            }
            if self.mode == A0Mode::Adaptive {
                self.a0 = self.lambda0;
                self.set_coefficients();
            }
            Quotient::Accepted
        };
        match out {
            Quotient::BoundExceeded { .. } => (self.settled, self.hold) = (false, 0),
            _ if after_load => self.settled = true,
            _ => {}
        }
        out
    }

    /// Open the next window at iteration `it` (after the quotient, if any), and return the
    /// history row of this refresh.
    pub fn open_window(&mut self, it: usize, raised_elements: usize) -> DrSample {
        self.window_valid = true;
        self.window_start = it;
        self.next_refresh = it + self.refresh;
        self.sample(it, raised_elements)
    }

    /// A history row of the current state.
    pub fn sample(&self, iteration: usize, raised_elements: usize) -> DrSample {
        DrSample {
            iteration,
            a0: self.a0,
            rho: self.rho,
            rayleigh_quotient: self.rayleigh,
            error_estimate: self.estimate,
            max_du: self.max_du,
            raised_elements,
        }
    }

    /// ρc, ρ∞ of the current parameters (before an iteration; the wgpu loop before a batch).
    pub fn update_radius(&mut self) {
        self.rho_c = mode_radius(self.alpha, self.beta, self.lambda0);
        self.rho_inf = self.rho_c + self.zeta * (1.0 - self.rho_c);
    }

    /// One iteration done: `iterations` performed, ‖Δu‖∞ of it and Δu^{n+1}·Δu^n (the CPU loop;
    /// the wgpu loop counts on the device with the same rules, see [`Self::device_batch`]).
    pub fn iteration(&mut self, iterations: usize, max_du: f64, dot: f64) -> Decision {
        let prev = if iterations <= 1 { 0.0 } else { self.max_du };
        self.max_du = max_du;
        self.update_radius();
        self.estimate = self.estimate_factor() * max_du;
        if !self.estimate.is_finite() {
            return Decision::NonFinite;
        }
        if self.settled && iterations >= self.load {
            self.hold = if self.estimate < self.tolerance { self.hold + 1 } else { 0 };
        }
        let ratio = if prev > 0.0 { max_du / prev } else { 0.0 };
        if ratio > GROWTH_RATIO && dot < 0.0 {
            self.growth_run += 1;
            self.growth_total *= ratio;
        } else {
            (self.growth_run, self.growth_total) = (0, 1.0);
        }
        if self.growth_run >= GROWTH_RUN && self.growth_total > GROWTH_TOTAL {
            return Decision::Watchdog { factor: self.watchdog(ratio, iterations) };
        }
        if self.hold >= self.hold_needed {
            return Decision::Converged;
        }
        Decision::Continue
    }

    /// The state the device reached after a batch (its own estimate and ‖Δu‖∞).
    pub fn device_batch(&mut self, max_du: f64, estimate: f64) {
        self.max_du = max_du;
        self.estimate = estimate;
    }

    /// The watchdog fired with the last growth ratio `ratio` after `iterations`: the unstable
    /// mode's eigenvalue follows from it (z = −ratio in z² − (1 + β − αλ) z + β = 0), every
    /// density is multiplied by max(4, 2λ/Am), and the motion restarts from rest with a new
    /// window at once. Returns the factor.
    pub fn watchdog(&mut self, ratio: f64, iterations: usize) -> f64 {
        let lambda_unstable = (1.0 + self.beta + ratio + self.beta / ratio) / self.alpha;
        let factor = (2.0 * lambda_unstable / self.am).max(4.0);
        self.masses_scaled(factor);
        (self.growth_run, self.growth_total) = (0, 1.0);
        self.hold = 0;
        self.window_valid = false;
        self.settled = false;
        self.next_refresh = iterations;
        factor
    }

    /// Every density was multiplied by `factor`: every eigenvalue falls by it (a fixed A0 keeps
    /// its place in the spectrum).
    fn masses_scaled(&mut self, factor: f64) {
        self.a0 = (self.a0 / factor).max(A0_FLOOR * self.am);
        self.lambda0 = (self.lambda0 / factor).max(A0_FLOOR * self.am);
        self.smallest_after_load /= factor;
        self.set_coefficients();
    }

    fn set_coefficients(&mut self) {
        (self.alpha, self.beta, self.rho) = coefficients(self.a0, self.am);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctl(load: usize) -> DrControl {
        let p = DrParams {
            tolerance: 1e-6,
            hold_iterations: 3,
            refresh_every: 10,
            load_iterations: load,
            ..Default::default()
        };
        DrControl::new(&p, 1000.0, load).unwrap()
    }

    /// The GPU's column DR (ε = 1e-7 m, recorded quotients of the windows after loading, one
    /// per 100 iterations, up to 353 1/s², below this test's Am): with the precision-floor check
    /// the controller stops at the first quotient above 4× the smallest (29.7 against 4.43),
    /// before A0 follows the round-off up (on the device to 21,066 1/s², where the estimate
    /// claimed convergence); without it (the CPU's setting) every one of them is accepted.
    #[test]
    fn a_climbing_quotient_after_loading_is_the_precision_floor() {
        let recorded = [4.44, 4.43, 4.44, 4.46, 4.51, 4.60, 4.83, 5.37, 7.36, 12.6, 29.7, 91.3, 353.0];
        for check in [None, Some(4.0)] {
            let mut c = ctl(5);
            c.precision_floor = check;
            c.open_window(0, 0);
            // a window during loading does not count (nor start the minimum)
            assert_eq!(c.quotient(0.5, 1.0, 1e-3, 1e-2), Quotient::Accepted);
            let mut stopped = None;
            for (k, &q) in recorded.iter().enumerate() {
                c.open_window(10 * (k + 1), 0);
                match c.quotient(q, 1.0, 1e-3, 1e-2) {
                    Quotient::Accepted => assert_eq!(c.a0, q),
                    Quotient::PrecisionFloor { smallest } => {
                        assert_eq!(smallest, 4.43);
                        stopped = Some(q);
                        break;
                    }
                    other => panic!("{other:?}"),
                }
            }
            assert_eq!(stopped, check.map(|_| 29.7), "precision floor check {check:?}");
        }
    }

    /// Recorded samples: a quotient above Am (the clamped-A0 false convergence) asks for heavier
    /// masses and keeps the run from converging until a later window gives a usable quotient;
    /// the hold then counts; a geometric sign-alternating growth fires the watchdog.
    #[test]
    fn decisions_on_recorded_samples() {
        let mut c = ctl(0);
        c.open_window(0, 0);
        // window after loading, quotient 1.6 Am: before, A0 was clamped to Am (ρ = 0) and the
        // estimate ζ/(1 − ζ)‖Δu‖ counted for termination
        match c.quotient(1600.0, 1.0, 1e-3, 1e-2) {
            Quotient::BoundExceeded { factor } => assert!((factor - HEADROOM * 1.6).abs() < 1e-12),
            q => panic!("{q:?}"),
        }
        assert!(!c.settled() && c.a0 < c.am);
        for k in 11..20 {
            assert_eq!(c.iteration(k, 1e-12, 1.0), Decision::Continue, "converged on a clamped A0");
        }
        c.open_window(10, 0);
        assert_eq!(c.quotient(2.0, 1.0, 1e-3, 1e-2), Quotient::Accepted);
        assert!(c.settled() && c.a0 == 2.0);
        c.open_window(20, 0);
        let tiny = 1e-9;
        assert_eq!(c.iteration(21, tiny, 1.0), Decision::Continue);
        assert_eq!(c.iteration(22, tiny, 1.0), Decision::Continue);
        assert_eq!(c.iteration(23, tiny, 1.0), Decision::Converged);
        // discarded quotients keep the previous A0
        assert_eq!(c.quotient(f64::NAN, 1.0, 1e-3, 1e-2), Quotient::Discarded);
        assert_eq!(c.quotient(5.0, 1.0, 1e-14, 1e-2), Quotient::Discarded);
        assert!(c.a0 == 2.0 && c.rayleigh.is_nan());

        // watchdog: ×2 growth with alternating sign, 3 in a row and > 100× in all
        let mut c = ctl(0);
        c.open_window(0, 0);
        let mut du = 1e-6;
        let mut d = Decision::Continue;
        for k in 1..=10 {
            d = c.iteration(k, du, if k > 1 { -1.0 } else { 1.0 });
            if d != Decision::Continue {
                break;
            }
            du *= 2.0;
        }
        let Decision::Watchdog { factor } = d else { panic!("{d:?}") };
        assert!(factor >= 4.0 && !c.window_valid() && !c.settled());
        assert_eq!(c.next_refresh, 8);
    }

    #[test]
    fn no_termination_during_loading_or_before_a_window_after_it() {
        let mut c = ctl(50);
        c.open_window(0, 0);
        assert_eq!(c.quotient(2.0, 1.0, 1e-3, 1e-2), Quotient::Accepted);
        assert!(!c.settled(), "the window began in the loading phase");
        for k in 1..60 {
            assert_eq!(c.iteration(k, 1e-12, 1.0), Decision::Continue);
        }
    }

    #[test]
    fn a_fixed_a0_outside_the_bounds_is_refused() {
        let p = DrParams { a0: A0Mode::Fixed(2000.0), ..Default::default() };
        assert_eq!(DrControl::new(&p, 1000.0, 0).unwrap_err(), 2000.0);
    }
}
