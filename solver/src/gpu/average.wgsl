// The nodal averages of tet4_anp / tet4_ianp (model::Model::nodal_averages_into), two entry
// points: `values` writes each averaged tet's V0 J (ANP) or V0 p(J) = V0 κ (J − 1) (IANP);
// `nodes` sums them per node through the average's node → value incidence (CSR, fixed order)
// and scales by 1 / Σ V0.

@group(0) @binding(0) var<uniform> B: BlockU;
@group(0) @binding(1) var<storage, read> conn: array<u32>;
@group(0) @binding(2) var<storage, read> pre: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> u: array<f32>;
@group(0) @binding(4) var<storage, read_write> values: array<f32>;
// Per average: n + 1 offsets then the value indices, from B.inc_base.
@group(0) @binding(5) var<storage, read> avg_inc: array<u32>;
@group(0) @binding(6) var<storage, read_write> nodal: array<f32>;
@group(0) @binding(7) var<storage, read> inv_volume: array<f32>;

@compute @workgroup_size(64)
fn values_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let el = gid.x + gid.y * nwg.x * 64u;
    if (el >= B.count) {
        return;
    }
    let e = B.elem_offset + el;
    let lo_base = 3u * B.n_nodes;
    let n0 = conn[4u * e];
    var f: array<array<f32, 3>, 3>;
    for (var i = 0u; i < 3u; i++) {
        for (var j = 0u; j < 3u; j++) {
            f[i][j] = select(0.0, 1.0, i == j);
        }
    }
    for (var a = 0u; a < 3u; a++) {
        let na = conn[4u * e + a + 1u];
        let d = pre[4u * e + a].xyz;
        for (var i = 0u; i < 3u; i++) {
            let du = (u[3u * na + i] - u[3u * n0 + i]) + (u[lo_base + 3u * na + i] - u[lo_base + 3u * n0 + i]);
            for (var j = 0u; j < 3u; j++) {
                f[i][j] += du * d[j];
            }
        }
    }
    let jac = f[0][0] * (f[1][1] * f[2][2] - f[1][2] * f[2][1])
        + f[0][1] * (f[1][2] * f[2][0] - f[1][0] * f[2][2])
        + f[0][2] * (f[1][0] * f[2][1] - f[1][1] * f[2][0]);
    let v0 = pre[4u * e].w;
    let kappa = pre[4u * e + 2u].w;
    var v = v0 * jac;
    if (B.mode == 1u) {
        v = v0 * kappa * (jac - 1.0);
    }
    values[B.value_offset + el] = v;
}

@compute @workgroup_size(64)
fn nodes_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if (i >= B.n_nodes) {
        return;
    }
    let o0 = avg_inc[B.inc_base + i];
    let o1 = avg_inc[B.inc_base + i + 1u];
    var s = 0.0;
    for (var k = o0; k < o1; k++) {
        s += values[B.value_offset + avg_inc[B.inc_base + B.n_nodes + 1u + k]];
    }
    nodal[B.nodal_base + i] = s * inv_volume[B.nodal_base + i];
}
