//! Fully integrated hex8 with selectively reduced integration of the volumetric term: the
//! "Hexa" benchmark element of docs/algorithms.md §4 (slower; for reference). No hourglass control is
//! needed: 2×2×2 Gauss integration of the deviatoric part has no zero-energy modes.
//!
//! Gauss points ξ_g = HEX8_NATURAL[g]/√3 (point g nearest node g), weights w_g = det J0(ξ_g).
//! F_g = I + (Σ_a u_a ⊗ ∂h_a/∂ξ(ξ_g)) J0(ξ_g)⁻¹, i.e. ∂h_a/∂X = J0⁻ᵀ ∂h_a/∂ξ: J0⁻¹ and w_g are
//! stored per point, the natural derivatives are constants ([`DXI`]), keeping the data compact.
//!
//! The step's kernel works on the 8 points at once: F, cof F, J and the stress are point-minor
//! arrays ([`crate::math::Lanes`]: each operation two 4-wide vector operations), J0⁻¹ is stored point-minor, and
//! Σ_a u_a ⊗ ∂h_a/∂ξ and its transpose (the nodal forces) are sum-factorised: along each axis,
//! 4 edge differences interpolated bilinearly to the points (about 180 flops instead of 576 each way).
//!
//! Volumetric term, one constraint per element (the "centre point" of the spec): the mean
//! dilatation J̄ = v/V0 = Σ_g w_g J_g / V0, the exact ratio of current to reference volume (the
//! trilinear map's Jacobian is integrated exactly by 2×2×2 Gauss). Chosen over det F at ξ = 0
//! because the centre-point gradient fails the patch test on distorted hexes (see
//! `centre_point_gradient_fails_patch_test_on_distorted_hex` in tests/hex8_consistency.rs), while
//! J̄ reproduces det F of every homogeneous deformation. Energy (Simo, Taylor & Pister 1985;
//! de Souza Neto, Perić & Owen 2008, §15.2):
//!   W_e = Σ_g w_g [Ψ(F_g) − U(J_g)] + V0 U(J̄),
//! with U(J) the material's volumetric energy ([`Material::volumetric_energy`]), p = U'. Its
//! gradient, using ∂v/∂x_a = Σ_g w_g cof(F_g) ∂h_a/∂X(ξ_g), is one formula per Gauss point:
//!   f_a = Σ_g w_g P̂_g ∂h_a/∂X(ξ_g),   P̂_g = P(F_g) + (p(J̄) − p(J_g)) cof(F_g),
//! i.e. the Gauss point's own pressure replaced by the element's. For the decoupled neo-Hookean
//! Ψ − U is the isochoric part, evaluated at the Gauss points, and the spec's volumetric stress
//! κ J (J − 1) F⁻ᵀ becomes κ (J̄ − 1) J_g F_g⁻ᵀ: the mean-dilatation pressure through each point's
//! own cofactor (which is what makes it the gradient of V0 U(J̄)). For SVK,
//! Ψ − U(J) with U = (λ + 2μ/3)(J−1)²/2 is deviatoric to first order (μ |dev ε|²), so the same
//! split is used: the forces stay the exact gradient of W_e for both materials.
//!
//! Critical length, from an element bound on the reference stiffness. The second variation of
//! W_e at u = 0 splits into the deviatoric part Σ_g w_g 2μ |dev ε_g|² (Ψ − U for both materials)
//! and the volumetric part V0 κ (δJ̄)², δJ̄ = Σ_a b̄_a·u_a with the uniform gradient
//! b̄_a = Σ_g w_g ∂h_a/∂X(ξ_g) / V0. Cauchy–Schwarz bounds them by 2μ |u|² V0 S_e and
//! κ |u|² V0 B_e, S_e = Σ_g (w_g/V0) Σ_a |∂h_a/∂X(ξ_g)|², B_e = Σ_a |b̄_a|², so with ρV0/8 per
//! node ω_max² ≤ 8 (κ B_e + 2μ S_e)/ρ, and Δt_cr = 2/ω_max ≥ L_e / c for
//!   L_e = sqrt((λ+2μ) / (2 (κ B_e + 2μ S_e))).
//! For a cube of edge h (B = 3/(2h²), S = 8/(3h²)) this is 0.565 h at ν = 0.49 and 0.45 h at
//! ν = 0.3. (Bounding the volumetric part by the full-integration one instead, by Jensen, gives
//! (√3/4) h = 0.433 h for every ν: about 0.5 of the mesh's own limit for ν → ½.)

use super::{ElementCheck, Energies, Formulation, Kernel};
use crate::material::{von_mises, Elastic, Material};
use crate::math::{cofactor_lanes, det_lanes, lane, set_lane, Mat3, Mat3Lanes};
use crate::mesh::HEX8_NATURAL;

/// 1/√3, the 2-point Gauss abscissa.
const G: f64 = 0.577_350_269_189_625_8;

/// ∂h_a/∂ξ_k at Gauss point g: DXI[g][a][k].
pub const DXI: [[[f64; 3]; 8]; 8] = {
    let mut d = [[[0.0; 3]; 8]; 8];
    let mut g = 0;
    while g < 8 {
        let p = [G * HEX8_NATURAL[g][0], G * HEX8_NATURAL[g][1], G * HEX8_NATURAL[g][2]];
        let mut a = 0;
        while a < 8 {
            let n = HEX8_NATURAL[a];
            let (sx, sy, sz) = (1.0 + n[0] * p[0], 1.0 + n[1] * p[1], 1.0 + n[2] * p[2]);
            d[g][a] = [n[0] * sy * sz / 8.0, sx * n[1] * sz / 8.0, sx * sy * n[2] / 8.0];
            a += 1;
        }
        g += 1;
    }
    d
};

/// Per-element precomputed data (TL: constant over the run). 81 f64 = 648 bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hex8FullPre {
    /// J0(ξ_g)⁻¹ per Gauss point ((J0)_ij = ∂X_i/∂ξ_j), point-minor: `jinv[i][j][g]`.
    pub jinv: Mat3Lanes,
    /// w_g = det J0(ξ_g) (unit Gauss weights): the volume each point represents.
    pub w: [f64; 8],
    /// V0 = Σ_g w_g (exact).
    pub v0: f64,
}

impl Hex8FullPre {
    /// Precompute one element; Err(min det J0, all negative) on a non-positive Jacobian.
    pub fn new(x: &[[f64; 3]; 8]) -> std::result::Result<Self, (f64, bool)> {
        let mut jinv = [[[0.0; 8]; 3]; 3];
        let mut w = [0.0; 8];
        let mut min_det = f64::INFINITY;
        let mut all_negative = true;
        for g in 0..8 {
            let j0 = Mat3::from_fn(|i, k| (0..8).map(|a| x[a][i] * DXI[g][a][k]).sum());
            let det = j0.determinant();
            min_det = min_det.min(det);
            all_negative &= det < 0.0;
            w[g] = det;
            set_lane(&mut jinv, g, &j0.try_inverse().unwrap_or(Mat3::zeros()));
        }
        if !(min_det > 0.0) {
            return Err((min_det, all_negative));
        }
        Ok(Hex8FullPre { jinv, w, v0: w.iter().sum() })
    }

    /// J0(ξ_g)⁻¹.
    pub fn jinv(&self, g: usize) -> Mat3 {
        lane(&self.jinv, g)
    }

    /// ∂h_a/∂X at Gauss point g.
    pub fn gradients(&self, g: usize) -> [[f64; 3]; 8] {
        let ji = &self.jinv(g);
        std::array::from_fn(|a| {
            let d = &DXI[g][a];
            std::array::from_fn(|j| d[0] * ji[(0, j)] + d[1] * ji[(1, j)] + d[2] * ji[(2, j)])
        })
    }

    /// S_e = Σ_g (w_g/V0) Σ_a |∂h_a/∂X(ξ_g)|² and B_e = Σ_a |b̄_a|² (module docs).
    fn gradient_sums(&self) -> (f64, f64) {
        let mut s = 0.0;
        let mut bbar = [[0.0; 3]; 8];
        for g in 0..8 {
            let wg = self.w[g] / self.v0;
            for (a, d) in self.gradients(g).iter().enumerate() {
                for j in 0..3 {
                    s += wg * d[j] * d[j];
                    bbar[a][j] += wg * d[j];
                }
            }
        }
        (s, bbar.iter().flatten().map(|v| v * v).sum())
    }
}

/// The hex8_full kernel (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hex8Full;

/// NODE_AT[sx][sy][sz]: the hex8 node at natural signs (0: −1, 1: +1) per axis; Gauss point g
/// sits nearest node g, so the same table indexes the points.
const NODE_AT: [[[usize; 2]; 2]; 2] = {
    let mut t = [[[0; 2]; 2]; 2];
    let mut a = 0;
    while a < 8 {
        let n = HEX8_NATURAL[a];
        t[(n[0] > 0.0) as usize][(n[1] > 0.0) as usize][(n[2] > 0.0) as usize] = a;
        a += 1;
    }
    t
};

/// EDGES[k][s][t] = [node at ξ_k = −1, node at ξ_k = +1] of the edge along axis k whose signs on
/// the two other axes (k + 1, k + 2 mod 3) are s and t; with the point numbering, the two Gauss
/// points on that line too.
const EDGES: [[[[usize; 2]; 2]; 2]; 3] = {
    let mut e = [[[[0; 2]; 2]; 2]; 3];
    let mut k = 0;
    while k < 3 {
        let mut s = 0;
        while s < 2 {
            let mut t = 0;
            while t < 2 {
                let mut end = 0;
                while end < 2 {
                    let mut sign = [0; 3];
                    sign[k] = end;
                    sign[(k + 1) % 3] = s;
                    sign[(k + 2) % 3] = t;
                    e[k][s][t][end] = NODE_AT[sign[0]][sign[1]][sign[2]];
                    end += 1;
                }
                t += 1;
            }
            s += 1;
        }
        k += 1;
    }
    e
};

/// Sum-factorisation weights. ∂h_a/∂ξ_k(ξ_g) = ξ_a,k/8 (1 + ξ_a,k1 ξ_g,k1)(1 + ξ_a,k2 ξ_g,k2) does
/// not depend on ξ_g,k, so ∂u/∂ξ_k at the points is the bilinear interpolation, at (±G, ±G), of the
/// four edge differences along axis k: (1 + s G)/4 on one axis, (1 + s G)/2 on the other (1/8 in all).
const A_NEAR: f64 = (1.0 + G) / 4.0;
const A_FAR: f64 = (1.0 - G) / 4.0;
const B_NEAR: f64 = (1.0 + G) / 2.0;
const B_FAR: f64 = (1.0 - G) / 2.0;

/// H = ∂u/∂ξ at the 8 Gauss points (`h[i][k][g]` = ∂u_i/∂ξ_k at point g), by sum factorisation:
/// per axis, 4 edge differences and two 1-D interpolation passes (about 180 flops, against 576 for
/// the dense Σ_a u_a ⊗ ∂h_a/∂ξ with [`DXI`]; equal to it within round-off).
#[inline(always)]
fn natural_gradients(ue: &[[f64; 3]; 8]) -> Mat3Lanes {
    let mut h = [[[0.0; 8]; 3]; 3];
    for k in 0..3 {
        let ed = &EDGES[k];
        let mut d = [[[0.0; 3]; 2]; 2];
        for s in 0..2 {
            for t in 0..2 {
                let [m, p] = ed[s][t];
                for i in 0..3 {
                    d[s][t][i] = ue[p][i] - ue[m][i];
                }
            }
        }
        for sg in 0..2 {
            for tg in 0..2 {
                for i in 0..3 {
                    // along axis k + 1, then along axis k + 2
                    let e_near = A_NEAR * d[sg][tg][i] + A_FAR * d[1 - sg][tg][i];
                    let e_far = A_NEAR * d[sg][1 - tg][i] + A_FAR * d[1 - sg][1 - tg][i];
                    let v = B_NEAR * e_near + B_FAR * e_far;
                    h[i][k][ed[sg][tg][0]] = v;
                    h[i][k][ed[sg][tg][1]] = v;
                }
            }
        }
    }
    h
}

/// The transpose of [`natural_gradients`]: f_a = Σ_g Σ_k q_g[i][k] ∂h_a/∂ξ_k(ξ_g), the nodal forces
/// of the per-point stresses q_g = w_g P̂_g J0⁻ᵀ (`q[i][k][g]`).
#[inline(always)]
fn natural_scatter(q: &Mat3Lanes) -> [[f64; 3]; 8] {
    let mut f = [[0.0; 3]; 8];
    for k in 0..3 {
        let ed = &EDGES[k];
        let mut r = [[[0.0; 3]; 2]; 2];
        for sg in 0..2 {
            for tg in 0..2 {
                let [gm, gp] = ed[sg][tg];
                for i in 0..3 {
                    r[sg][tg][i] = q[i][k][gm] + q[i][k][gp];
                }
            }
        }
        for s in 0..2 {
            for t in 0..2 {
                let [m, p] = ed[s][t];
                for i in 0..3 {
                    let e_near = B_NEAR * r[s][t][i] + B_FAR * r[s][1 - t][i];
                    let e_far = B_NEAR * r[1 - s][t][i] + B_FAR * r[1 - s][1 - t][i];
                    let dv = A_NEAR * e_near + A_FAR * e_far;
                    f[p][i] += dv;
                    f[m][i] -= dv;
                }
            }
        }
    }
    f
}

/// F at the 8 Gauss points, F_g = I + H_g J0⁻¹ (H from [`natural_gradients`]), point-minor.
/// Plain loops over the points (`std::array::from_fn` was not inlined: over half the samples).
#[inline(always)]
fn deformation_gradient_lanes(p: &Hex8FullPre, ue: &[[f64; 3]; 8]) -> Mat3Lanes {
    let h = natural_gradients(ue);
    let ji = &p.jinv;
    let mut f = [[[0.0; 8]; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let diag = if i == j { 1.0 } else { 0.0 };
            for g in 0..8 {
                f[i][j][g] = diag + (h[i][0][g] * ji[0][j][g] + h[i][1][g] * ji[1][j][g] + h[i][2][g] * ji[2][j][g]);
            }
        }
    }
    f
}

/// F at the 8 Gauss points as matrices (energy and output fields; not in the step).
fn deformation_gradients(p: &Hex8FullPre, ue: &[[f64; 3]; 8]) -> [Mat3; 8] {
    let f = deformation_gradient_lanes(p, ue);
    let mut fs = [Mat3::zeros(); 8];
    for (g, fg) in fs.iter_mut().enumerate() {
        *fg = lane(&f, g);
    }
    fs
}

/// Force kernel (module docs), inlined into the block layer's per-chunk functions. Every step
/// runs on all 8 Gauss points at once (point-minor arrays, [`crate::math::Lanes`]).
#[inline(always)]
fn forces_kernel<M: Material>(
    mat: M,
    conn: &[[u32; 8]],
    pre: &[Hex8FullPre],
    first: usize,
    u: &[[f64; 3]],
    out: &mut [[f64; 3]],
) -> ElementCheck {
    let mut check = ElementCheck::NONE;
    for (e, (c, p)) in conn.iter().zip(pre).enumerate() {
        let f = deformation_gradient_lanes(p, &super::gather8(c, u));
        let cof = cofactor_lanes(&f);
        let js = det_lanes(&f, &cof);
        let mut vol = 0.0;
        for g in 0..8 {
            vol += p.w[g] * js[g];
        }
        let p_bar = mat.pressure(vol / p.v0);
        let mut min_j = f64::INFINITY;
        for &j in &js {
            min_j = if j.is_nan() { f64::NEG_INFINITY } else { min_j.min(j) };
        }
        // P̂ = P + (p(J̄) − p(J_g)) cof F, times w_g
        let mut pk = mat.pk1_lanes(&f, &cof, &js);
        let mut dp = [0.0; 8];
        for g in 0..8 {
            dp[g] = p_bar - mat.pressure(js[g]);
        }
        for i in 0..3 {
            for j in 0..3 {
                for g in 0..8 {
                    pk[i][j][g] = (pk[i][j][g] + cof[i][j][g] * dp[g]) * p.w[g];
                }
            }
        }
        // f_a = Σ_g q_g ∂h_a/∂ξ(ξ_g), q = w P̂ J0⁻ᵀ: q_ik = Σ_j P̂_ij (J0⁻¹)_kj
        let ji = &p.jinv;
        let mut q = [[[0.0; 8]; 3]; 3];
        for i in 0..3 {
            for k in 0..3 {
                for g in 0..8 {
                    q[i][k][g] = pk[i][0][g] * ji[k][0][g] + pk[i][1][g] * ji[k][1][g] + pk[i][2][g] * ji[k][2][g];
                }
            }
        }
        let fe = natural_scatter(&q);
        let finite = fe.iter().flatten().all(|v| v.is_finite());
        out[8 * e..8 * e + 8].copy_from_slice(&fe);
        if min_j < check.min_j || !finite {
            if check.finite {
                check.element = first + e;
            }
            check.min_j = min_j.min(check.min_j);
            check.finite &= finite;
        }
    }
    check
}

/// W_e = Σ_g w_g [Ψ(F_g) − U(J_g)] + V0 U(J̄), summed over a range.
fn energy_kernel<M: Material>(mat: M, conn: &[[u32; 8]], pre: &[Hex8FullPre], u: &[[f64; 3]]) -> f64 {
    let mut w = 0.0;
    for (c, p) in conn.iter().zip(pre) {
        let fs = deformation_gradients(p, &super::gather8(c, u));
        let mut v = 0.0;
        for g in 0..8 {
            let j = fs[g].determinant();
            v += p.w[g] * j;
            w += p.w[g] * (mat.energy(&fs[g]) - mat.volumetric_energy(j));
        }
        w += p.v0 * mat.volumetric_energy(v / p.v0);
    }
    w
}

impl Hex8FullPre {
    /// κ B_e + 2μ S_e: ω_e² ≤ 8 (κ B_e + 2μ S_e) / ρ (module docs).
    fn stiffness_bound(&self, el: &Elastic) -> f64 {
        let (s, b) = self.gradient_sums();
        el.kappa() * b + 2.0 * el.mu() * s
    }
}

impl Kernel for Hex8Full {
    type Conn = [u32; 8];
    fn cells(conn: &[Self::Conn]) -> super::Cells<'_> {
        super::Cells::Hex8(conn)
    }
    fn corner_jacobian(&self, nodes: &[[f64; 3]], conn: &[Self::Conn], u: &[[f64; 3]]) -> Option<(f64, usize)> {
        Some(super::inversion::hex8_min_corner_jacobian_of(nodes, u, conn))
    }
    type Pre = Hex8FullPre;
    const NODES: usize = 8;
    const QUANTITY: &'static str = "reference Jacobian at a Gauss point (min det J)";
    const MIRROR_FIX: &'static str = super::HEX8_MIRROR_FIX;

    fn formulation(&self) -> Formulation {
        Formulation::Hex8Full
    }
    fn precompute(&self, x: &[[f64; 3]], _elastic: &Elastic) -> std::result::Result<Hex8FullPre, (f64, bool)> {
        Hex8FullPre::new(x.try_into().expect("8 nodes"))
    }
    fn volume(pre: &Hex8FullPre) -> f64 {
        pre.v0
    }
    #[inline(always)]
    fn forces<M: Material>(
        &self,
        mat: M,
        conn: &[[u32; 8]],
        pre: &[Hex8FullPre],
        first: usize,
        u: &[[f64; 3]],
        _nodal: &[f64],
        out: &mut [[f64; 3]],
    ) -> ElementCheck {
        forces_kernel(mat, conn, pre, first, u, out)
    }
    /// Strain energy (module docs); no hourglass energy.
    fn energies<M: Material>(
        &self,
        mat: M,
        _elastic: &Elastic,
        conn: &[[u32; 8]],
        pre: &[Hex8FullPre],
        u: &[[f64; 3]],
        _nodal: &[f64],
    ) -> Energies {
        Energies { strain: energy_kernel(mat, conn, pre, u), hourglass: 0.0 }
    }
    /// The closed-form tangent of W_e (module docs): per Gauss point, with F, C = cof F, J and
    /// ∂h_a/∂X there, the modified elasticity tensor
    ///   Â_g = A(F_g) − p'(J_g) C_g ⊗ C_g + (p(J̄) − p(J_g)) ∂C/∂F(F_g)
    /// (A = ∂P/∂F of the material: the second variation of Ψ − U(J) at the point, plus the
    /// mean-dilatation pressure times ∂²J_g), and the element's rank-one volumetric term:
    ///   K_ab = Σ_g w_g ∂h_a/∂X · Â_g · ∂h_b/∂X + p'(J̄)/V0 v_a ⊗ v_b,   v_a = Σ_g w_g C_g ∂h_a/∂X.
    /// About 14 000 multiply-adds per element, a quarter of the 25 force evaluations of the
    /// difference form (tests: against those differences, for both materials).
    fn stiffness<M: Material>(&self, mat: M, p: &Hex8FullPre, ue: &[[f64; 3]], k: &mut [f64]) -> Option<bool> {
        debug_assert_eq!(k.len(), 24 * 24);
        let ue: &[[f64; 3]; 8] = ue.try_into().expect("8 nodes");
        let f = deformation_gradients(p, ue);
        let mut cof = [Mat3::zeros(); 8];
        let mut jg = [0.0; 8];
        let mut dn = [[[0.0; 3]; 8]; 8];
        let mut v = [[0.0; 3]; 8];
        let mut vol = 0.0;
        for g in 0..8 {
            cof[g] = crate::material::cofactor(&f[g]);
            jg[g] = (0..3).map(|c| f[g][(0, c)] * cof[g][(0, c)]).sum();
            vol += p.w[g] * jg[g];
            dn[g] = p.gradients(g);
            for a in 0..8 {
                for i in 0..3 {
                    v[a][i] += p.w[g] * (0..3).map(|c| cof[g][(i, c)] * dn[g][a][c]).sum::<f64>();
                }
            }
        }
        let jbar = vol / p.v0;
        let pbar = mat.pressure(jbar);
        k.iter_mut().for_each(|x| *x = 0.0);
        for g in 0..8 {
            let mut t = mat.tangent(&f[g]);
            let (c, dp) = (&cof[g], mat.pressure_derivative(jg[g]));
            for r in 0..9 {
                for s in 0..9 {
                    t[r][s] -= dp * c[(r / 3, r % 3)] * c[(s / 3, s % 3)];
                }
            }
            crate::material::add_cofactor_derivative(&mut t, &f[g], pbar - mat.pressure(jg[g]));
            // tb[b][3i + I][j] = w_g Σ_L Â[3i + I][3j + L] ∂h_b/∂X_L
            let d = &dn[g];
            let mut tb = [[[0.0; 3]; 9]; 8];
            for b in 0..8 {
                for r in 0..9 {
                    for j in 0..3 {
                        tb[b][r][j] =
                            p.w[g] * (t[r][3 * j] * d[b][0] + t[r][3 * j + 1] * d[b][1] + t[r][3 * j + 2] * d[b][2]);
                    }
                }
            }
            // K_ab[i][j] += Σ_I ∂h_a/∂X_I tb[b][3i + I][j], the upper node blocks (b ≥ a).
            for a in 0..8 {
                for b in a..8 {
                    for i in 0..3 {
                        for j in 0..3 {
                            let r = &tb[b];
                            k[(3 * a + i) * 24 + 3 * b + j] +=
                                d[a][0] * r[3 * i][j] + d[a][1] * r[3 * i + 1][j] + d[a][2] * r[3 * i + 2][j];
                        }
                    }
                }
            }
        }
        let rank = mat.pressure_derivative(jbar) / p.v0;
        for a in 0..8 {
            for b in a..8 {
                for i in 0..3 {
                    for j in 0..3 {
                        k[(3 * a + i) * 24 + 3 * b + j] += rank * v[a][i] * v[b][j];
                    }
                }
            }
        }
        // The lower node blocks by symmetry (K_ba = K_abᵀ; the diagonal blocks are symmetric
        // in exact arithmetic: symmetrised).
        for a in 0..8 {
            for b in a..8 {
                for i in 0..3 {
                    for j in 0..3 {
                        let (r, c) = (3 * a + i, 3 * b + j);
                        if b == a && j < i {
                            continue;
                        }
                        let s = if b == a { 0.5 * (k[r * 24 + c] + k[c * 24 + r]) } else { k[r * 24 + c] };
                        k[r * 24 + c] = s;
                        k[c * 24 + r] = s;
                    }
                }
            }
        }
        Some(k.iter().all(|x| x.is_finite()))
    }
    /// Characteristic length (module docs): L_e = sqrt((λ+2μ) / (2 (κ B_e + 2μ S_e))).
    fn critical_length(&self, pre: &Hex8FullPre, el: &Elastic) -> f64 {
        (el.p_modulus() / (2.0 * pre.stiffness_bound(el))).sqrt()
    }
    /// Reference eigenvalue bound coefficient k_e = 8 (κ B_e + 2μ S_e) = 4 (λ+2μ) / L_e²
    /// (λ_max(M_e⁻¹K_e) ≤ k_e/ρ_e for the lumped mass ρ_e V0/8, module docs).
    fn eigenvalue_bound(&self, pre: &Hex8FullPre, el: &Elastic) -> f64 {
        8.0 * pre.stiffness_bound(el)
    }
    /// The element's mean dilatation J̄ and the volume-weighted mean of the Gauss points' von
    /// Mises stress (the pressure replacement does not change the deviatoric stress).
    fn element_field<M: Material>(&self, mat: M, c: &[u32; 8], p: &Hex8FullPre, u: &[[f64; 3]]) -> (f64, f64) {
        let fs = deformation_gradients(p, &super::gather8(c, u));
        let (mut v, mut s) = (0.0, 0.0);
        for g in 0..8 {
            v += p.w[g] * fs[g].determinant();
            s += p.w[g] * von_mises(&fs[g], &mat.pk1(&fs[g]));
        }
        (v / p.v0, s / p.v0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A displacement and per-point stresses with no symmetry to hide an index error.
    fn samples() -> ([[f64; 3]; 8], [Mat3; 8]) {
        let ue = std::array::from_fn(|a| {
            std::array::from_fn(|i| ((7 * a + 3 * i) % 11) as f64 * 0.13 - 0.6 + 0.01 * (a * i) as f64)
        });
        let q = std::array::from_fn(|g| {
            Mat3::from_fn(|i, k| ((5 * g + 3 * i + 2 * k) % 13) as f64 * 0.7 - 4.0 + 0.1 * g as f64)
        });
        (ue, q)
    }

    #[test]
    fn sum_factorised_gradients_equal_the_dense_shape_function_sums() {
        let (ue, _) = samples();
        let h = natural_gradients(&ue);
        for g in 0..8 {
            for i in 0..3 {
                for k in 0..3 {
                    let dense: f64 = (0..8).map(|a| ue[a][i] * DXI[g][a][k]).sum();
                    assert!((h[i][k][g] - dense).abs() < 1e-14, "g {g} i {i} k {k}: {} vs {dense}", h[i][k][g]);
                }
            }
        }
    }

    #[test]
    fn sum_factorised_scatter_is_the_transpose_of_the_dense_sums() {
        let (_, q) = samples();
        let mut ql = [[[0.0; 8]; 3]; 3];
        for g in 0..8 {
            set_lane(&mut ql, g, &q[g]);
        }
        let f = natural_scatter(&ql);
        for a in 0..8 {
            for i in 0..3 {
                let dense: f64 = (0..8).map(|g| (0..3).map(|k| q[g][(i, k)] * DXI[g][a][k]).sum::<f64>()).sum();
                assert!((f[a][i] - dense).abs() < 1e-12, "a {a} i {i}: {} vs {dense}", f[a][i]);
            }
        }
    }

    /// The closed-form stiffness against central differences of the element's forces, on a
    /// distorted hex under a large deformation (no symmetry to hide an index error), for both
    /// materials, at ν = 0.49 (the volumetric terms dominate) and ν = 0.3.
    #[test]
    fn closed_form_stiffness_is_the_derivative_of_the_forces() {
        use crate::material::{NeoHookean, StVenantKirchhoff};
        let x: [[f64; 3]; 8] = std::array::from_fn(|a| {
            let n = HEX8_NATURAL[a];
            [0.5 * n[0] + 0.07 * n[1] * n[2], 0.6 * n[1] + 0.05 * n[0], 0.4 * n[2] + 0.08 * n[0] * n[1]]
        });
        let pre = Hex8FullPre::new(&x).unwrap();
        let (ue, _) = samples();
        let ue: [[f64; 3]; 8] = std::array::from_fn(|a| std::array::from_fn(|i| 0.15 * ue[a][i]));
        let conn = [std::array::from_fn::<u32, 8, _>(|a| a as u32)];
        fn check<M: Material>(mat: M, pre: &Hex8FullPre, conn: &[[u32; 8]; 1], ue: &[[f64; 3]; 8]) {
            let mut k = vec![0.0; 576];
            assert_eq!(Hex8Full.stiffness(mat, pre, ue, &mut k), Some(true));
            let h = 1e-6;
            let mut worst = 0.0f64;
            let scale = k.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for col in 0..24 {
                let (mut up, mut um) = (*ue, *ue);
                up[col / 3][col % 3] += h;
                um[col / 3][col % 3] -= h;
                let (mut fp, mut fm) = ([[0.0; 3]; 8], [[0.0; 3]; 8]);
                let pre = std::slice::from_ref(pre);
                Hex8Full.forces(mat, conn, pre, 0, &up, &[], &mut fp);
                Hex8Full.forces(mat, conn, pre, 0, &um, &[], &mut fm);
                for row in 0..24 {
                    let fd = (fp[row / 3][row % 3] - fm[row / 3][row % 3]) / (2.0 * h);
                    worst = worst.max((k[row * 24 + col] - fd).abs());
                }
            }
            assert!(worst < 1e-6 * scale, "closed form against differences: {worst:e} of {scale:e}");
        }
        for nu in [0.49, 0.3] {
            let e = Elastic { youngs_modulus: 3000.0, poisson_ratio: nu, density: 1000.0 };
            check(NeoHookean::from_elastic(&e), &pre, &conn, &ue);
            check(StVenantKirchhoff::from_elastic(&e), &pre, &conn, &ue);
        }
    }
}
