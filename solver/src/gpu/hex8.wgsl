// hex8_ui + TL hourglass control + neo-Hookean: per-element nodal forces into the element's own
// slots (element::hex8 forces_kernel, in f32). One thread per element; all loops fixed-size.

// Bindings, displacements, F and the write-out: hex8_common.wgsl. Element data: 10 vec4 per
// element: dh rows (6), X0ᵀΓ rows (3), (V0, k_HG, μ, κ).

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let el = gid.x + gid.y * nwg.x * 64u;
    if (el >= B.count || ctrl.stop != 0u) {
        return;
    }
    let e = B.elem_offset + el;
    var dh: array<array<f32, 8>, 3>;
    var xg: array<array<f32, 4>, 3>;
    for (var j = 0u; j < 3u; j++) {
        dh[j] = row8(pre[10u * e + 2u * j], pre[10u * e + 2u * j + 1u]);
        let g = pre[10u * e + 6u + j];
        xg[j] = array<f32, 4>(g.x, g.y, g.z, g.w);
    }
    let m = pre[10u * e + 9u];
    let v0 = m.x;
    let k_hg = m.y;
    let mu = m.z;
    let kappa = m.w;
    var ue = hex8_displacements(e);
    let f = hex8_deformation_gradient(ue, dh);
    // Neo-Hookean P = a F + (κ (J − 1) − a tr C / (3J)) cof(F), a = μ J^(−2/3).
    let nh = neo_hookean_parts(f, mu, kappa);
    var cof = nh.cof;
    let jac = nh.jac;
    let ca = nh.ca;
    let cb = nh.cb;
    var fe: array<array<f32, 8>, 3>;
    for (var i = 0u; i < 3u; i++) {
        let p0 = v0 * (ca * f[i][0] + cb * cof[i][0]);
        let p1 = v0 * (ca * f[i][1] + cb * cof[i][1]);
        let p2 = v0 * (ca * f[i][2] + cb * cof[i][2]);
        for (var a = 0u; a < 8u; a++) {
            fe[i][a] = p0 * dh[0][a] + p1 * dh[1][a] + p2 * dh[2][a];
        }
    }
    if (k_hg != 0.0) {
        // γ_α = Γ_α − Σ_i ∂h/∂X_i (X0ᵀΓ)_iα; q_αi = γ_α · u_i; f_a += k Σ_α γ_aα q_α.
        var g: array<array<f32, 8>, 4>;
        for (var al = 0u; al < 4u; al++) {
            for (var a = 0u; a < 8u; a++) {
                g[al][a] = GAMMA_ROWS[al][a] - (dh[0][a] * xg[0][al] + dh[1][a] * xg[1][al] + dh[2][a] * xg[2][al]);
            }
        }
        for (var i = 0u; i < 3u; i++) {
            var q: array<f32, 4>;
            for (var al = 0u; al < 4u; al++) {
                var s = 0.0;
                for (var a = 0u; a < 8u; a++) {
                    s += g[al][a] * ue[i][a];
                }
                q[al] = k_hg * s;
            }
            for (var a = 0u; a < 8u; a++) {
                fe[i][a] += q[0] * g[0][a] + q[1] * g[1][a] + q[2] * g[2][a] + q[3] * g[3][a];
            }
        }
    }
    hex8_write_forces(el, fe, jac);
}
