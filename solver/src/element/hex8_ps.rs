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

use super::hex8::{dot8, gamma_rows, gram_row_sum_max, uniform_gradient, x0_gamma, GAMMA_ROWS};
use super::{ElementCheck, Energies, Formulation, Kernel};
use crate::material::{cofactor, von_mises, Elastic, Material};
use crate::math::{cofactor_lanes, det_lanes, Lanes, Mat3, Mat3Lanes, Vec3, IDENTITY_LANES};
use crate::mesh::HEX8_NATURAL;

/// Per-element precomputed data (TL: constant over the run). 53 f64 = 424 bytes: the
/// stabilisation stiffnesses are not stored but formed in the step from the element's scaled
/// half-lengths and the block's elastic constants ([`Hex8Ps::stiffness`]), and γ is not stored
/// either (module docs: the amplitudes and forces need only X0ᵀΓ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hex8PsPre {
    /// dh[j][a] = ∂h_a/∂X_j (uniform gradient).
    pub dh: [[f64; 8]; 3],
    /// X0ᵀΓ: row i (coordinate), column α (hourglass mode).
    pub xg: [[f64; 4]; 3],
    /// Reference volume V0.
    pub v0: f64,
    /// The element's axes R0 (columns).
    pub r0: Mat3,
    /// w_k = V0 / (192 a_k²) for the half-lengths a_k.
    pub w: [f64; 3],
    /// r_k = V0 / (192 a_j a_l), {j, l} the axes other than k.
    pub r: [f64; 3],
    /// Eigenvalue bound coefficient k_e (λ_max(M_e⁻¹K_e) ≤ k_e/ρ for the lumped mass ρV0/8).
    pub bound: f64,
}

/// The stabilisation stiffnesses of one element (module docs), formed from its [`Hex8PsPre`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stiffness {
    /// Bending, per axis k: [A, B, C], W_k = ½ (A q̂_l,j² + B q̂_j,l² + 2C q̂_l,j q̂_j,l).
    pub bend: [[f64; 3]; 3],
    /// Twist stiffness of mode α ∈ {0,1,2} (component α).
    pub twist: [f64; 3],
    /// Mode-3 stiffness per component.
    pub warp: [f64; 3],
}

impl Hex8PsPre {
    /// γ_α (row α, one value per node a) = Γ_aα − Σ_i ∂h_a/∂X_i (X0ᵀΓ)_iα (tests, the GPU's data).
    pub fn gamma_rows(&self) -> [[f64; 8]; 4] {
        gamma_rows(&self.dh, &self.xg)
    }
}

/// ∂W_s/∂q̂ (module docs): the stabilisation's generalised forces in the element's axes.
#[inline(always)]
fn stabilisation_gradient(k: &Stiffness, q: &[Vec3; 4]) -> [Vec3; 4] {
    let mut g = [Vec3::zeros(); 4];
    for ax in 0..3 {
        let (j, l) = ((ax + 1) % 3, (ax + 2) % 3);
        let [a, b, c] = k.bend[ax];
        let (x, y) = (q[l][j], q[j][l]);
        g[l][j] = a * x + c * y;
        g[j][l] = b * y + c * x;
    }
    for al in 0..3 {
        g[al][al] = k.twist[al] * q[al][al];
    }
    for i in 0..3 {
        g[3][i] = k.warp[i] * q[3][i];
    }
    g
}

impl Hex8PsPre {
    /// Precompute one element from its reference node coordinates and elastic constants;
    /// errors (value, mirrored) on a non-positive Jacobian as [`uniform_gradient`].
    pub fn new(x: &[[f64; 3]; 8], elastic: &Elastic) -> std::result::Result<Self, (f64, bool)> {
        let (b, v0) = uniform_gradient(x)?;
        let dh = std::array::from_fn(|j| std::array::from_fn(|a| b[a][j]));
        let xg = x0_gamma(x);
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
        let w = std::array::from_fn(|k| v0 / (192.0 * half[k] * half[k]));
        let r = std::array::from_fn(|k| v0 / (192.0 * half[(k + 1) % 3] * half[(k + 2) % 3]));
        let mut p = Hex8PsPre { dh, xg, v0, r0, w, r, bound: 0.0 };
        let stiff = Hex8Ps::new(elastic).stiffness(&p);
        let k_max = stiff
            .bend
            .iter()
            .map(|[a, b, c]| a.max(*b) + c.abs())
            .chain(stiff.twist.iter().chain(&stiff.warp).copied())
            .fold(0.0, f64::max);
        let gram_row_max = gram_row_sum_max(&p.gamma_rows());
        let sum_sq: f64 = b.iter().flatten().map(|v| v * v).sum();
        p.bound = 8.0 * elastic.p_modulus() * sum_sq + 8.0 * k_max * gram_row_max / v0;
        Ok(p)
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

/// The displacement gradient H = F − I = Σ_a u_a ⊗ ∂h_a/∂X.
#[inline(always)]
fn displacement_gradient(p: &Hex8PsPre, ue: &[[f64; 8]; 3]) -> Mat3 {
    let mut h = Mat3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            h[(i, j)] = dot8(&ue[i], &p.dh[j]);
        }
    }
    h
}

/// The hourglass amplitudes q_α = Σ_a γ_aα u_a without γ: with γ_aα = Γ_aα − Σ_j b_aj (X0ᵀΓ)_jα,
/// q_α = Σ_a Γ_aα u_a − H (X0ᵀΓ)_α (Γ is ±1, so the first sum is additions).
#[inline(always)]
fn amplitudes(p: &Hex8PsPre, ue: &[[f64; 8]; 3], h: &Mat3) -> [Vec3; 4] {
    let mut q = [Vec3::zeros(); 4];
    for al in 0..4 {
        for i in 0..3 {
            q[al][i] = dot8(&GAMMA_ROWS[al], &ue[i])
                - (h[(i, 0)] * p.xg[0][al] + h[(i, 1)] * p.xg[1][al] + h[(i, 2)] * p.xg[2][al]);
        }
    }
    q
}

/// q̃_α = F⁻¹ q_α (module docs), with F⁻¹ = cof(F)ᵀ / J.
#[inline(always)]
fn pulled_back(finv: &Mat3, q: &[Vec3; 4]) -> [Vec3; 4] {
    let mut qt = [Vec3::zeros(); 4];
    for al in 0..4 {
        qt[al] = finv * q[al];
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

/// Element energy W_e = V0 Ψ(F) + W_s(q̂) (module docs).
pub fn element_energy<M: Material>(k: &Hex8Ps, p: &Hex8PsPre, mat: &M, u: &[[f64; 3]; 8]) -> f64 {
    let ue = rows(u);
    let h = displacement_gradient(p, &ue);
    let f = h + Mat3::identity();
    let finv = cofactor(&f).transpose() / f.determinant();
    let qh = local(p, &pulled_back(&finv, &amplitudes(p, &ue, &h)));
    let g = stabilisation_gradient(&k.stiffness(p), &qh);
    let stab: f64 = (0..4).map(|al| qh[al].dot(&g[al])).sum();
    p.v0 * mat.energy(&f) + 0.5 * stab
}

/// The hex8_ps kernel: one-point hex8 with physical hourglass stabilisation (module docs). It
/// holds the block's elastic constants that the stabilisation stiffnesses need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hex8Ps {
    /// D = E/(1−ν²).
    d: f64,
    /// D ν.
    d_nu: f64,
    /// μ.
    mu: f64,
    /// E/3 and μ/3 (mode 3).
    e_third: f64,
    mu_third: f64,
}

impl Hex8Ps {
    /// The kernel for a block of these elastic constants.
    pub fn new(elastic: &Elastic) -> Self {
        let (mu, e, nu) = (elastic.mu(), elastic.youngs_modulus, elastic.poisson_ratio);
        let d = e / (1.0 - nu * nu);
        Hex8Ps { d, d_nu: d * nu, mu, e_third: e / 3.0, mu_third: mu / 3.0 }
    }

    /// The stabilisation stiffnesses of one element (module docs): with w_k = V0/(192 a_k²) and
    /// r_k = V0/(192 a_j a_l), bending [D w_j, D w_l, D ν r_k], twist μ (w_j + w_l), mode 3
    /// (E w_i + μ (w_j + w_l))/3.
    #[inline(always)]
    pub fn stiffness(&self, p: &Hex8PsPre) -> Stiffness {
        let w = p.w;
        let mut k = Stiffness { bend: [[0.0; 3]; 3], twist: [0.0; 3], warp: [0.0; 3] };
        for ax in 0..3 {
            let (j, l) = ((ax + 1) % 3, (ax + 2) % 3);
            k.bend[ax] = [self.d * w[j], self.d * w[l], self.d_nu * p.r[ax]];
            k.twist[ax] = self.mu * (w[j] + w[l]);
            k.warp[ax] = self.e_third * w[ax] + self.mu_third * (w[j] + w[l]);
        }
        k
    }
}

/// Elements per group of the force kernel: one element per lane ([`Lanes`]).
const GROUP: usize = 8;

/// The per-element constants of a group, one element per lane.
struct GroupData {
    /// (X0ᵀΓ)_jα: `xg[j][α]`.
    xg: [[Lanes; 4]; 3],
    r0: Mat3Lanes,
    w: [Lanes; 3],
    r: [Lanes; 3],
    v0: Lanes,
}

impl GroupData {
    fn new() -> Self {
        let zero = [0.0; GROUP];
        GroupData { xg: [[zero; 4]; 3], r0: [[zero; 3]; 3], w: [zero; 3], r: [zero; 3], v0: zero }
    }

    /// Lane g from one element's data.
    #[inline(always)]
    fn set(&mut self, g: usize, p: &Hex8PsPre) {
        for j in 0..3 {
            for al in 0..4 {
                self.xg[j][al][g] = p.xg[j][al];
            }
            for m in 0..3 {
                self.r0[j][m][g] = p.r0[(j, m)];
            }
            self.w[j][g] = p.w[j];
            self.r[j][g] = p.r[j];
        }
        self.v0[g] = p.v0;
    }
}

impl super::hex8::DhRows for Hex8PsPre {
    #[inline(always)]
    fn dh_rows(&self) -> &[[f64; 8]; 3] {
        &self.dh
    }
}

/// The force kernel for a range of elements (module docs), in groups of [`GROUP`] elements:
/// the gradients and Σ_a Γ_aα u_a element by element (rows of 8 nodes), everything from F to
/// P_tot and t_α with one element per lane (each operation one vector operation for 4 elements,
/// where element by element the 3×3 algebra was scalar), then the nodal forces element by element.
/// Lanes past the end of a short group hold the previous group's values (or the identity), whose
/// results are not used. Inlined into the block layer's non-inlined per-chunk functions
/// ([`super::chunk_forces`]).
#[inline(always)]
fn forces_kernel<M: Material>(
    k: &Hex8Ps,
    mat: M,
    conn: &[[u32; 8]],
    pre: &[Hex8PsPre],
    first: usize,
    u: &[[f64; 3]],
    out: &mut [[f64; 3]],
) -> ElementCheck {
    let mut check = ElementCheck::NONE;
    // Γ through an opaque reference: as a constant, its ±1 products were folded into mixed
    // additions and subtractions, which no longer vectorise as rows of 8.
    let gamma: &[[f64; 8]; 4] = std::hint::black_box(&GAMMA_ROWS);
    let zero = [0.0; GROUP];
    let mut f = IDENTITY_LANES;
    let mut gu = [[zero; 3]; 4];
    let mut d = GroupData::new();
    for (gi, ((cg, pg), og)) in conn.chunks(GROUP).zip(pre.chunks(GROUP)).zip(out.chunks_mut(8 * GROUP)).enumerate() {
        for (g, (c, p)) in cg.iter().zip(pg).enumerate() {
            let ue = rows(&super::gather8(c, u));
            for i in 0..3 {
                for j in 0..3 {
                    f[i][j][g] = dot8(&ue[i], &p.dh[j]) + if i == j { 1.0 } else { 0.0 };
                }
            }
            for al in 0..4 {
                for i in 0..3 {
                    gu[al][i][g] = dot8(&gamma[al], &ue[i]);
                }
            }
            d.set(g, p);
        }
        let (pb, t, jac) = group_stress(k, &mat, &f, &gu, &d);
        for (g, (p, o)) in pg.iter().zip(og.chunks_exact_mut(8)).enumerate() {
            // fe[i][a]: rows of 8 nodes (vector operations), then node by node into `out`.
            let mut fe = [[0.0; 8]; 3];
            for i in 0..3 {
                let (p0, p1, p2) = (pb[i][0][g], pb[i][1][g], pb[i][2][g]);
                let (t0, t1, t2, t3) = (t[0][i][g], t[1][i][g], t[2][i][g], t[3][i][g]);
                for a in 0..8 {
                    fe[i][a] = p0 * p.dh[0][a]
                        + p1 * p.dh[1][a]
                        + p2 * p.dh[2][a]
                        + (t0 * gamma[0][a] + t1 * gamma[1][a])
                        + (t2 * gamma[2][a] + t3 * gamma[3][a]);
                }
            }
            let mut sum = [0.0; 8];
            for a in 0..8 {
                o[a] = [fe[0][a], fe[1][a], fe[2][a]];
                sum[a] = fe[0][a] + fe[1][a] + fe[2][a];
            }
            // One finiteness test per element: a NaN or infinity anywhere makes the sum non-finite.
            let sum = ((sum[0] + sum[4]) + (sum[2] + sum[6])) + ((sum[1] + sum[5]) + (sum[3] + sum[7]));
            check.note(first + GROUP * gi + g, jac[g], sum.is_finite());
        }
    }
    check
}

/// One group's P_tot − Σ_α t_α ⊗ (X0ᵀΓ)_α (so that f_a = that · b_a + Σ_α Γ_aα t_α, see
/// [`element_energy`]'s helpers for the same steps element by element), the t_α and J, one
/// element per lane, from F and Σ_a Γ_aα u_a.
#[inline(always)]
fn group_stress<M: Material>(
    k: &Hex8Ps,
    mat: &M,
    f: &Mat3Lanes,
    gu: &[[Lanes; 3]; 4],
    d: &GroupData,
) -> (Mat3Lanes, [[Lanes; 3]; 4], Lanes) {
    let cof = cofactor_lanes(f);
    let jac = det_lanes(f, &cof);
    let pk = mat.pk1_lanes(f, &cof, &jac);
    let mut inv_j = [0.0; GROUP];
    for g in 0..GROUP {
        inv_j[g] = 1.0 / jac[g];
    }
    // q̃_α = F⁻¹ q_α with F⁻¹ = cof(F)ᵀ/J and q_α = Σ_a Γ_aα u_a − H (X0ᵀΓ)_α, H = F − I (its
    // diagonal subtracted in place: a copy of H for the group cost 0.8 % more instructions).
    let mut qt = [[[0.0; GROUP]; 3]; 4];
    for al in 0..4 {
        let mut q = [[0.0; GROUP]; 3];
        for i in 0..3 {
            for g in 0..GROUP {
                let hx = (f[i][0][g] - if i == 0 { 1.0 } else { 0.0 }) * d.xg[0][al][g]
                    + (f[i][1][g] - if i == 1 { 1.0 } else { 0.0 }) * d.xg[1][al][g]
                    + (f[i][2][g] - if i == 2 { 1.0 } else { 0.0 }) * d.xg[2][al][g];
                q[i][g] = gu[al][i][g] - hx;
            }
        }
        for i in 0..3 {
            for g in 0..GROUP {
                qt[al][i][g] = (cof[0][i][g] * q[0][g] + cof[1][i][g] * q[1][g] + cof[2][i][g] * q[2][g]) * inv_j[g];
            }
        }
    }
    // q̂_α = R0ᵀ q̃_α, then ∂W_s/∂q̂ (module docs; stiffnesses as [`Hex8Ps::stiffness`]).
    let mut qh = [[[0.0; GROUP]; 3]; 4];
    for al in 0..4 {
        for m in 0..3 {
            for g in 0..GROUP {
                qh[al][m][g] =
                    d.r0[0][m][g] * qt[al][0][g] + d.r0[1][m][g] * qt[al][1][g] + d.r0[2][m][g] * qt[al][2][g];
            }
        }
    }
    let mut gs = [[[0.0; GROUP]; 3]; 4];
    for ax in 0..3 {
        let (j, l) = ((ax + 1) % 3, (ax + 2) % 3);
        for g in 0..GROUP {
            let (x, y) = (qh[l][j][g], qh[j][l][g]);
            let c = k.d_nu * d.r[ax][g];
            gs[l][j][g] = k.d * d.w[j][g] * x + c * y;
            gs[j][l][g] = k.d * d.w[l][g] * y + c * x;
            let wjl = d.w[j][g] + d.w[l][g];
            gs[ax][ax][g] = k.mu * wjl * qh[ax][ax][g];
            gs[3][ax][g] = (k.e_third * d.w[ax][g] + k.mu_third * wjl) * qh[3][ax][g];
        }
    }
    // t_α = F⁻ᵀ R0 ∂W_s/∂q̂_α; P_tot − Σ_α t_α ⊗ (X0ᵀΓ)_α = V0 P − Σ_α t_α ⊗ (q̃_α + (X0ᵀΓ)_α).
    let mut t = [[[0.0; GROUP]; 3]; 4];
    let mut pb = [[[0.0; GROUP]; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            for g in 0..GROUP {
                pb[i][j][g] = pk[i][j][g] * d.v0[g];
            }
        }
    }
    for al in 0..4 {
        let mut s = [[0.0; GROUP]; 3];
        for i in 0..3 {
            for g in 0..GROUP {
                s[i][g] = d.r0[i][0][g] * gs[al][0][g] + d.r0[i][1][g] * gs[al][1][g] + d.r0[i][2][g] * gs[al][2][g];
            }
        }
        for m in 0..3 {
            for g in 0..GROUP {
                t[al][m][g] = (cof[m][0][g] * s[0][g] + cof[m][1][g] * s[1][g] + cof[m][2][g] * s[2][g]) * inv_j[g];
            }
        }
        for i in 0..3 {
            for j in 0..3 {
                for g in 0..GROUP {
                    pb[i][j][g] -= t[al][i][g] * (qt[al][j][g] + d.xg[j][al][g]);
                }
            }
        }
    }
    (pb, t, jac)
}

/// [`forces_kernel`] in explicit AVX2 code, for [`Kernel::forces_avx2`], with hex8_ui's row
/// helpers (a row of 8 node values is two 4-wide vectors): F as hex8_ui's AVX2 kernel forms it,
/// the 12 sums Σ_a Γ_aα u_ai reduced four at a time by shuffles, the same [`group_stress`], and
/// each element's forces as rows written out by 4×4 transposes. Every operation is
/// [`forces_kernel`]'s, in the same order, without fused multiply-add, so the two give the same
/// forces and J bit for bit (test `kernels::kernels_are_bit_identical_on_1_and_2_threads_and_both_builds`).
/// Left to the compiler, the dot products of the rows took 17 instructions each.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{group_stress, GroupData, Hex8Ps, Hex8PsPre, GROUP};
    use crate::element::hex8::avx2::{finite_and_scatter, group_deformation, half_sum, madd3, reduce4, row, Row};
    use crate::element::hex8::GAMMA_ROWS;
    use crate::element::ElementCheck;
    use crate::material::Material;
    use crate::math::IDENTITY_LANES;
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx2")]
    pub(super) fn forces_kernel<M: Material>(
        k: &Hex8Ps,
        mat: M,
        conn: &[[u32; 8]],
        pre: &[Hex8PsPre],
        first: usize,
        u: &[[f64; 3]],
        out: &mut [[f64; 3]],
    ) -> ElementCheck {
        let mut check = ElementCheck::NONE;
        let zero = _mm256_setzero_pd();
        let gamma = [row(&GAMMA_ROWS[0]), row(&GAMMA_ROWS[1]), row(&GAMMA_ROWS[2]), row(&GAMMA_ROWS[3])];
        let mut ues = [[[zero; 2]; 3]; GROUP];
        let mut f = IDENTITY_LANES;
        let mut gu = [[[0.0; GROUP]; 3]; 4];
        let mut d = GroupData::new();
        for (gi, ((cg, pg), og)) in conn.chunks(GROUP).zip(pre.chunks(GROUP)).zip(out.chunks_mut(8 * GROUP)).enumerate()
        {
            group_deformation(cg, pg, u, &mut ues, &mut f);
            for (g, (p, ue)) in pg.iter().zip(&ues).enumerate() {
                for i in 0..3 {
                    let s = reduce4(
                        half_sum(&gamma[0], &ue[i]),
                        half_sum(&gamma[1], &ue[i]),
                        half_sum(&gamma[2], &ue[i]),
                        half_sum(&gamma[3], &ue[i]),
                    );
                    let mut v = [0.0; 4];
                    // SAFETY: 4 values into v.
                    unsafe { _mm256_storeu_pd(v.as_mut_ptr(), s) };
                    for al in 0..4 {
                        gu[al][i][g] = v[al];
                    }
                }
                d.set(g, p);
            }
            let (pb, t, jac) = group_stress(k, &mat, &f, &gu, &d);
            for (g, (p, o)) in pg.iter().zip(og.chunks_exact_mut(8)).enumerate() {
                let dh = [row(&p.dh[0]), row(&p.dh[1]), row(&p.dh[2])];
                let dr = [&dh[0], &dh[1], &dh[2]];
                let mut fe: [Row; 3] = [[zero; 2]; 3];
                for i in 0..3 {
                    let b = [_mm256_set1_pd(pb[i][0][g]), _mm256_set1_pd(pb[i][1][g]), _mm256_set1_pd(pb[i][2][g])];
                    let tb = [
                        _mm256_set1_pd(t[0][i][g]),
                        _mm256_set1_pd(t[1][i][g]),
                        _mm256_set1_pd(t[2][i][g]),
                        _mm256_set1_pd(t[3][i][g]),
                    ];
                    for h in 0..2 {
                        let t01 = _mm256_add_pd(_mm256_mul_pd(tb[0], gamma[0][h]), _mm256_mul_pd(tb[1], gamma[1][h]));
                        let t23 = _mm256_add_pd(_mm256_mul_pd(tb[2], gamma[2][h]), _mm256_mul_pd(tb[3], gamma[3][h]));
                        fe[i][h] = _mm256_add_pd(_mm256_add_pd(madd3(b, dr, h), t01), t23);
                    }
                }
                let finite = finite_and_scatter(&fe, o);
                check.note(first + GROUP * gi + g, jac[g], finite);
            }
        }
        check
    }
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
        forces_kernel(self, mat, conn, pre, first, u, out)
    }
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn forces_avx2<M: Material>(
        &self,
        mat: M,
        conn: &[[u32; 8]],
        pre: &[Hex8PsPre],
        first: usize,
        u: &[[f64; 3]],
        _nodal: &[f64],
        out: &mut [[f64; 3]],
    ) -> ElementCheck {
        // SAFETY: the caller runs this only on a CPU with AVX2.
        unsafe { avx2::forces_kernel(self, mat, conn, pre, first, u, out) }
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
        let strain = conn.iter().zip(pre).map(|(c, p)| element_energy(self, p, &mat, &super::gather8(c, u))).sum();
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
        let f = displacement_gradient(p, &rows(&super::gather8(c, u))) + Mat3::identity();
        (f.determinant(), von_mises(&f, &mat.pk1(&f)))
    }
}
