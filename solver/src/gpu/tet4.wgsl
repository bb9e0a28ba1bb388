// tet4 / tet4_anp / tet4_ianp + neo-Hookean: per-element nodal forces into the element's own slots
// (element::tet4 forces_kernel and averaged_forces_kernel, in f32). One thread per element.
// Averaged variants: P̂ = P(F) + (p(J̃) − p(J)) cof(F), p(J) = κ (J − 1),
// J̃ = scale · ¼ Σ_a nodal[a] + shift (ANP: (1, 0) on J_a; IANP: (1/κ, 1) on p_a).

@group(0) @binding(0) var<uniform> B: BlockU;
@group(0) @binding(1) var<storage, read> conn: array<u32>;
// 4 vec4 per element: (D⁻¹ row a, ·) for a = 0..2 with w = V0, μ, κ; then (scale, shift, averaged, 0).
@group(0) @binding(2) var<storage, read> pre: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> u: array<f32>;
@group(0) @binding(4) var<storage, read_write> slots: array<f32>;
@group(0) @binding(5) var<storage, read_write> ctrl: CtrlA;
@group(0) @binding(6) var<storage, read> nodal: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let el = gid.x + gid.y * nwg.x * 64u;
    if (el >= B.count || ctrl.stop != 0u) {
        return;
    }
    let e = B.elem_offset + el;
    let lo_base = 3u * B.n_nodes;
    let r0 = pre[4u * e];
    let r1 = pre[4u * e + 1u];
    let r2 = pre[4u * e + 2u];
    let av = pre[4u * e + 3u];
    let dinv = array<vec3<f32>, 3>(r0.xyz, r1.xyz, r2.xyz);
    let v0 = r0.w;
    let mu = r1.w;
    let kappa = r2.w;
    let n0 = conn[4u * e];
    var f: array<array<f32, 3>, 3>;
    for (var i = 0u; i < 3u; i++) {
        for (var j = 0u; j < 3u; j++) {
            f[i][j] = select(0.0, 1.0, i == j);
        }
    }
    for (var a = 0u; a < 3u; a++) {
        let na = conn[4u * e + a + 1u];
        for (var i = 0u; i < 3u; i++) {
            let d = (u[3u * na + i] - u[3u * n0 + i]) + (u[lo_base + 3u * na + i] - u[lo_base + 3u * n0 + i]);
            for (var j = 0u; j < 3u; j++) {
                f[i][j] += d * dinv[a][j];
            }
        }
    }
    let nh = neo_hookean_parts(f, mu, kappa);
    var cof = nh.cof;
    let jac = nh.jac;
    let ca = nh.ca;
    var cb = nh.cb;
    if (av.z != 0.0) {
        var mean = 0.0;
        for (var a = 0u; a < 4u; a++) {
            mean += nodal[B.nodal_base + conn[4u * e + a]];
        }
        let jt = av.x * (0.25 * mean) + av.y;
        cb += kappa * (jt - jac);
    }
    var fe: array<vec3<f32>, 4>;
    fe[0] = vec3<f32>(0.0);
    for (var i = 0u; i < 3u; i++) {
        let p0 = v0 * (ca * f[i][0] + cb * cof[i][0]);
        let p1 = v0 * (ca * f[i][1] + cb * cof[i][1]);
        let p2 = v0 * (ca * f[i][2] + cb * cof[i][2]);
        for (var a = 0u; a < 3u; a++) {
            let v = p0 * dinv[a].x + p1 * dinv[a].y + p2 * dinv[a].z;
            fe[a + 1u][i] = v;
            fe[0][i] -= v;
        }
    }
    var sum = 0.0;
    let s0 = B.slot_offset + 4u * el;
    for (var a = 0u; a < 4u; a++) {
        for (var i = 0u; i < 3u; i++) {
            slots[3u * (s0 + a) + i] = fe[a][i];
            sum += fe[a][i];
        }
    }
    if (!(jac > 0.0) || !is_finite(sum) || !is_finite(jac)) {
        atomicMin(&ctrl.bad, B.first_global + el);
    }
}
