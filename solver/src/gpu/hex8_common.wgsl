// Shared by the hex8 force shaders (hex8.wgsl, hex8_ps.wgsl; gpu/mod.rs prepends it to each):
// their bindings, the element's displacements, F, and the write-out of its forces.

@group(0) @binding(0) var<uniform> B: BlockU;
@group(0) @binding(1) var<storage, read> conn: array<u32>;
// The shader's element data (its layout is in the shader).
@group(0) @binding(2) var<storage, read> pre: array<vec4<f32>>;
// The state, three sections of 3 n values: u = hi + lo (a compensated pair), and Δu.
@group(0) @binding(3) var<storage, read> u: array<f32>;
@group(0) @binding(4) var<storage, read_write> slots: array<f32>;
@group(0) @binding(5) var<storage, read_write> ctrl: CtrlA;

// 8 f32 from two vec4 (a row of 8 node values).
fn row8(lo: vec4<f32>, hi: vec4<f32>) -> array<f32, 8> {
    return array<f32, 8>(lo.x, lo.y, lo.z, lo.w, hi.x, hi.y, hi.z, hi.w);
}

// Displacements of element e's nodes relative to node 0, as rows ue[i][a] (F and the hourglass
// amplitudes ignore a translation), formed from the compensated pairs: (hi_a − hi_0) +
// (lo_a − lo_0) keeps the element's relative motion to f32 precision even where |u| is large.
fn hex8_displacements(e: u32) -> array<array<f32, 8>, 3> {
    let lo_base = 3u * B.n_nodes;
    var ue: array<array<f32, 8>, 3>;
    let n0 = conn[8u * e];
    for (var a = 0u; a < 8u; a++) {
        let node = conn[8u * e + a];
        for (var i = 0u; i < 3u; i++) {
            ue[i][a] = (u[3u * node + i] - u[3u * n0 + i]) + (u[lo_base + 3u * node + i] - u[lo_base + 3u * n0 + i]);
        }
    }
    return ue;
}

// F = I + Σ_a u_a ⊗ ∂h_a/∂X.
fn hex8_deformation_gradient(ue_in: array<array<f32, 8>, 3>, dh_in: array<array<f32, 8>, 3>) -> array<array<f32, 3>, 3> {
    var ue = ue_in;
    var dh = dh_in;
    var f: array<array<f32, 3>, 3>;
    for (var i = 0u; i < 3u; i++) {
        for (var j = 0u; j < 3u; j++) {
            var s = select(0.0, 1.0, i == j);
            for (var a = 0u; a < 8u; a++) {
                s += ue[i][a] * dh[j][a];
            }
            f[i][j] = s;
        }
    }
    return f;
}

// Element el's forces into its slots; a non-finite force or J ≤ 0 flags the element.
fn hex8_write_forces(el: u32, fe_in: array<array<f32, 8>, 3>, jac: f32) {
    var fe = fe_in;
    var sum = 0.0;
    for (var a = 0u; a < 8u; a++) {
        for (var i = 0u; i < 3u; i++) {
            slots[3u * (B.slot_offset + 8u * el + a) + i] = fe[i][a];
            sum += fe[i][a];
        }
    }
    if (!(jac > 0.0) || !is_finite(sum) || !is_finite(jac)) {
        atomicMin(&ctrl.bad, B.first_global + el);
    }
}
