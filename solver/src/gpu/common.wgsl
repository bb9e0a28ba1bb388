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
