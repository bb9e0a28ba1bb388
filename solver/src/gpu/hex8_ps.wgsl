// hex8_ps (one-point hex8 with physical hourglass stabilisation, no parameter) + neo-Hookean:
// per-element nodal forces into the element's own slots (element::hex8_ps element_forces, in
// f32). One thread per element; all loops fixed-size.
//
// F = I + Σ_a u_a ⊗ ∂h_a/∂X; P = P(F) (neo-Hookean); q_α = Σ_a γ_aα u_a; q̃_α = F⁻¹ q_α;
// q̂_α = R0ᵀ q̃_α; g_α = ∂W_s/∂q̂_α (bending, twist, warp stiffnesses); t_α = F⁻ᵀ R0 g_α;
// P_tot = V0 P − Σ_α t_α ⊗ q̃_α; f_a = P_tot ∂h_a/∂X + Σ_α t_α γ_aα.

// Bindings, displacements, F and the write-out: hex8_common.wgsl. Element data: 23 vec4 per
// element: dh rows (6), γ rows (8), R0 rows (3, w unused), bending per axis k (3: A, B, C, ·),
// (twist 0..2, V0), (warp 0..2, ·), (μ, κ, ·, ·).
const STRIDE: u32 = 23u;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let el = gid.x + gid.y * nwg.x * 64u;
    if (el >= B.count || ctrl.stop != 0u) {
        return;
    }
    let e = B.elem_offset + el;
    let base = STRIDE * e;
    var dh: array<array<f32, 8>, 3>;
    var g: array<array<f32, 8>, 4>;
    var r0: array<array<f32, 3>, 3>;
    var bend: array<array<f32, 3>, 3>;
    for (var j = 0u; j < 3u; j++) {
        dh[j] = row8(pre[base + 2u * j], pre[base + 2u * j + 1u]);
        let r = pre[base + 14u + j];
        r0[j] = array<f32, 3>(r.x, r.y, r.z);
        let b = pre[base + 17u + j];
        bend[j] = array<f32, 3>(b.x, b.y, b.z);
    }
    for (var al = 0u; al < 4u; al++) {
        g[al] = row8(pre[base + 6u + 2u * al], pre[base + 7u + 2u * al]);
    }
    let tw = pre[base + 20u];
    let twist = array<f32, 3>(tw.x, tw.y, tw.z);
    let v0 = tw.w;
    let wp = pre[base + 21u];
    let warp = array<f32, 3>(wp.x, wp.y, wp.z);
    let mk = pre[base + 22u];
    let mu = mk.x;
    let kappa = mk.y;
    // F and the amplitudes ignore a translation: Σ_a ∂h_a/∂X = 0 and Σ_a γ_aα = 0.
    var ue = hex8_displacements(e);
    let f = hex8_deformation_gradient(ue, dh);
    let nh = neo_hookean_parts(f, mu, kappa);
    let cof = nh.cof;
    let jac = nh.jac;
    let ca = nh.ca;
    let cb = nh.cb;
    // F⁻¹ = cof(F)ᵀ / J
    var finv: array<array<f32, 3>, 3>;
    for (var i = 0u; i < 3u; i++) {
        for (var k = 0u; k < 3u; k++) {
            finv[i][k] = cof[k][i] / jac;
        }
    }
    // q̃_α = F⁻¹ q_α and q̂_α = R0ᵀ q̃_α
    var qt: array<array<f32, 3>, 4>;
    var qh: array<array<f32, 3>, 4>;
    for (var al = 0u; al < 4u; al++) {
        var q: array<f32, 3>;
        for (var i = 0u; i < 3u; i++) {
            var s = 0.0;
            for (var a = 0u; a < 8u; a++) {
                s += g[al][a] * ue[i][a];
            }
            q[i] = s;
        }
        for (var i = 0u; i < 3u; i++) {
            qt[al][i] = finv[i][0] * q[0] + finv[i][1] * q[1] + finv[i][2] * q[2];
        }
        for (var c = 0u; c < 3u; c++) {
            qh[al][c] = r0[0][c] * qt[al][0] + r0[1][c] * qt[al][1] + r0[2][c] * qt[al][2];
        }
    }
    // ∂W_s/∂q̂ (element::hex8_ps stabilisation_gradient)
    var gs: array<array<f32, 3>, 4>;
    for (var k = 0u; k < 3u; k++) {
        let j = (k + 1u) % 3u;
        let l = (k + 2u) % 3u;
        let x = qh[l][j];
        let y = qh[j][l];
        gs[l][j] = bend[k][0] * x + bend[k][2] * y;
        gs[j][l] = bend[k][1] * y + bend[k][2] * x;
    }
    for (var al = 0u; al < 3u; al++) {
        gs[al][al] = twist[al] * qh[al][al];
    }
    for (var i = 0u; i < 3u; i++) {
        gs[3][i] = warp[i] * qh[3][i];
    }
    // t_α = F⁻ᵀ (R0 g_α); P_tot = V0 P − Σ_α t_α ⊗ q̃_α
    var t: array<array<f32, 3>, 4>;
    for (var al = 0u; al < 4u; al++) {
        var s: array<f32, 3>;
        for (var c = 0u; c < 3u; c++) {
            s[c] = r0[c][0] * gs[al][0] + r0[c][1] * gs[al][1] + r0[c][2] * gs[al][2];
        }
        for (var i = 0u; i < 3u; i++) {
            t[al][i] = finv[0][i] * s[0] + finv[1][i] * s[1] + finv[2][i] * s[2];
        }
    }
    var fe: array<array<f32, 8>, 3>;
    for (var i = 0u; i < 3u; i++) {
        var p: array<f32, 3>;
        for (var j = 0u; j < 3u; j++) {
            var v = v0 * (ca * f[i][j] + cb * cof[i][j]);
            for (var al = 0u; al < 4u; al++) {
                v -= t[al][i] * qt[al][j];
            }
            p[j] = v;
        }
        for (var a = 0u; a < 8u; a++) {
            fe[i][a] = p[0] * dh[0][a] + p[1] * dh[1][a] + p[2] * dh[2][a]
                + (t[0][i] * g[0][a] + t[1][i] * g[1][a]) + (t[2][i] * g[2][a] + t[3][i] * g[3][a]);
        }
    }
    hex8_write_forces(el, fe, jac);
}
