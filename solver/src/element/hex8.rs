//! Under-integrated hex8 with Total Lagrangian hourglass control (docs/algorithms.md §4).
//!
//! Gradient: the uniform (volume-averaged) gradient of Flanagan & Belytschko (1981),
//! ∂h_a/∂X := (1/V0) ∫ ∂h_a/∂X dV, with V0 the exact element volume. Both are integrated exactly
//! by 2×2×2 Gauss points at precomputation time (the integrand is at most quadratic in each
//! natural coordinate). For parallelepipeds this equals the centre-point derivative and
//! V0 = 8 det J0 of the spec; for distorted elements it keeps the patch test exact (the
//! centre-point derivative does not: `centre_point_gradient_fails_patch_test` shows it), since
//! Σ_e V0 ∂h_a/∂X sums to zero at interior nodes by the divergence theorem.
//!
//! Hourglass control (Flanagan–Belytschko perturbation form, constant in TL):
//! Γ = [ηζ, ξζ, ξη, ξηζ] (8×4, node natural coordinates ±1), γ = Γ − (∂h/∂X)(X0ᵀΓ),
//! f_HG = k γ γᵀ u (per direction), k = κ_HG (λ+2μ) V0 Σ_{a,i} (∂h_a/∂X_i)² / 8.
//! γ is rebuilt in the kernel from ∂h/∂X and X0ᵀΓ (3×4) to keep the per-element data compact.
//!
//! Critical length: L_e = 1 / sqrt(2 (1 + κ_HG) Σ_a |∂h_a/∂X|²), from the Flanagan–Belytschko
//! bound ω_max² ≤ 8 c² (1 + κ_HG) Σ_a |∂h_a/∂X|² with Δt_cr = 2/ω_max = L_e / c. For a cube of
//! edge h this gives h/√3 (1+κ)^(-1/2): the often-used V/A_max = h is NOT conservative for
//! nearly incompressible materials, where the volumetric "breathing" mode of the mesh has
//! ω² ≈ 12 c²/h² (see the test `courant_length_is_conservative`).

use super::{ElementCheck, Energies, Formulation, Kernel};
use crate::material::{von_mises, Elastic, Material};
use crate::math::Mat3;
use crate::mesh::HEX8_NATURAL;

/// The default hourglass stiffness κ_HG of hex8_ui element sets (`solver.hourglass_kappa`;
/// docs/algorithms.md §4: 0.05–0.1).
pub const DEFAULT_KAPPA_HG: f64 = 0.075;

/// Hourglass base vectors Γ_aα = [ηζ, ξζ, ξη, ξηζ] at the nodes.
pub const GAMMA: [[f64; 4]; 8] = {
    let mut g = [[0.0; 4]; 8];
    let mut a = 0;
    while a < 8 {
        let [x, y, z] = HEX8_NATURAL[a];
        g[a] = [y * z, x * z, x * y, x * y * z];
        a += 1;
    }
    g
};

/// Per-element precomputed data (TL: constant over the run). 38 f64 = 304 bytes.
/// Node-minor layout (`dh[j][a]`): each row is 8 values, one per node, so the kernel works on
/// whole rows (vector registers) instead of 3-vectors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hex8Pre {
    /// dh[j][a] = ∂h_a/∂X_j (uniform gradient).
    pub dh: [[f64; 8]; 3],
    /// X0ᵀΓ: row i (coordinate), column α (hourglass mode).
    pub xg: [[f64; 4]; 3],
    /// Reference volume V0.
    pub v0: f64,
    /// Hourglass stiffness k (0 with hourglass control off).
    pub k_hg: f64,
}

/// The hex8_ui kernel: uniform-gradient hex8 with hourglass control κ_HG (0: off).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hex8Ui {
    pub kappa_hg: f64,
}

/// Shape-function derivatives ∂h_a/∂ξ at natural point (ξ, η, ζ).
fn dh_dxi(p: [f64; 3]) -> [[f64; 3]; 8] {
    let mut d = [[0.0; 3]; 8];
    for (a, n) in HEX8_NATURAL.iter().enumerate() {
        let (sx, sy, sz) = (1.0 + n[0] * p[0], 1.0 + n[1] * p[1], 1.0 + n[2] * p[2]);
        d[a] = [n[0] * sy * sz / 8.0, sx * n[1] * sz / 8.0, sx * sy * n[2] / 8.0];
    }
    d
}

/// Reference Jacobian J0_ij = ∂X_i/∂ξ_j at a natural point.
fn jacobian(x: &[[f64; 3]; 8], d: &[[f64; 3]; 8]) -> Mat3 {
    let mut j = Mat3::zeros();
    for a in 0..8 {
        for i in 0..3 {
            for k in 0..3 {
                j[(i, k)] += x[a][i] * d[a][k];
            }
        }
    }
    j
}

/// Uniform gradient and exact volume of a hex (2×2×2 Gauss). Errors on a non-positive Jacobian at
/// a Gauss point or centre, naming the element.
pub fn uniform_gradient(x: &[[f64; 3]; 8]) -> std::result::Result<([[f64; 3]; 8], f64), (f64, bool)> {
    let g = 1.0 / 3f64.sqrt();
    let mut b = [[0.0; 3]; 8];
    let mut vol = 0.0;
    let mut min_det = f64::INFINITY;
    let mut all_negative = true;
    for &pz in &[-g, g] {
        for &py in &[-g, g] {
            for &px in &[-g, g] {
                let d = dh_dxi([px, py, pz]);
                let j = jacobian(x, &d);
                let det = j.determinant();
                min_det = min_det.min(det);
                all_negative &= det < 0.0;
                let Some(ji) = j.try_inverse() else { continue };
                vol += det;
                for a in 0..8 {
                    for i in 0..3 {
                        // ∂h/∂X_i = Σ_k ∂h/∂ξ_k (J0⁻¹)_ki
                        b[a][i] += det * (d[a][0] * ji[(0, i)] + d[a][1] * ji[(1, i)] + d[a][2] * ji[(2, i)]);
                    }
                }
            }
        }
    }
    if !(min_det > 0.0) {
        return Err((min_det, all_negative));
    }
    for ba in b.iter_mut() {
        for v in ba.iter_mut() {
            *v /= vol;
        }
    }
    Ok((b, vol))
}

/// Centre-point derivative ∂h/∂X(0) and V0 = 8 det J0 (the spec's literal form; used in tests).
pub fn centre_point_gradient(x: &[[f64; 3]; 8]) -> ([[f64; 3]; 8], f64) {
    let d = dh_dxi([0.0; 3]);
    let j = jacobian(x, &d);
    let ji = j.try_inverse().unwrap_or(Mat3::zeros());
    let mut b = [[0.0; 3]; 8];
    for a in 0..8 {
        for i in 0..3 {
            b[a][i] = d[a][0] * ji[(0, i)] + d[a][1] * ji[(1, i)] + d[a][2] * ji[(2, i)];
        }
    }
    (b, 8.0 * j.determinant())
}

impl Hex8Pre {
    /// Precompute one element from its reference node coordinates.
    pub fn new(x: &[[f64; 3]; 8], p_modulus: f64, kappa_hg: f64) -> std::result::Result<Self, (f64, bool)> {
        let (dhdx, v0) = uniform_gradient(x)?;
        let mut xg = [[0.0; 4]; 3];
        for a in 0..8 {
            for i in 0..3 {
                for al in 0..4 {
                    xg[i][al] += x[a][i] * GAMMA[a][al];
                }
            }
        }
        let sum_sq: f64 = dhdx.iter().flatten().map(|v| v * v).sum();
        let k_hg = kappa_hg * p_modulus * v0 * sum_sq / 8.0;
        let dh = std::array::from_fn(|j| std::array::from_fn(|a| dhdx[a][j]));
        Ok(Hex8Pre { dh, xg, v0, k_hg })
    }

    /// ∂h_a/∂X as one 3-vector per node.
    pub fn dhdx(&self) -> [[f64; 3]; 8] {
        std::array::from_fn(|a| [self.dh[0][a], self.dh[1][a], self.dh[2][a]])
    }

    /// γ_α (row α, one value per node a) = Γ_aα − Σ_i ∂h_a/∂X_i (X0ᵀΓ)_iα.
    #[inline(always)]
    pub fn gamma_rows(&self) -> [[f64; 8]; 4] {
        // plain loops: `std::array::from_fn` in the step was not always inlined
        let mut g = [[0.0; 8]; 4];
        for al in 0..4 {
            for a in 0..8 {
                g[al][a] = GAMMA_ROWS[al][a]
                    - (self.dh[0][a] * self.xg[0][al]
                        + self.dh[1][a] * self.xg[1][al]
                        + self.dh[2][a] * self.xg[2][al]);
            }
        }
        g
    }

    /// γ_aα, node-major (tests and diagnostics).
    pub fn gamma(&self) -> [[f64; 4]; 8] {
        let g = self.gamma_rows();
        std::array::from_fn(|a| std::array::from_fn(|al| g[al][a]))
    }

    fn sum_sq_gradient(&self) -> f64 {
        self.dh.iter().flatten().map(|v| v * v).sum()
    }
}

/// Γ transposed: row α holds Γ_aα for the 8 nodes.
const GAMMA_ROWS: [[f64; 8]; 4] = {
    let mut g = [[0.0; 8]; 4];
    let mut a = 0;
    while a < 8 {
        let mut al = 0;
        while al < 4 {
            g[al][a] = GAMMA[a][al];
            al += 1;
        }
        a += 1;
    }
    g
};

/// Σ_a x_a y_a over the 8 nodes, summed as a balanced tree (vectorises: the products are one
/// vector multiply, the tree a few shuffles; a left-to-right sum would serialise).
#[inline(always)]
pub(crate) fn dot8(x: &[f64; 8], y: &[f64; 8]) -> f64 {
    let mut p = [0.0; 8];
    for a in 0..8 {
        p[a] = x[a] * y[a];
    }
    ((p[0] + p[4]) + (p[2] + p[6])) + ((p[1] + p[5]) + (p[3] + p[7]))
}

/// Nodal displacements of one element as rows: ue[i][a] = u_i of node a.
#[inline(always)]
fn gather(conn: &[u32; 8], u: &[[f64; 3]]) -> [[f64; 8]; 3] {
    let mut ue = [[0.0; 8]; 3];
    for a in 0..8 {
        let v = u[conn[a] as usize];
        ue[0][a] = v[0];
        ue[1][a] = v[1];
        ue[2][a] = v[2];
    }
    ue
}

/// F = I + Σ_a u_a ⊗ ∂h_a/∂X.
#[inline(always)]
fn deformation_gradient(pre: &Hex8Pre, ue: &[[f64; 8]; 3]) -> Mat3 {
    let mut f = Mat3::identity();
    for i in 0..3 {
        for j in 0..3 {
            f[(i, j)] += dot8(&ue[i], &pre.dh[j]);
        }
    }
    f
}

/// q_αi = Σ_b γ_bα u_bi: the hourglass mode amplitudes.
#[inline(always)]
fn hourglass_amplitudes(g: &[[f64; 8]; 4], ue: &[[f64; 8]; 3]) -> [[f64; 3]; 4] {
    let mut q = [[0.0; 3]; 4];
    for al in 0..4 {
        for i in 0..3 {
            q[al][i] = dot8(&g[al], &ue[i]);
        }
    }
    q
}

/// The force kernel for a range of elements, inlined into the block layer's non-inlined
/// per-chunk functions (one portable, one with wide vectors: [`super::chunk_forces`]).
#[inline(always)]
fn forces_kernel<M: Material>(
    mat: M,
    conn: &[[u32; 8]],
    pre: &[Hex8Pre],
    first: usize,
    u: &[[f64; 3]],
    out: &mut [[f64; 3]],
) -> ElementCheck {
    let mut check = ElementCheck::NONE;
    for (e, (c, p)) in conn.iter().zip(pre).enumerate() {
        let ue = gather(c, u);
        let f = deformation_gradient(p, &ue);
        let (pk, j) = mat.pk1_and_j(&f);
        // fe[i][a] = V0 Σ_j P_ij ∂h_a/∂X_j: three row operations per direction.
        let pv = pk * p.v0;
        let mut fe = [[0.0; 8]; 3];
        for i in 0..3 {
            for a in 0..8 {
                fe[i][a] = pv[(i, 0)] * p.dh[0][a] + pv[(i, 1)] * p.dh[1][a] + pv[(i, 2)] * p.dh[2][a];
            }
        }
        if p.k_hg != 0.0 {
            // f_HG = k γ γᵀ u: amplitudes q_α = γ_αᵀ u, then f_a += k Σ_α γ_aα q_α.
            let g = p.gamma_rows();
            let q = hourglass_amplitudes(&g, &ue);
            for i in 0..3 {
                let (q0, q1, q2, q3) = (p.k_hg * q[0][i], p.k_hg * q[1][i], p.k_hg * q[2][i], p.k_hg * q[3][i]);
                for a in 0..8 {
                    fe[i][a] += q0 * g[0][a] + q1 * g[1][a] + q2 * g[2][a] + q3 * g[3][a];
                }
            }
        }
        let mut sum = 0.0;
        let o = &mut out[8 * e..8 * e + 8];
        for a in 0..8 {
            o[a] = [fe[0][a], fe[1][a], fe[2][a]];
            sum += fe[0][a] + fe[1][a] + fe[2][a];
        }
        // One finiteness test per element: a NaN or infinity anywhere makes the sum non-finite.
        let finite = sum.is_finite();
        check.note(first + e, j, finite);
    }
    check
}

impl Kernel for Hex8Ui {
    type Conn = [u32; 8];
    fn cells(conn: &[Self::Conn]) -> super::Cells<'_> {
        super::Cells::Hex8Centre(conn)
    }
    type Pre = Hex8Pre;
    const NODES: usize = 8;
    const QUANTITY: &'static str = "reference Jacobian (min det J)";
    const MIRROR_FIX: &'static str = super::HEX8_MIRROR_FIX;
    const CURRENT_BOUND: bool = true;

    fn formulation(&self) -> Formulation {
        Formulation::Hex8Ui
    }
    fn precompute(&self, x: &[[f64; 3]], elastic: &Elastic) -> std::result::Result<Hex8Pre, (f64, bool)> {
        let x: &[[f64; 3]; 8] = x.try_into().expect("8 nodes");
        Hex8Pre::new(x, elastic.p_modulus(), self.kappa_hg)
    }
    fn volume(pre: &Hex8Pre) -> f64 {
        pre.v0
    }
    #[inline(always)]
    fn forces<M: Material>(
        &self,
        mat: M,
        conn: &[[u32; 8]],
        pre: &[Hex8Pre],
        first: usize,
        u: &[[f64; 3]],
        _nodal: &[f64],
        out: &mut [[f64; 3]],
    ) -> ElementCheck {
        forces_kernel(mat, conn, pre, first, u, out)
    }

    /// Strain energy Σ V0 Ψ(F) + hourglass energy Σ ½ k Σ_α |q_α|².
    fn energies<M: Material>(
        &self,
        mat: M,
        _elastic: &Elastic,
        conn: &[[u32; 8]],
        pre: &[Hex8Pre],
        u: &[[f64; 3]],
        _nodal: &[f64],
    ) -> Energies {
        let mut en = Energies::default();
        for (c, p) in conn.iter().zip(pre) {
            let ue = gather(c, u);
            let f = deformation_gradient(p, &ue);
            en.strain += p.v0 * mat.energy(&f);
            if p.k_hg != 0.0 {
                let q = hourglass_amplitudes(&p.gamma_rows(), &ue);
                en.hourglass += 0.5 * p.k_hg * q.iter().flatten().map(|v| v * v).sum::<f64>();
            }
        }
        en.strain += en.hourglass;
        en
    }

    /// Characteristic length (module docs): L_e = 1/sqrt(2(1+κ) Σ|∂h/∂X|²).
    fn critical_length(&self, pre: &Hex8Pre, _elastic: &Elastic) -> f64 {
        1.0 / (2.0 * (1.0 + self.kappa_hg) * pre.sum_sq_gradient()).sqrt()
    }

    /// Reference-configuration eigenvalue bound of each element, as the coefficient k_e with
    /// λ_max(M_e⁻¹K_e) ≤ k_e / ρ_e for a lumped mass ρ_e V0/8 per node: the Flanagan–Belytschko
    /// bound of the module docs, ω_e² ≤ 4 c_e²/L_e² with c_e² = (λ+2μ)/ρ_e, so
    /// k_e = 4 (λ+2μ) / L_e².
    fn eigenvalue_bound(&self, pre: &Hex8Pre, elastic: &Elastic) -> f64 {
        let l = self.critical_length(pre, elastic);
        4.0 * elastic.p_modulus() / (l * l)
    }

    /// The same coefficient in the configuration `u`, from the element's tangent stiffness
    /// there (see `current_bound_kernel`): grows where elements are compressed or stiffen.
    fn current_bounds<M: Material>(&self, mat: M, conn: &[[u32; 8]], pre: &[Hex8Pre], u: &[[f64; 3]], out: &mut [f64]) {
        current_bound_kernel(mat, conn, pre, u, out)
    }

    fn element_field<M: Material>(&self, mat: M, c: &[u32; 8], p: &Hex8Pre, u: &[[f64; 3]]) -> (f64, f64) {
        let f = deformation_gradient(p, &gather(c, u));
        (f.determinant(), von_mises(&f, &mat.pk1(&f)))
    }

    fn hourglass_kappa(&self) -> Option<f64> {
        Some(self.kappa_hg)
    }

    /// The energy Σ ½ k(κ) Σ_α |q_α|² the hourglass modes of `u` would store under hourglass
    /// control κ (k(κ) = κ (λ+2μ) V0 Σ|∂h/∂X|² / 8, as in [`Hex8Pre::new`]), whatever the block's
    /// own κ_HG.
    fn hourglass_energy_at(
        &self,
        elastic: &Elastic,
        conn: &[[u32; 8]],
        pre: &[Hex8Pre],
        u: &[[f64; 3]],
        kappa: f64,
    ) -> f64 {
        let m = elastic.p_modulus();
        conn.iter()
            .zip(pre)
            .map(|(c, p)| {
                let q = hourglass_amplitudes(&p.gamma_rows(), &gather(c, u));
                let k = kappa * m * p.v0 * p.sum_sq_gradient() / 8.0;
                0.5 * k * q.iter().flatten().map(|v| v * v).sum::<f64>()
            })
            .sum()
    }
}

// Dynamic-relaxation support: the current-configuration element eigenvalue bound (nothing here
// is used by TLED).

/// Bound on λ_max of one element's tangent stiffness at displacement `ue`, divided by V0/8 (so
/// that with the lumped mass ρ_e V0/8 per node, λ_max(M_e⁻¹K_e) ≤ k_e/ρ_e).
///
/// K_e = K_1pt + K_HG. The one-point part is V0 Lᵀ A L with A = ∂P/∂F (9×9, the first
/// elasticity tensor, geometric stiffness included) and L: u_e ↦ G, G_iJ = Σ_a u_ai ∂h_a/∂X_J.
/// L Lᵀ = I₃ ⊗ W with W = Σ_a ∂h_a/∂X ⊗ ∂h_a/∂X (3×3), so the non-zero eigenvalues of LᵀAL are
/// those of A(I₃ ⊗ W) (XY and YX share them). In the eigenframe of W = Q Λ Qᵀ that matrix is
/// similar (T = Q ⊗ Q) to A'(I₃ ⊗ Λ), A' = A with all four indices rotated by Q, and
/// Gerschgorin's theorem bounds its eigenvalues by the largest absolute row sum of A'(I₃⊗Λ) or
/// of (I₃⊗Λ)A' (the transpose, same spectrum): the smaller of the two is kept. The rotation makes
/// the bound independent of the element's orientation (Gerschgorin is not rotation invariant),
/// and it is tight for isotropic A (the volumetric row gives (λ+2μ)Λ_1 + λ(Λ_2 + Λ_3)).
/// K_HG = k (γγᵀ ⊗ I₃) is constant (TL), λ_max = k λ_max(γᵀγ) ≤ k × (largest row sum of the 4×4
/// Gram matrix γᵀγ). By Weyl's inequality λ_max(K_e) ≤ λ_max(K_1pt) + λ_max(K_HG).
/// A is the material's [`Material::tangent`] (closed form for neo-Hookean; central differences,
/// error ~1e-10 relative, for the others).
#[inline(never)]
fn current_bound_kernel<M: Material>(mat: M, conn: &[[u32; 8]], pre: &[Hex8Pre], u: &[[f64; 3]], out: &mut [f64]) {
    for ((c, p), k) in conn.iter().zip(pre).zip(out.iter_mut()) {
        let f = deformation_gradient(p, &gather(c, u));
        let a = mat.tangent(&f);
        let mut w = Mat3::zeros();
        for b in &p.dhdx() {
            for j in 0..3 {
                for l in 0..3 {
                    w[(j, l)] += b[j] * b[l];
                }
            }
        }
        let eig = nalgebra::SymmetricEigen::new(w);
        let (q, lam) = (eig.eigenvectors, eig.eigenvalues);
        // T = Q ⊗ Q: T_{(i'J'),(iJ)} = Q_{i'i} Q_{J'J}; A' = Tᵀ A T
        let lam_1pt = super::point_bound(&a, &super::kron(&q), &[lam[0], lam[1], lam[2]]);
        let mut lam_hg = 0.0;
        if p.k_hg != 0.0 {
            let g = p.gamma();
            for al in 0..4 {
                let row: f64 = (0..4).map(|be| (0..8).map(|a| g[a][al] * g[a][be]).sum::<f64>().abs()).sum();
                lam_hg = f64::max(lam_hg, row);
            }
        }
        // 1e-6 over the finite-difference error of a differenced A.
        *k = 8.0 * (lam_1pt + p.k_hg * lam_hg / p.v0) * (1.0 + 1e-6);
    }
}
