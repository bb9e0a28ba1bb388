// Per node: gather the element slots through the node → slot incidence (CSR, fixed order, no
// atomics), then the displacement update (TLED central difference or DR), the prescribed DOFs
// (curve values computed here per iteration), and this workgroup's partial reductions.
// TLED partials: (Σ m v², max v², Σ support work, 0); DR: (max |Δu|, Σ Δu^{n+1}·Δu^n, 0, 0).

struct NodeData {
    // TLED: (A, β = −C, 0, m) of u^{n+1} = u^n + β (u^n − u^{n−1}) − A F, the central
    // difference written in increments (B + C = 1 exactly, so a state at rest stays at rest in
    // f32); DR: (1/m, 0, 0, m).
    coef: vec4<f32>,
    // Prescribed values per DOF (0 for free DOFs).
    value: vec4<f32>,
    // Curve index per DOF, FREE for free DOFs.
    curve: vec4<u32>,
};

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> slots: array<f32>;
// n + 1 offsets, then the slot indices.
@group(0) @binding(2) var<storage, read> inc: array<u32>;
@group(0) @binding(3) var<storage, read_write> u: array<f32>;
@group(0) @binding(4) var<storage, read> nodes: array<NodeData>;
@group(0) @binding(5) var<storage, read_write> partials: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> ctrl: Ctrl;
@group(0) @binding(7) var<storage, read_write> force: array<f32>;

var<workgroup> red: array<vec4<f32>, 256>;

fn curve_value(c: u32, t: f32) -> f32 {
    if (P.load_now != 0u) {
        return 1.0;
    }
    let cv = P.curves[c];
    let kind = u32(cv.x);
    if (kind == 2u) {
        return 1.0;
    }
    let s = clamp(t / cv.y, 0.0, 1.0);
    if (kind == 0u) {
        return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
    }
    return s;
}

fn combine(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    if (P.mode == 0u) {
        return vec4<f32>(a.x + b.x, max(a.y, b.y), a.z + b.z, 0.0);
    }
    return vec4<f32>(max(a.x, b.x), a.y + b.y, 0.0, 0.0);
}

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
        @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    let wg = wid.x + wid.y * nwg.x;
    // Nothing moves once the batch is stopped or an element was flagged (the state stays u^n
    // for the diagnosis).
    let running = ctrl.stop == 0u && ctrl.bad == FREE;
    let iter = ctrl.iter;
    var r = vec4<f32>(0.0);
    if (i < P.n_nodes && running) {
        let n3 = 3u * P.n_nodes;
        var f = vec3<f32>(0.0);
        let o0 = inc[i];
        let o1 = inc[i + 1u];
        for (var k = o0; k < o1; k++) {
            let s = inc[P.n_nodes + 1u + k];
            f += vec3<f32>(slots[3u * s], slots[3u * s + 1u], slots[3u * s + 2u]);
        }
        let nd = nodes[i];
        let t_next = P.t_scale * f32(iter + 1u);
        for (var d = 0u; d < 3u; d++) {
            force[3u * i + d] = f[d];
            let ih = 3u * i + d;
            let hi = u[ih];
            let lo = u[n3 + ih];
            let du_old = u[2u * n3 + ih];
            var du: f32;
            if (nd.curve[d] == FREE) {
                if (P.mode == 0u) {
                    du = nd.coef.y * du_old - nd.coef.x * f[d];
                    // v (times 2Δt) = u^{n+1} − u^{n−1}
                    let v = du + du_old;
                    r.x += nd.coef.w * v * v;
                    r.y = max(r.y, v * v);
                } else {
                    du = P.beta * du_old - P.alpha * nd.coef.x * f[d];
                    r.x = max(r.x, abs(du));
                    r.y += du * du_old;
                }
                // u += Δu, compensated (Fast2Sum): hi + lo carries the low bits f32 drops.
                let y = du + lo;
                let t = hi + y;
                u[n3 + ih] = y - (t - hi);
                u[ih] = t;
            } else {
                let imposed = nd.value[d] * curve_value(nd.curve[d], t_next);
                du = (imposed - hi) - lo;
                if (P.mode == 0u) {
                    let v = du + du_old;
                    r.z += f[d] * 0.5 * v;
                    r.y = max(r.y, v * v);
                }
                u[ih] = imposed;
                u[n3 + ih] = 0.0;
            }
            u[2u * n3 + ih] = du;
        }
    }
    red[lid] = r;
    workgroupBarrier();
    for (var w = 128u; w > 0u; w = w / 2u) {
        if (lid < w) {
            red[lid] = combine(red[lid], red[lid + w]);
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        partials[wg] = red[0];
    }
}
