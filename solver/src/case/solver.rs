//! `[solver]`: the solver type and its parameters (TLED time step, DR parameters).

use super::*;

/// The fields that belong to one solver type: TLED needs `end_time` and must not carry DR
/// fields; DR must not carry TLED fields. Returns the validated DR parameters (the defaults of
/// [`DrParams::default`] for the fields not given; defaults for a TLED case), and the Newton
/// parameters (defaults unless `type = "newton"`).
pub(super) fn solver_kind_fields(s: &SolverSpec, file: &Path, c: &mut Collector) -> (DrParams, NewtonParams) {
    let mut dr = DrParams::default();
    let mut newton = NewtonParams::default();
    if s.kind != SolverKind::Newton && s.increments.is_some() {
        c.push(
            Diagnostic::new(format!("solver.increments is a Newton field; this case has type = \"{}\"", s.kind.name()))
                .in_file(file)
                .at("solver.increments")
                .hint(
                    "set solver.type = \"newton\", or remove the field (DR ramps the load over solver.load_iterations)",
                ),
        );
    }
    let tled_fields: [(&str, bool); 7] = [
        ("end_time", s.end_time.is_some()),
        ("dt_safety", s.dt_safety.is_some()),
        ("dt", s.dt.is_some()),
        ("damping", s.damping != 0.0),
        ("allow_unstable_dt", s.allow_unstable_dt),
        ("check_every", s.check_every != 100),
        ("mass_scaling", s.mass_scaling.is_some()),
    ];
    let dr_fields: [(&str, bool); 8] = [
        ("tolerance", s.tolerance.is_some()),
        ("max_iterations", s.max_iterations.is_some()),
        ("load_iterations", s.load_iterations.is_some()),
        ("refresh_every", s.refresh_every.is_some()),
        ("a0", s.a0.is_some()),
        ("zeta", s.zeta.is_some()),
        ("hold_iterations", s.hold_iterations.is_some()),
        ("mirror_symmetry", s.mirror_symmetry.is_some()),
    ];
    match s.kind {
        SolverKind::Tled => {
            match s.end_time {
                Some(t) => in_range(c, file, "solver.end_time", t, t > 0.0 && t.is_finite(), "must be > 0 s"),
                None => c.push(
                    Diagnostic::new("solver.end_time [s] is required for type = \"tled\"")
                        .in_file(file)
                        .at("solver.end_time"),
                ),
            }
            for (name, given) in dr_fields {
                if given {
                    c.push(
                        Diagnostic::new(format!(
                            "solver.{name} is a dynamic-relaxation field; this case has type = \"tled\""
                        ))
                        .in_file(file)
                        .at(format!("solver.{name}"))
                        .hint("set solver.type = \"dr\", or remove the field"),
                    );
                }
            }
        }
        SolverKind::Newton => {
            for (name, given) in tled_fields.iter().chain(&dr_fields[2..]) {
                if *given {
                    c.push(
                        Diagnostic::new(format!(
                            "solver.{name} is not a Newton field (type = \"newton\" takes tolerance, max_iterations and increments)"
                        ))
                        .in_file(file)
                        .at(format!("solver.{name}"))
                        .hint("remove it, or set solver.type to the solver it belongs to"),
                    );
                }
            }
            if let Some(v) = s.tolerance {
                in_range(c, file, "solver.tolerance", v, v > 0.0 && v <= 1.0, "must be in (0, 1] m");
                newton.tolerance = v;
            }
            int_field(c, file, "max_iterations", s.max_iterations, 1, 1000, &mut newton.max_iterations);
            int_field(c, file, "increments", s.increments, 1, 100_000, &mut newton.increments);
        }
        SolverKind::Dr => {
            for (name, given) in tled_fields {
                if given {
                    c.push(
                        Diagnostic::new(format!(
                            "solver.{name} is a TLED field; type = \"dr\" chooses its own damping and pseudo time step"
                        ))
                        .in_file(file)
                        .at(format!("solver.{name}"))
                        .hint("remove it (DR runs until solver.tolerance is reached or solver.max_iterations)"),
                    );
                }
            }
            if let Some(v) = s.tolerance {
                in_range(c, file, "solver.tolerance", v, v > 0.0 && v <= 1.0, "ε must be in (0, 1] m");
                dr.tolerance = v;
            }
            int_field(c, file, "max_iterations", s.max_iterations, 1, 1_000_000_000, &mut dr.max_iterations);
            int_field(c, file, "load_iterations", s.load_iterations, 0, 1_000_000_000, &mut dr.load_iterations);
            int_field(c, file, "refresh_every", s.refresh_every, 10, 100_000, &mut dr.refresh_every);
            int_field(c, file, "hold_iterations", s.hold_iterations, 1, 1_000_000, &mut dr.hold_iterations);
            if dr.load_iterations >= dr.max_iterations {
                c.push(
                    Diagnostic::new(format!(
                        "solver.load_iterations = {} must be below solver.max_iterations = {}",
                        dr.load_iterations, dr.max_iterations
                    ))
                    .in_file(file)
                    .at("solver.load_iterations"),
                );
            }
            if let Some(z) = s.zeta {
                in_range(c, file, "solver.zeta", z, (0.0..1.0).contains(&z), "ζ must be in [0, 1)");
                dr.zeta = z;
            }
            if let Some(a0) = s.a0 {
                // The upper limit Am depends on the mesh; the run checks it and names the field.
                in_range(c, file, "solver.a0", a0, a0 > 0.0 && a0.is_finite(), "A0 must be > 0 1/s²");
                dr.a0 = A0Mode::Fixed(a0);
            }
        }
    }
    (dr, newton)
}

/// An integer field in [lo, hi] into `target` (where given); out of range: an error naming it.
fn int_field(c: &mut Collector, file: &Path, name: &str, v: Option<usize>, lo: usize, hi: usize, target: &mut usize) {
    if let Some(v) = v {
        if v < lo || v > hi {
            c.push(
                Diagnostic::new(format!("solver.{name} = {v} is out of range: must be in [{lo}, {hi}]"))
                    .in_file(file)
                    .at(format!("solver.{name}")),
            );
        }
        *target = v;
    }
}

/// `[solver]`, validated: the DR and Newton parameters (defaults where another solver is
/// chosen) and the TLED time step.
pub(super) fn validate(s: &SolverSpec, file: &Path, c: &mut Collector) -> (DrParams, NewtonParams, TimeStep) {
    let (dr, newton) = solver_kind_fields(s, file, c);
    in_range(c, file, "solver.damping", s.damping, s.damping >= 0.0 && s.damping.is_finite(), "must be ≥ 0");
    in_range(
        c,
        file,
        "solver.hourglass_kappa",
        s.hourglass_kappa,
        s.hourglass_kappa >= 0.0 && s.hourglass_kappa <= 1.0,
        "κ_HG must be in [0, 1]",
    );
    let time_step = match (s.dt_safety, s.dt) {
        (Some(_), Some(_)) => {
            c.push(
                Diagnostic::new("give either solver.dt_safety or solver.dt, not both").in_file(file).at("solver.dt"),
            );
            TimeStep::Safety(0.9)
        }
        (None, Some(dt)) => {
            in_range(c, file, "solver.dt", dt, dt > 0.0 && dt.is_finite(), "must be > 0 s");
            TimeStep::Explicit(dt)
        }
        (safety, None) => {
            let sf = safety.unwrap_or(0.9);
            let ok = sf > 0.0 && (sf <= 1.0 || s.allow_unstable_dt) && sf.is_finite();
            in_range(c, file, "solver.dt_safety", sf, ok, "must be in (0, 1] (above 1 only with allow_unstable_dt)");
            TimeStep::Safety(sf)
        }
    };
    if s.check_every == 0 {
        c.push(Diagnostic::new("solver.check_every = 0 must be ≥ 1").in_file(file).at("solver.check_every"));
    }
    if let Some(f) = s.mass_scaling {
        in_range(c, file, "solver.mass_scaling", f, (1.0..=1000.0).contains(&f), "must be in [1, 1000] (1: off)");
    }
    (dr, newton, time_step)
}
