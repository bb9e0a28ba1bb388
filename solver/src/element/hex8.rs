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
        let xg = x0_gamma(x);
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
        gamma_rows(&self.dh, &self.xg)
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

/// X0ᵀΓ: row i (coordinate), column α (hourglass mode).
pub(crate) fn x0_gamma(x: &[[f64; 3]; 8]) -> [[f64; 4]; 3] {
    let mut xg = [[0.0; 4]; 3];
    for a in 0..8 {
        for i in 0..3 {
            for al in 0..4 {
                xg[i][al] += x[a][i] * GAMMA[a][al];
            }
        }
    }
    xg
}

/// γ_α (row α, one value per node a) = Γ_aα − Σ_i ∂h_a/∂X_i (X0ᵀΓ)_iα, from the uniform
/// gradient's rows `dh` and X0ᵀΓ (`xg`).
#[inline(always)]
pub(crate) fn gamma_rows(dh: &[[f64; 8]; 3], xg: &[[f64; 4]; 3]) -> [[f64; 8]; 4] {
    // plain loops: `std::array::from_fn` in the step was not always inlined
    let mut g = [[0.0; 8]; 4];
    for al in 0..4 {
        for a in 0..8 {
            g[al][a] = GAMMA_ROWS[al][a] - (dh[0][a] * xg[0][al] + dh[1][a] * xg[1][al] + dh[2][a] * xg[2][al]);
        }
    }
    g
}

/// Γ transposed: row α holds Γ_aα for the 8 nodes.
pub(crate) const GAMMA_ROWS: [[f64; 8]; 4] = {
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

/// The largest absolute row sum of the 4×4 Gram matrix γᵀγ of the hourglass vectors `g` (rows
/// γ_α): Gerschgorin's bound on λ_max(γᵀγ), the hourglass part of hex8_ui's and hex8_ps's
/// eigenvalue bounds.
pub(crate) fn gram_row_sum_max(g: &[[f64; 8]; 4]) -> f64 {
    (0..4)
        .map(|al| (0..4).map(|be| (0..8).map(|a| g[al][a] * g[be][a]).sum::<f64>().abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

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

/// Element data holding the uniform gradient as rows `dh[j][a]` (the AVX2 group code shared by
/// hex8_ui and hex8_ps).
pub(crate) trait DhRows {
    fn dh_rows(&self) -> &[[f64; 8]; 3];
}

impl DhRows for Hex8Pre {
    #[inline(always)]
    fn dh_rows(&self) -> &[[f64; 8]; 3] {
        &self.dh
    }
}

/// Elements per group of the AVX2 kernel's stress: one element per lane ([`crate::math::Lanes`]).
#[cfg(target_arch = "x86_64")]
const GROUP: usize = 8;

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

/// The force kernel in explicit AVX2 code, for [`Kernel::forces_avx2`]. A row of 8 node values
/// is two 4-wide vectors (nodes 0–3, 4–7); the sums over the nodes (the 9 entries of F, the 12
/// hourglass amplitudes) are reduced four at a time by shuffles; u is gathered and the forces
/// written out by 4×4 transposes. The elements go in groups of [`GROUP`]: F of each, then the
/// stress of the group with the elements as lanes (one element at a time, the J^(−2/3) chain of
/// dependent multiplies was 30 % of the kernel's samples), then each element's forces. Left to
/// the compiler, the one-element-at-a-time kernel stayed in scalar and 2-wide code (no 256-bit
/// register in its AVX2 build). Every operation is [`forces_kernel`]'s, in the same order,
/// without fused multiply-add, so the two give the same forces and J bit for bit, wherever an
/// element falls in a group (tests `kernels::kernels_are_bit_identical_on_1_and_2_threads_and_both_builds`
/// and `kernels::grouped_forces_do_not_depend_on_the_place_in_a_group`).
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2 {
    use super::{DhRows, Hex8Pre, GAMMA_ROWS, GROUP};
    use crate::element::ElementCheck;
    use crate::material::Material;
    use crate::math::{cofactor_lanes, det_lanes, lane, Mat3Lanes, IDENTITY_LANES};
    use std::arch::x86_64::*;

    /// A row of 8 node values: nodes 0–3 and 4–7.
    pub(crate) type Row = [__m256d; 2];

    #[target_feature(enable = "avx2")]
    #[inline]
    pub(crate) fn row(r: &[f64; 8]) -> Row {
        // SAFETY: both loads read inside the 8 values of `r`.
        unsafe { [_mm256_loadu_pd(r.as_ptr()), _mm256_loadu_pd(r.as_ptr().add(4))] }
    }

    /// The products x_a y_a of two rows, nodes a and a + 4 added: dot8's first level.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(crate) fn half_sum(x: &Row, y: &Row) -> __m256d {
        _mm256_add_pd(_mm256_mul_pd(x[0], y[0]), _mm256_mul_pd(x[1], y[1]))
    }

    /// [Σa, Σb, Σc, Σd] from four half sums s, each as dot8's tree: (s0 + s2) + (s1 + s3).
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(crate) fn reduce4(a: __m256d, b: __m256d, c: __m256d, d: __m256d) -> __m256d {
        // [a0 + a2, a1 + a3, b0 + b2, b1 + b3], and the same for c, d
        let ab = _mm256_add_pd(_mm256_permute2f128_pd::<0x20>(a, b), _mm256_permute2f128_pd::<0x31>(a, b));
        let cd = _mm256_add_pd(_mm256_permute2f128_pd::<0x20>(c, d), _mm256_permute2f128_pd::<0x31>(c, d));
        // [Σa, Σc, Σb, Σd] → [Σa, Σb, Σc, Σd]
        _mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_hadd_pd(ab, cd))
    }

    /// One node's u as [x, y, z, 0] (the fourth value is not read).
    #[target_feature(enable = "avx2")]
    #[inline]
    fn node(v: &[f64; 3]) -> __m256d {
        // SAFETY: the mask reads only the 3 values of `v`.
        unsafe { _mm256_maskload_pd(v.as_ptr(), _mm256_setr_epi64x(-1, -1, -1, 0)) }
    }

    /// Rows u_x, u_y, u_z of the element's 8 nodes.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn gather(c: &[u32; 8], u: &[[f64; 3]]) -> [Row; 3] {
        let mut r = [[_mm256_setzero_pd(); 2]; 3];
        for h in 0..2 {
            let n: [__m256d; 4] = std::array::from_fn(|k| node(&u[c[4 * h + k] as usize]));
            // [x0 x1 z0 z1], [y0 y1 · ·], [x2 x3 z2 z3], [y2 y3 · ·]
            let (a, b) = (_mm256_unpacklo_pd(n[0], n[1]), _mm256_unpackhi_pd(n[0], n[1]));
            let (c, d) = (_mm256_unpacklo_pd(n[2], n[3]), _mm256_unpackhi_pd(n[2], n[3]));
            r[0][h] = _mm256_permute2f128_pd::<0x20>(a, c);
            r[1][h] = _mm256_permute2f128_pd::<0x20>(b, d);
            r[2][h] = _mm256_permute2f128_pd::<0x31>(a, c);
        }
        r
    }

    /// Write rows f_x, f_y, f_z of 8 nodes as the nodes' 3-vectors.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn scatter(fe: &[Row; 3], out: &mut [[f64; 3]; 8]) {
        for h in 0..2 {
            let (x, y, z) = (fe[0][h], fe[1][h], fe[2][h]);
            let t0 = _mm256_unpacklo_pd(x, y); // [x0 y0 x2 y2]
            let t1 = _mm256_unpackhi_pd(x, y); // [x1 y1 x3 y3]
            let w = _mm256_unpacklo_pd(z, t1); // [z0 x1 z2 x3]
            let v = _mm256_unpackhi_pd(t1, z); // [y1 z1 y3 z3]
            let p = out[4 * h..4 * h + 4].as_mut_ptr() as *mut f64;
            // SAFETY: the three stores write the 12 values of the 4 nodes' 3-vectors.
            unsafe {
                _mm256_storeu_pd(p, _mm256_permute2f128_pd::<0x20>(t0, w));
                _mm256_storeu_pd(p.add(4), _mm256_permute2f128_pd::<0x30>(v, t0));
                _mm256_storeu_pd(p.add(8), _mm256_permute2f128_pd::<0x31>(w, v));
            }
        }
    }

    #[target_feature(enable = "avx2")]
    #[inline]
    pub(crate) fn madd3(b: [__m256d; 3], r: [&Row; 3], h: usize) -> __m256d {
        _mm256_add_pd(
            _mm256_add_pd(_mm256_mul_pd(b[0], r[0][h]), _mm256_mul_pd(b[1], r[1][h])),
            _mm256_mul_pd(b[2], r[2][h]),
        )
    }

    /// The rows of u of each element of a group (`ues`) and F of each as a lane of `f` (lanes
    /// past the range: F = I): F_ij = δ_ij + Σ_a u_ai ∂h_a/∂X_j, each sum as dot8's tree. Written
    /// in place: returned by value, the 2 KB of lanes were copied (memcpy) for every group.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(crate) fn group_deformation<P: DhRows>(
        cg: &[[u32; 8]],
        pg: &[P],
        u: &[[f64; 3]],
        ues: &mut [[Row; 3]; GROUP],
        f: &mut Mat3Lanes,
    ) {
        let zero = _mm256_setzero_pd();
        for (l, (c, p)) in cg.iter().zip(pg).enumerate() {
            let ue = gather(c, u);
            let dh = p.dh_rows();
            let dh = [row(&dh[0]), row(&dh[1]), row(&dh[2])];
            let mut d = [0.0; 12];
            let r = [
                reduce4(
                    half_sum(&ue[0], &dh[0]),
                    half_sum(&ue[0], &dh[1]),
                    half_sum(&ue[0], &dh[2]),
                    half_sum(&ue[1], &dh[0]),
                ),
                reduce4(
                    half_sum(&ue[1], &dh[1]),
                    half_sum(&ue[1], &dh[2]),
                    half_sum(&ue[2], &dh[0]),
                    half_sum(&ue[2], &dh[1]),
                ),
                reduce4(half_sum(&ue[2], &dh[2]), zero, zero, zero),
            ];
            for (q, v) in r.iter().enumerate() {
                // SAFETY: 4 values into d[4q..4q + 4].
                unsafe { _mm256_storeu_pd(d[4 * q..].as_mut_ptr(), *v) };
            }
            for i in 0..3 {
                for j in 0..3 {
                    f[i][j][l] = IDENTITY_LANES[i][j][l] + d[3 * i + j];
                }
            }
            ues[l] = ue;
        }
        for l in cg.len()..GROUP {
            for i in 0..3 {
                for j in 0..3 {
                    f[i][j][l] = IDENTITY_LANES[i][j][l];
                }
            }
        }
    }

    /// Whether every force of an element is finite (a NaN or infinity anywhere makes a lane of
    /// the sum non-finite, and v − v is then NaN), then the forces written out.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(crate) fn finite_and_scatter(fe: &[Row; 3], out: &mut [[f64; 3]]) -> bool {
        let v = _mm256_add_pd(
            _mm256_add_pd(_mm256_add_pd(fe[0][0], fe[0][1]), _mm256_add_pd(fe[1][0], fe[1][1])),
            _mm256_add_pd(fe[2][0], fe[2][1]),
        );
        let z = _mm256_sub_pd(v, v);
        scatter(fe, out.try_into().expect("8 nodes"));
        _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_EQ_OQ>(z, _mm256_setzero_pd())) == 0xF
    }

    #[target_feature(enable = "avx2")]
    pub(super) fn forces_kernel<M: Material>(
        mat: M,
        conn: &[[u32; 8]],
        pre: &[Hex8Pre],
        first: usize,
        u: &[[f64; 3]],
        out: &mut [[f64; 3]],
    ) -> ElementCheck {
        let mut check = ElementCheck::NONE;
        let zero = _mm256_setzero_pd();
        let mut ues = [[[zero; 2]; 3]; GROUP];
        let mut f = IDENTITY_LANES;
        for (k, ((cg, pg), og)) in conn.chunks(GROUP).zip(pre.chunks(GROUP)).zip(out.chunks_mut(8 * GROUP)).enumerate()
        {
            group_deformation(cg, pg, u, &mut ues, &mut f);
            // The stress of the group, one element per lane.
            let cof = cofactor_lanes(&f);
            let js = det_lanes(&f, &cof);
            let pks = mat.pk1_lanes(&f, &cof, &js);
            for (l, (p, o)) in pg.iter().zip(og.chunks_exact_mut(8)).enumerate() {
                let ue = ues[l];
                let dh = [row(&p.dh[0]), row(&p.dh[1]), row(&p.dh[2])];
                let pk = lane(&pks, l);
                let pv = pk * p.v0;
                let dr = [&dh[0], &dh[1], &dh[2]];
                let mut fe = [[zero; 2]; 3];
                for i in 0..3 {
                    let b = [_mm256_set1_pd(pv[(i, 0)]), _mm256_set1_pd(pv[(i, 1)]), _mm256_set1_pd(pv[(i, 2)])];
                    fe[i] = [madd3(b, dr, 0), madd3(b, dr, 1)];
                }
                if p.k_hg != 0.0 {
                    let mut g = [[zero; 2]; 4];
                    for al in 0..4 {
                        let gr = row(&GAMMA_ROWS[al]);
                        let b = [_mm256_set1_pd(p.xg[0][al]), _mm256_set1_pd(p.xg[1][al]), _mm256_set1_pd(p.xg[2][al])];
                        g[al] = [_mm256_sub_pd(gr[0], madd3(b, dr, 0)), _mm256_sub_pd(gr[1], madd3(b, dr, 1))];
                    }
                    let kh = _mm256_set1_pd(p.k_hg);
                    for i in 0..3 {
                        let q = _mm256_mul_pd(
                            kh,
                            reduce4(
                                half_sum(&g[0], &ue[i]),
                                half_sum(&g[1], &ue[i]),
                                half_sum(&g[2], &ue[i]),
                                half_sum(&g[3], &ue[i]),
                            ),
                        );
                        let qs = [
                            _mm256_permute4x64_pd::<0x00>(q),
                            _mm256_permute4x64_pd::<0x55>(q),
                            _mm256_permute4x64_pd::<0xAA>(q),
                            _mm256_permute4x64_pd::<0xFF>(q),
                        ];
                        for h in 0..2 {
                            let s = _mm256_add_pd(
                                _mm256_add_pd(
                                    _mm256_add_pd(_mm256_mul_pd(qs[0], g[0][h]), _mm256_mul_pd(qs[1], g[1][h])),
                                    _mm256_mul_pd(qs[2], g[2][h]),
                                ),
                                _mm256_mul_pd(qs[3], g[3][h]),
                            );
                            fe[i][h] = _mm256_add_pd(fe[i][h], s);
                        }
                    }
                }
                let finite = finite_and_scatter(&fe, o);
                check.note(first + k * GROUP + l, js[l], finite);
            }
        }
        check
    }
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
    const BOUND_CONSTANTS: usize = BOUND_CONSTANTS;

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
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn forces_avx2<M: Material>(
        &self,
        mat: M,
        conn: &[[u32; 8]],
        pre: &[Hex8Pre],
        first: usize,
        u: &[[f64; 3]],
        _nodal: &[f64],
        out: &mut [[f64; 3]],
    ) -> ElementCheck {
        // SAFETY: the caller runs this only on a CPU with AVX2.
        unsafe { avx2::forces_kernel(mat, conn, pre, first, u, out) }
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

    /// The reference-configuration part of one element's current bound into `out` (13 values):
    /// the eigenvectors Q (column-major) and eigenvalues Λ of W = Σ_a ∂h_a/∂X ⊗ ∂h_a/∂X, and
    /// k_HG λ_max(γᵀγ)/V0 with λ_max(γᵀγ) bounded by the largest row sum of the Gram matrix.
    fn bound_constants(&self, p: &Hex8Pre, out: &mut [f64]) {
        let (q, lam) = super::gradient_eigenbasis(&p.dhdx());
        out[..9].copy_from_slice(q.as_slice());
        out[9..12].copy_from_slice(&lam);
        let lam_hg = if p.k_hg != 0.0 { gram_row_sum_max(&p.gamma_rows()) } else { 0.0 };
        out[12] = p.k_hg * lam_hg / p.v0;
    }

    /// The same coefficient in the configuration `u` (it grows where elements are compressed or
    /// stiffen): a bound on λ_max of each element's tangent stiffness there, divided by V0/8 (so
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
    ///
    /// Q and Λ depend on the reference geometry only, and so does the hourglass term: they are
    /// computed once per element (`bound_constants`, [`BOUND_CONSTANTS`] values: Q column-major, Λ,
    /// k_HG λ_max(γᵀγ)/V0), and each re-check evaluates only the tangent at F and the rotated row sums.
    #[inline(never)]
    fn current_bounds<M: Material>(
        &self,
        mat: M,
        conn: &[[u32; 8]],
        pre: &[Hex8Pre],
        constants: &[f64],
        u: &[[f64; 3]],
        out: &mut [f64],
    ) {
        for (((c, p), k), bc) in conn.iter().zip(pre).zip(out.iter_mut()).zip(constants.chunks_exact(BOUND_CONSTANTS)) {
            let f = deformation_gradient(p, &gather(c, u));
            let a = mat.tangent(&f);
            let q = Mat3::from_column_slice(&bc[..9]);
            // T = Q ⊗ Q: T_{(i'J'),(iJ)} = Q_{i'i} Q_{J'J}; A' = Tᵀ A T
            let lam_1pt = super::point_bound(&a, &super::kron(&q), &[bc[9], bc[10], bc[11]]);
            // 1e-6 over the finite-difference error of a differenced A.
            *k = 8.0 * (lam_1pt + bc[12]) * (1.0 + 1e-6);
        }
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

/// Values per element of hex8_ui's `bound_constants`, the constant part of its current eigenvalue
/// bound (DR's re-check; TLED's current stable step, `integrator::tled::current_critical_dt`).
const BOUND_CONSTANTS: usize = 13;
