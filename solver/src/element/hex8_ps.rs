//! One-point hex8 with physical (assumed-strain) hourglass stabilisation: `hex8_ps`.
//!
//! The one-point part is hex8_ui's: the uniform gradient b_a = ∂h_a/∂X of Flanagan & Belytschko
//! (1981) and the exact volume V0, F = I + Σ_a u_a ⊗ b_a, forces V0 P(F) b_a. What differs is the
//! stiffness of the four hourglass modes: instead of an artificial κ_HG (λ+2μ) scaled one (which
//! at ν = 0.49 is ~50× too stiff in bending, hex8.rs), each mode gets the energy of the strain field
//! it stands for, in the manner of the assumed-strain stabilisation of Belytschko & Bindeman
//! (1993, "Assumed strain stabilization of the eight node hexahedral element", CMAME 105:225–260;
//! their ASQBI variant: parasitic shear removed, the bending energy that of a beam in bending).
//! Nothing is tuned: the stiffnesses come from μ, ν and the element's own half-lengths.
//!
//! Hourglass amplitudes (as hex8_ui): γ_α = Γ_α − b (X0ᵀΓ_α) (Γ = [ηζ, ξζ, ξη, ξηζ] at the nodes),
//! q_α = Σ_a γ_aα x_a = Σ_a γ_aα u_a (γ_αᵀX0 = 0), a spatial vector per mode that vanishes for
//! every affine field (so patch test and homogeneous states are those of the one-point element).
//!
//! Stiffness, derived on a rectangular element of half-lengths a_0, a_1, a_2 (natural axes ξ, η, ζ),
//! where γ = Γ and a mode field u_i = c h_α has q_iα = 8c. Write q̂_α,i for component i of mode α in
//! the element's axes, E = 2μ(1+ν), D = E/(1−ν²) = 2μ/(1−ν), V = V0.
//! - Bending, k ∈ {0,1,2} (the axis along which the strain varies), {j, l} the other two: the
//!   modes u_j = c_j ξ_j ξ_k and u_l = c_l ξ_l ξ_k give the normal strains ε_jj = e_j ξ_k,
//!   ε_ll = e_l ξ_k, e_j = q̂_l,j / (8 a_j), e_l = q̂_j,l / (8 a_l). Their parasitic shears are
//!   dropped and ε_kk (which would need u_k ∝ ξ_k², outside the trilinear space) is left free, so
//!   σ_kk = 0: plane stress across k, W_k = (D V / 6)(e_j² + e_l² + 2ν e_j e_l). This is what the
//!   incompatible-mode / enhanced-strain element (Wilson–Taylor, Puso 2000) gives on a rectangle,
//!   and what the assumed-strain (ASQBI) stabilisation of Belytschko & Bindeman is built to give:
//!   exact pure bending. A beam (e_l free) gets E V e_j²/6, the uniaxial bending energy; a plate in
//!   cylindrical bending (e_l = 0) D V e_j²/6. D → 4μ as ν → ½: no volumetric locking.
//! - Twist, α ∈ {0,1,2}, component α (e.g. u_z = c ξη): exactly trilinear and isochoric, pure shear,
//!   its exact energy ½ k q̂², k = μ V (1/a_j² + 1/a_l²) / 192.
//! - Mode 3 (u_i = c ξηζ): normal strain as in bending but uniaxial (both lateral strains would need
//!   non-trilinear fields), shears exact: ½ k q̂², k = V (E/a_i² + μ (1/a_j² + 1/a_l²)) / 576.
//! On a general hex a_i = |∂X/∂ξ_i| at the centre and the element's axes are the columns of the
//! rotation R0 of the polar decomposition of J0 = ∂X/∂ξ(0) (precomputed with the coefficients).
//!
//! Large deformation (objective and variational): the hourglass vectors are pulled back by the
//! one-point F, q̃_α = F⁻¹ q_α (a rotation x → Qx maps F → QF, q_α → Q q_α: q̃_α is unchanged), and
//!   W_e = V0 Ψ(F) + W_s(q̂),  q̂_α = R0ᵀ q̃_α,
//! W_s the quadratic form above. Its gradient, with s_α = ∂W_s/∂q̃_α = R0 ∂W_s/∂q̂_α, t_α = F⁻ᵀ s_α and dq̃_α = F⁻¹ dq_α − F⁻¹ dF q̃_α:
//!   f_a = (V0 P − Σ_α t_α ⊗ q̃_α) b_a + Σ_α γ_aα t_α.
//! The stabilisation energy is physical (it is the bending energy of the element), so it counts
//! as strain energy and not as the artificial hourglass energy of [`Energies::hourglass`].
//!
//! Critical time step from an element bound (Weyl): λ_max(M_e⁻¹K_e) ≤ ω_1pt² + ω_hg², with the
//! one-point bound of hex8_ui (κ = 0) ω_1pt² ≤ 8 (λ+2μ) Σ_a |b_a|² / ρ and, for the constant
//! reference stabilisation stiffness (γ ⊗ R0) K̂ (γ ⊗ R0)ᵀ against the lumped mass ρV0/8,
//! ω_hg² ≤ 8 λ_max(K̂) λ_max(γᵀγ) / (ρ V0): λ_max(K̂) by Gerschgorin on its 2×2 and 1×1 blocks,
//! λ_max(γᵀγ) by the largest absolute row sum of the 4×4 Gram matrix.

use super::hex8::{dot8, uniform_gradient, GAMMA};
use super::{ElementCheck, Energies, Formulation, Kernel};
use crate::material::{cofactor, von_mises, Elastic, Material};
use crate::math::{Mat3, Vec3};
use crate::mesh::HEX8_NATURAL;

/// Per-element precomputed data (TL: constant over the run). 70 f64 = 560 bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hex8PsPre {
    /// dh[j][a] = ∂h_a/∂X_j (uniform gradient).
    pub dh: [[f64; 8]; 3],
    /// γ_α (row α, one value per node).
    pub gamma: [[f64; 8]; 4],
    /// Reference volume V0.
    pub v0: f64,
    /// The element's axes R0 (columns).
    pub r0: Mat3,
    /// Bending, per axis k: [A, B, C], W_k = ½ (A q̂_l,j² + B q̂_j,l² + 2C q̂_l,j q̂_j,l).
    pub bend: [[f64; 3]; 3],
    /// Twist stiffness of mode α ∈ {0,1,2} (component α).
    pub twist: [f64; 3],
    /// Mode-3 stiffness per component.
    pub warp: [f64; 3],
    /// Eigenvalue bound coefficient k_e (λ_max(M_e⁻¹K_e) ≤ k_e/ρ for the lumped mass ρV0/8).
    pub bound: f64,
}

/// ∂W_s/∂q̂ (module docs): the stabilisation's generalised forces in the element's axes.
#[inline(always)]
fn stabilisation_gradient(p: &Hex8PsPre, q: &[Vec3; 4]) -> [Vec3; 4] {
    let mut g = [Vec3::zeros(); 4];
    for k in 0..3 {
        let (j, l) = ((k + 1) % 3, (k + 2) % 3);
        let [a, b, c] = p.bend[k];
        let (x, y) = (q[l][j], q[j][l]);
        g[l][j] = a * x + c * y;
        g[j][l] = b * y + c * x;
    }
    for al in 0..3 {
        g[al][al] = p.twist[al] * q[al][al];
    }
    for i in 0..3 {
        g[3][i] = p.warp[i] * q[3][i];
    }
    g
}

impl Hex8PsPre {
    /// Precompute one element from its reference node coordinates and elastic constants;
    /// errors (value, mirrored) on a non-positive Jacobian as [`uniform_gradient`].
    pub fn new(x: &[[f64; 3]; 8], elastic: &Elastic) -> std::result::Result<Self, (f64, bool)> {
        let (b, v0) = uniform_gradient(x)?;
        let dh = std::array::from_fn(|j| std::array::from_fn(|a| b[a][j]));
        // γ_aα = Γ_aα − Σ_i b_ai (X0ᵀΓ)_iα.
        let mut xg = [[0.0; 4]; 3];
        for a in 0..8 {
            for i in 0..3 {
                for al in 0..4 {
                    xg[i][al] += x[a][i] * GAMMA[a][al];
                }
            }
        }
        let gamma: [[f64; 8]; 4] = std::array::from_fn(|al| {
            std::array::from_fn(|a| GAMMA[a][al] - (0..3).map(|i| b[a][i] * xg[i][al]).sum::<f64>())
        });
        // Centre Jacobian J0_ik = Σ_a X_ai ξ_ak / 8, its half-lengths and polar rotation.
        let mut j0 = Mat3::zeros();
        for a in 0..8 {
            for i in 0..3 {
                for k in 0..3 {
                    j0[(i, k)] += x[a][i] * HEX8_NATURAL[a][k] / 8.0;
                }
            }
        }
        let half: [f64; 3] = std::array::from_fn(|k| j0.column(k).norm());
        let svd = j0.svd(true, true);
        let r0 = svd.u.expect("computed") * svd.v_t.expect("computed");
        let (mu, e, nu) = (elastic.mu(), elastic.youngs_modulus, elastic.poisson_ratio);
        let d = e / (1.0 - nu * nu);
        let inv2: [f64; 3] = std::array::from_fn(|k| 1.0 / (half[k] * half[k]));
        let bend: [[f64; 3]; 3] = std::array::from_fn(|k| {
            let (j, l) = ((k + 1) % 3, (k + 2) % 3);
            let s = d * v0 / 192.0;
            [s * inv2[j], s * inv2[l], s * nu * (inv2[j] * inv2[l]).sqrt()]
        });
        let twist: [f64; 3] = std::array::from_fn(|al| mu * v0 * (inv2[(al + 1) % 3] + inv2[(al + 2) % 3]) / 192.0);
        let warp: [f64; 3] =
            std::array::from_fn(|i| v0 * (e * inv2[i] + mu * (inv2[(i + 1) % 3] + inv2[(i + 2) % 3])) / 576.0);
        let k_max = bend
            .iter()
            .map(|[a, b, c]| a.max(*b) + c.abs())
            .chain(twist.iter().chain(&warp).copied())
            .fold(0.0, f64::max);
        let gram_row_max = (0..4)
            .map(|al| (0..4).map(|be| (0..8).map(|a| gamma[al][a] * gamma[be][a]).sum::<f64>().abs()).sum::<f64>())
            .fold(0.0, f64::max);
        let sum_sq: f64 = b.iter().flatten().map(|v| v * v).sum();
        let bound = 8.0 * elastic.p_modulus() * sum_sq + 8.0 * k_max * gram_row_max / v0;
        Ok(Hex8PsPre { dh, gamma, v0, r0, bend, twist, warp, bound })
    }
}

/// Nodal displacements as rows: ue[i][a] = u_i of node a. (Plain loops here and below:
/// `std::array::from_fn` in the step was not always inlined.)
#[inline(always)]
fn rows(u: &[[f64; 3]; 8]) -> [[f64; 8]; 3] {
    let mut r = [[0.0; 8]; 3];
    for i in 0..3 {
        for a in 0..8 {
            r[i][a] = u[a][i];
        }
    }
    r
}

#[inline(always)]
fn deformation_gradient(p: &Hex8PsPre, ue: &[[f64; 8]; 3]) -> Mat3 {
    let mut f = Mat3::identity();
    for i in 0..3 {
        for j in 0..3 {
            f[(i, j)] += dot8(&ue[i], &p.dh[j]);
        }
    }
    f
}

/// q̃_α = F⁻¹ q_α (module docs), with F⁻¹ = cof(F)ᵀ / J.
#[inline(always)]
fn pulled_back_amplitudes(p: &Hex8PsPre, ue: &[[f64; 8]; 3], finv: &Mat3) -> [Vec3; 4] {
    let mut qt = [Vec3::zeros(); 4];
    for al in 0..4 {
        let q = Vec3::new(dot8(&p.gamma[al], &ue[0]), dot8(&p.gamma[al], &ue[1]), dot8(&p.gamma[al], &ue[2]));
        qt[al] = finv * q;
    }
    qt
}

/// q̂_α = R0ᵀ q̃_α: the amplitudes in the element's axes.
#[inline(always)]
fn local(p: &Hex8PsPre, qt: &[Vec3; 4]) -> [Vec3; 4] {
    let mut qh = [Vec3::zeros(); 4];
    for al in 0..4 {
        qh[al] = p.r0.tr_mul(&qt[al]);
    }
    qh
}

/// Nodal forces of one element (module docs) from the displacements of its 8 nodes, and J = det F.
#[inline(always)]
pub fn element_forces<M: Material>(p: &Hex8PsPre, mat: &M, u: &[[f64; 3]; 8]) -> ([[f64; 3]; 8], f64) {
    let ue = rows(u);
    let f = deformation_gradient(p, &ue);
    let (pk, j) = mat.pk1_and_j(&f);
    let finv = cofactor(&f).transpose() / j;
    let qt = pulled_back_amplitudes(p, &ue, &finv);
    let mut ptot = pk * p.v0;
    let g = stabilisation_gradient(p, &local(p, &qt));
    let mut t = [Vec3::zeros(); 4];
    for al in 0..4 {
        t[al] = finv.tr_mul(&(p.r0 * g[al]));
        ptot -= t[al] * qt[al].transpose();
    }
    let mut out = [[0.0; 3]; 8];
    for (a, o) in out.iter_mut().enumerate() {
        for i in 0..3 {
            o[i] = ptot[(i, 0)] * p.dh[0][a]
                + ptot[(i, 1)] * p.dh[1][a]
                + ptot[(i, 2)] * p.dh[2][a]
                + (t[0][i] * p.gamma[0][a] + t[1][i] * p.gamma[1][a])
                + (t[2][i] * p.gamma[2][a] + t[3][i] * p.gamma[3][a]);
        }
    }
    (out, j)
}

/// Element energy W_e = V0 Ψ(F) + W_s(q̂) (module docs).
pub fn element_energy<M: Material>(p: &Hex8PsPre, mat: &M, u: &[[f64; 3]; 8]) -> f64 {
    let ue = rows(u);
    let f = deformation_gradient(p, &ue);
    let finv = cofactor(&f).transpose() / f.determinant();
    let qt = pulled_back_amplitudes(p, &ue, &finv);
    let qh = local(p, &qt);
    let g = stabilisation_gradient(p, &qh);
    let stab: f64 = (0..4).map(|al| qh[al].dot(&g[al])).sum();
    p.v0 * mat.energy(&f) + 0.5 * stab
}

/// The hex8_ps kernel: one-point hex8 with physical hourglass stabilisation (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hex8Ps;

/// The force kernel for a range of elements, inlined into the block layer's non-inlined
/// per-chunk functions ([`super::chunk_forces`]).
#[inline(always)]
fn forces_kernel<M: Material>(
    mat: M,
    conn: &[[u32; 8]],
    pre: &[Hex8PsPre],
    first: usize,
    u: &[[f64; 3]],
    out: &mut [[f64; 3]],
) -> ElementCheck {
    let mut check = ElementCheck::NONE;
    for (e, (c, p)) in conn.iter().zip(pre).enumerate() {
        let (fe, j) = element_forces(p, &mat, &super::gather8(c, u));
        let mut sum = 0.0;
        for (o, v) in out[8 * e..8 * e + 8].iter_mut().zip(&fe) {
            *o = *v;
            sum += v[0] + v[1] + v[2];
        }
        let finite = sum.is_finite();
        check.note(first + e, j, finite);
    }
    check
}

impl Kernel for Hex8Ps {
    type Conn = [u32; 8];
    fn cells(conn: &[Self::Conn]) -> super::Cells<'_> {
        super::Cells::Hex8Centre(conn)
    }
    type Pre = Hex8PsPre;
    const NODES: usize = 8;
    const QUANTITY: &'static str = "reference Jacobian (min det J)";
    const MIRROR_FIX: &'static str = super::HEX8_MIRROR_FIX;

    fn formulation(&self) -> Formulation {
        Formulation::Hex8Ps
    }
    fn precompute(&self, x: &[[f64; 3]], elastic: &Elastic) -> std::result::Result<Hex8PsPre, (f64, bool)> {
        Hex8PsPre::new(x.try_into().expect("8 nodes"), elastic)
    }
    fn volume(pre: &Hex8PsPre) -> f64 {
        pre.v0
    }
    #[inline(always)]
    fn forces<M: Material>(
        &self,
        mat: M,
        conn: &[[u32; 8]],
        pre: &[Hex8PsPre],
        first: usize,
        u: &[[f64; 3]],
        _nodal: &[f64],
        out: &mut [[f64; 3]],
    ) -> ElementCheck {
        forces_kernel(mat, conn, pre, first, u, out)
    }
    /// Strain energy Σ W_e (the stabilisation energy is physical: no hourglass share).
    fn energies<M: Material>(
        &self,
        mat: M,
        _elastic: &Elastic,
        conn: &[[u32; 8]],
        pre: &[Hex8PsPre],
        u: &[[f64; 3]],
        _nodal: &[f64],
    ) -> Energies {
        let strain = conn.iter().zip(pre).map(|(c, p)| element_energy(p, &mat, &super::gather8(c, u))).sum();
        Energies { strain, hourglass: 0.0 }
    }
    /// Characteristic length from the element bound (module docs): Δt_e = 2/ω_e with
    /// ω_e² ≤ k_e/ρ, so L_e = c Δt_e = 2 √((λ+2μ)/k_e).
    fn critical_length(&self, pre: &Hex8PsPre, elastic: &Elastic) -> f64 {
        2.0 * (elastic.p_modulus() / pre.bound).sqrt()
    }
    /// Reference eigenvalue bound coefficient k_e (module docs).
    fn eigenvalue_bound(&self, pre: &Hex8PsPre, _elastic: &Elastic) -> f64 {
        pre.bound
    }
    /// J and von Mises stress of the one-point F.
    fn element_field<M: Material>(&self, mat: M, c: &[u32; 8], p: &Hex8PsPre, u: &[[f64; 3]]) -> (f64, f64) {
        let f = deformation_gradient(p, &rows(&super::gather8(c, u)));
        (f.determinant(), von_mises(&f, &mat.pk1(&f)))
    }
}
