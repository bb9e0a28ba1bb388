//! Fully integrated hex8 with selectively reduced integration of the volumetric term: the
//! "Hexa" benchmark element of docs/algorithms.md §4 (slower; for reference). No hourglass control is
//! needed: 2×2×2 Gauss integration of the deviatoric part has no zero-energy modes.
//!
//! Gauss points ξ_g = HEX8_NATURAL[g]/√3 (point g nearest node g), weights w_g = det J0(ξ_g).
//! F_g = I + (Σ_a u_a ⊗ ∂h_a/∂ξ(ξ_g)) J0(ξ_g)⁻¹, i.e. ∂h_a/∂X = J0⁻ᵀ ∂h_a/∂ξ: J0⁻¹ and w_g are
//! stored per point, the natural derivatives are constants ([`DXI`]), keeping the data compact.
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
use crate::material::{cofactor, von_mises, Elastic, Material};
use crate::math::Mat3;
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
    /// J0(ξ_g)⁻¹ per Gauss point ((J0)_ij = ∂X_i/∂ξ_j).
    pub jinv: [Mat3; 8],
    /// w_g = det J0(ξ_g) (unit Gauss weights): the volume each point represents.
    pub w: [f64; 8],
    /// V0 = Σ_g w_g (exact).
    pub v0: f64,
}

impl Hex8FullPre {
    /// Precompute one element; Err(min det J0, all negative) on a non-positive Jacobian.
    pub fn new(x: &[[f64; 3]; 8]) -> std::result::Result<Self, (f64, bool)> {
        let mut jinv = [Mat3::zeros(); 8];
        let mut w = [0.0; 8];
        let mut min_det = f64::INFINITY;
        let mut all_negative = true;
        for g in 0..8 {
            let j0 = Mat3::from_fn(|i, k| (0..8).map(|a| x[a][i] * DXI[g][a][k]).sum());
            let det = j0.determinant();
            min_det = min_det.min(det);
            all_negative &= det < 0.0;
            w[g] = det;
            jinv[g] = j0.try_inverse().unwrap_or(Mat3::zeros());
        }
        if !(min_det > 0.0) {
            return Err((min_det, all_negative));
        }
        Ok(Hex8FullPre { jinv, w, v0: w.iter().sum() })
    }

    /// ∂h_a/∂X at Gauss point g.
    pub fn gradients(&self, g: usize) -> [[f64; 3]; 8] {
        let ji = &self.jinv[g];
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

/// F at the 8 Gauss points: F_g = I + (Σ_a u_a ⊗ ∂h_a/∂ξ) J0⁻¹.
#[inline(always)]
fn deformation_gradients(p: &Hex8FullPre, ue: &[[f64; 3]; 8]) -> [Mat3; 8] {
    let mut fs = [Mat3::identity(); 8];
    for g in 0..8 {
        let mut h = Mat3::zeros();
        for a in 0..8 {
            let d = &DXI[g][a];
            for i in 0..3 {
                for k in 0..3 {
                    h[(i, k)] += ue[a][i] * d[k];
                }
            }
        }
        fs[g] += h * p.jinv[g];
    }
    fs
}

/// Force kernel (module docs), inlined into the block layer's per-chunk functions.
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
        let fs = deformation_gradients(p, &super::gather8(c, u));
        let js: [f64; 8] = std::array::from_fn(|g| fs[g].determinant());
        let jbar = (0..8).map(|g| p.w[g] * js[g]).sum::<f64>() / p.v0;
        let p_bar = mat.pressure(jbar);
        let mut fe = [[0.0; 3]; 8];
        let mut min_j = f64::INFINITY;
        for g in 0..8 {
            let f = &fs[g];
            let (pk, j) = mat.pk1_and_j(f);
            min_j = if j.is_nan() { f64::NEG_INFINITY } else { min_j.min(j) };
            // P̂ = P + (p(J̄) − p(J_g)) cof F; f_a += w P̂ J0⁻ᵀ ∂h_a/∂ξ, so form Q = w P̂ J0⁻ᵀ once.
            let pk = pk + cofactor(f) * (p_bar - mat.pressure(j));
            let q = pk * p.jinv[g].transpose() * p.w[g];
            for a in 0..8 {
                let d = &DXI[g][a];
                for i in 0..3 {
                    fe[a][i] += q[(i, 0)] * d[0] + q[(i, 1)] * d[1] + q[(i, 2)] * d[2];
                }
            }
        }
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
