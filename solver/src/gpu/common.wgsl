// Shared declarations of the GPU backend (prepended to every shader by gpu/mod.rs).

// Per-batch parameters, written by the host between batches (never inside one).
struct Params {
    n_nodes: u32,
    n_elems: u32,
    // 0: TLED (central difference), 1: DR.
    mode: u32,
    // Index in `partials` of the fully reduced value of one iteration.
    final_index: u32,
    // TLED: Δt; DR: pseudo-time step of the load curves.
    t_scale: f32,
    // TLED: mass-proportional damping α [1/s].
    damping: f32,
    // 1: every curve at its end value (DR without a loading phase).
    load_now: u32,
    // DR: iterations of the loading phase L.
    load_iters: u32,
    // DR iteration parameters α, β and ρ∞/(1 − ρ∞) of the termination estimate.
    alpha: f32,
    beta: f32,
    est_factor: f32,
    tolerance: f32,
    // DR: 1 once a refresh window lies entirely after loading.
    settled: u32,
    hold_needed: u32,
    _pad0: u32,
    _pad1: u32,
    // Load curves: (kind: 0 smooth345, 1 linear, 2 constant, duration, 0, 0).
    curves: array<vec4<f32>, 16>,
};

// Device-side loop state (one small storage buffer). `bad` is the smallest element index whose
// force was non-finite or whose J was ≤ 0 (0xffffffff: none); the force shader declares it atomic.
struct Ctrl {
    iter: u32,
    // 0 running; 2 DR converged; 3 DR growth watchdog; 4 bad element; 5 non-finite estimate.
    stop: u32,
    hold: u32,
    growth_run: u32,
    bad: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
    max_du: f32,
    prev_max_du: f32,
    dot: f32,
    ratio: f32,
    estimate: f32,
    growth_total: f32,
    kinetic: f32,
    vmax: f32,
    w_ext: f32,
    d_damp: f32,
    // Kahan compensations of w_ext and d_damp.
    w_ext_c: f32,
    d_damp_c: f32,
};

// The force shaders' view of Ctrl's first fields, with `bad` atomic.
struct CtrlA {
    iter: u32,
    stop: u32,
    hold: u32,
    growth_run: u32,
    bad: atomic<u32>,
};

const FREE: u32 = 0xffffffffu;

fn is_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

// Per-dispatch block parameters of the element and averaging passes.
struct BlockU {
    // First element of the block in its kernel's conn/pre arrays, and the block's size.
    elem_offset: u32,
    count: u32,
    // First slot of the block (model::Model::slot_offsets) and its first global element index.
    slot_offset: u32,
    first_global: u32,
    n_nodes: u32,
    // Averages: first element value, nodal field base (average index × n), CSR base in avg_inc.
    value_offset: u32,
    nodal_base: u32,
    inc_base: u32,
    // Averages: 0 ANP (V0 J), 1 IANP (V0 p).
    mode: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
};

// Neo-Hookean (docs/algorithms.md §1), shared by the hex8 and tet4 force shaders:
// P = a F + b cof(F), a = μ J^(−2/3), b = κ (J − 1) − a tr C / (3J). Returns cof(F), J, tr C,
// a and b.
struct NeoHookeanParts {
    cof: array<array<f32, 3>, 3>,
    jac: f32,
    tr_c: f32,
    ca: f32,
    cb: f32,
};

fn neo_hookean_parts(f_in: array<array<f32, 3>, 3>, mu: f32, kappa: f32) -> NeoHookeanParts {
    var f = f_in;
    var r: NeoHookeanParts;
    r.cof[0][0] = f[1][1] * f[2][2] - f[1][2] * f[2][1];
    r.cof[0][1] = f[1][2] * f[2][0] - f[1][0] * f[2][2];
    r.cof[0][2] = f[1][0] * f[2][1] - f[1][1] * f[2][0];
    r.cof[1][0] = f[0][2] * f[2][1] - f[0][1] * f[2][2];
    r.cof[1][1] = f[0][0] * f[2][2] - f[0][2] * f[2][0];
    r.cof[1][2] = f[0][1] * f[2][0] - f[0][0] * f[2][1];
    r.cof[2][0] = f[0][1] * f[1][2] - f[0][2] * f[1][1];
    r.cof[2][1] = f[0][2] * f[1][0] - f[0][0] * f[1][2];
    r.cof[2][2] = f[0][0] * f[1][1] - f[0][1] * f[1][0];
    r.jac = f[0][0] * r.cof[0][0] + f[0][1] * r.cof[0][1] + f[0][2] * r.cof[0][2];
    var tr_c = 0.0;
    for (var i = 0u; i < 3u; i++) {
        for (var j = 0u; j < 3u; j++) {
            tr_c += f[i][j] * f[i][j];
        }
    }
    r.tr_c = tr_c;
    r.ca = mu * pow(max(r.jac, 1e-30), -2.0 / 3.0);
    r.cb = kappa * (r.jac - 1.0) - r.ca * r.tr_c / (3.0 * r.jac);
    return r;
}
