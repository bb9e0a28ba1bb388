//! How much an element's eigenvalue bound has grown in the deformed state, for the formulations
//! without a current-configuration bound of their own (hex8_full, the tets): DR's re-check
//! multiplies the reference bound k_e(0) by this growth.
//!
//! The stiffness of a Total Lagrangian element is Σ_p w_p B_pᵀ A(F_p) B_p over its integration
//! points p, with A = ∂P/∂F the first elasticity tensor and B_p the reference gradients
//! b_a = ∂h_a/∂X. In the basis where W_p = Σ_a b_a b_aᵀ = Q Λ Qᵀ is diagonal, the largest
//! eigenvalue of one point's term is at most the smaller of the largest row sums of
//! |A'(I⊗Λ)| and |(I⊗Λ)A'| (A' = A rotated by Q ⊗ Q, the hex8_ui bound). The growth of the
//! element is the largest ratio over its points of that quantity at F_p to the same at F = I:
//! exactly 1 in the reference state (no element is raised before it deforms), and it follows
//! both the material stiffening and the geometric one (a cube compressed to half its height
//! has its axial gradients doubled in the spatial frame: 2.6× for ν = 0.499). The points are the
//! 2×2×2 Gauss points for hexes, the centroid for tets. A ratio, not a bound of its own: it
//! assumes the reference bound's split (mean dilatation, nodal averaging) keeps its share of the
//! pointwise one, and the 10 % headroom of the re-check and the growth watchdog stand behind it.

use crate::element::hex8_full::DXI;
use crate::element::{Cells, MaterialLaw};
use crate::material::Material;
use crate::math::Mat3;
use rayon::prelude::*;

/// Elements per parallel task.
const CHUNK: usize = 256;
/// Finite-difference step of the tangent.
const H: f64 = 1e-6;

/// ∂h_a/∂ξ_k of the linear tet (constant).
const TET_DXI: [[f64; 3]; 4] = [[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// A = ∂P/∂F at F (a[r][s], r = 3i + J, s = 3j + L), central differences, symmetrised.
fn tangent<M: Material>(mat: &M, f: &Mat3) -> [[f64; 9]; 9] {
    let mut a = [[0.0; 9]; 9];
    for s in 0..9 {
        let (mut fp, mut fm) = (*f, *f);
        fp[(s / 3, s % 3)] += H;
        fm[(s / 3, s % 3)] -= H;
        let dp = (mat.pk1(&fp) - mat.pk1(&fm)) / (2.0 * H);
        for r in 0..9 {
            a[r][s] = dp[(r / 3, r % 3)];
        }
    }
    for r in 0..9 {
        for s in r + 1..9 {
            let m = 0.5 * (a[r][s] + a[s][r]);
            a[r][s] = m;
            a[s][r] = m;
        }
    }
    a
}

/// The row-sum bound of one point's stiffness (module docs), for the tangent `a` and the
/// rotation `t` = Q ⊗ Q and eigenvalues `lam` of W.
fn point_bound(a: &[[f64; 9]; 9], t: &[[f64; 9]; 9], lam: &[f64; 3]) -> f64 {
    let mut at = [[0.0; 9]; 9];
    for r in 0..9 {
        for c in 0..9 {
            at[r][c] = (0..9).map(|k| a[r][k] * t[k][c]).sum();
        }
    }
    let (mut rows_aw, mut rows_wa) = (0.0f64, 0.0f64);
    for r in 0..9 {
        let (mut sum_aw, mut sum_wa) = (0.0, 0.0);
        for c in 0..9 {
            let a1: f64 = (0..9).map(|k| t[k][r] * at[k][c]).sum();
            sum_aw += (a1 * lam[c % 3]).abs();
            sum_wa += (lam[r % 3] * a1).abs();
        }
        rows_aw = rows_aw.max(sum_aw);
        rows_wa = rows_wa.max(sum_wa);
    }
    rows_aw.min(rows_wa)
}

/// U = √(FᵀF) of the polar decomposition F = RU (F itself when det F ≤ 0).
fn stretch_of(f: &Mat3) -> Mat3 {
    if !(f.determinant() > 0.0) {
        return *f;
    }
    let eig = nalgebra::SymmetricEigen::new(f.transpose() * f);
    let q = eig.eigenvectors;
    let d = Mat3::from_diagonal(&eig.eigenvalues.map(|l| l.max(0.0).sqrt()));
    q * d * q.transpose()
}

/// Growth of one element over its points: `dxi` the natural derivatives per point.
fn element_growth<M: Material, const N: usize>(
    mat: &M,
    a_ref: &[[f64; 9]; 9],
    x: &[[f64; 3]; N],
    u: &[[f64; 3]; N],
    dxi: &[[[f64; 3]; N]],
) -> f64 {
    let mut growth = 0.0f64;
    for d in dxi {
        let j0 = Mat3::from_fn(|i, k| (0..N).map(|a| x[a][i] * d[a][k]).sum());
        let Some(ji) = j0.try_inverse() else { return f64::NAN };
        // b_a = J0⁻ᵀ ∂h_a/∂ξ
        let b: [[f64; 3]; N] =
            std::array::from_fn(|a| std::array::from_fn(|j| (0..3).map(|k| d[a][k] * ji[(k, j)]).sum()));
        let mut f = Mat3::identity();
        let mut w = Mat3::zeros();
        for a in 0..N {
            for i in 0..3 {
                for j in 0..3 {
                    f[(i, j)] += u[a][i] * b[a][j];
                    w[(i, j)] += b[a][i] * b[a][j];
                }
            }
        }
        let eig = nalgebra::SymmetricEigen::new(w);
        let (q, lam) = (eig.eigenvectors, [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]]);
        let t: [[f64; 9]; 9] = std::array::from_fn(|r| std::array::from_fn(|c| q[(r / 3, c / 3)] * q[(r % 3, c % 3)]));
        let den = point_bound(a_ref, &t, &lam);
        // A(RU) = (R ⊗ I) A(U) (R ⊗ I)ᵀ has the eigenvalues of A(U): evaluate at the stretch
        // U = √(FᵀF), so a rigid rotation does not move the row sums.
        let num = point_bound(&tangent(mat, &stretch_of(&f)), &t, &lam);
        let g = num / den;
        if !(g <= growth) {
            growth = g;
        }
    }
    growth
}

fn growth_kernel<M: Material>(mat: M, nodes: &[[f64; 3]], u: &[[f64; 3]], cells: Cells, out: &mut [f64]) {
    let a_ref = tangent(&mat, &Mat3::identity());
    let run = |ci: usize, o: &mut [f64]| {
        let first = ci * CHUNK;
        for (k, g) in o.iter_mut().enumerate() {
            *g = match cells {
                Cells::Hex8(c) => {
                    let c = &c[first + k];
                    element_growth(&mat, &a_ref, &c.map(|n| nodes[n as usize]), &c.map(|n| u[n as usize]), &DXI)
                }
                Cells::Tet4(c) => {
                    let c = &c[first + k];
                    element_growth(&mat, &a_ref, &c.map(|n| nodes[n as usize]), &c.map(|n| u[n as usize]), &[TET_DXI])
                }
            };
        }
    };
    if out.len() <= CHUNK || rayon::current_num_threads() == 1 {
        out.chunks_mut(CHUNK).enumerate().for_each(|(ci, o)| run(ci, o));
    } else {
        out.par_chunks_mut(CHUNK).enumerate().for_each(|(ci, o)| run(ci, o));
    }
}

/// Per element of `cells` (`out.len() == cells.len()`), the growth of its eigenvalue bound in
/// the configuration `u` relative to the reference one (module docs). NaN for an element whose
/// reference map is singular or whose displacements are not finite.
pub fn bound_growth(law: &MaterialLaw, nodes: &[[f64; 3]], u: &[[f64; 3]], cells: Cells, out: &mut [f64]) {
    assert_eq!(out.len(), cells.len());
    match *law {
        MaterialLaw::NeoHookean(m) => growth_kernel(m, nodes, u, cells, out),
        MaterialLaw::StVenantKirchhoff(m) => growth_kernel(m, nodes, u, cells, out),
    }
}

#[cfg(test)]
mod tests {
    use crate::mesh::HEX8_NATURAL;
    use super::*;
    use crate::material::{Elastic, NeoHookean};

    fn law(nu: f64) -> MaterialLaw {
        let e = Elastic { youngs_modulus: 3000.0, poisson_ratio: nu, density: 1000.0 };
        MaterialLaw::NeoHookean(NeoHookean::from_elastic(&e))
    }

    fn cube() -> Vec<[f64; 3]> {
        HEX8_NATURAL.iter().map(|n| [0.05 * (n[0] + 1.0), 0.05 * (n[1] + 1.0), 0.05 * (n[2] + 1.0)]).collect()
    }

    #[test]
    fn growth_is_one_at_rest_and_large_for_a_cube_compressed_to_half_its_height() {
        let nodes = cube();
        let conn = [[0u32, 1, 2, 3, 4, 5, 6, 7]];
        let mut g = [0.0];
        bound_growth(&law(0.499), &nodes, &vec![[0.0; 3]; 8], Cells::Hex8(&conn), &mut g);
        assert!((g[0] - 1.0).abs() < 1e-6, "{}", g[0]);
        // isochoric 1/2 axial: lateral 1/√0.5
        let s = 0.5f64.powf(-0.5);
        let u: Vec<[f64; 3]> = nodes.iter().map(|x| [(s - 1.0) * x[0], (s - 1.0) * x[1], -0.5 * x[2]]).collect();
        bound_growth(&law(0.499), &nodes, &u, Cells::Hex8(&conn), &mut g);
        // 2.6× for this row-sum measure: well above the re-check's 10 % headroom
        assert!(g[0] > 2.0 && g[0] < 5.0, "{}", g[0]);
        // a rigid rotation changes nothing
        let (c, sn) = (0.6f64, 0.8f64);
        let u: Vec<[f64; 3]> = nodes.iter().map(|x| [c * x[0] - sn * x[1] - x[0], sn * x[0] + c * x[1] - x[1], 0.0]).collect();
        bound_growth(&law(0.45), &nodes, &u, Cells::Hex8(&conn), &mut g);
        assert!((g[0] - 1.0).abs() < 1e-5, "{}", g[0]);
    }
}
