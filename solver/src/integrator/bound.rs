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
//! 2×2×2 Gauss points for fully integrated hexes, the centre for one-point hexes (hex8_ps, whose
//! stiffness follows the centre's F: its Gauss points would see the hourglass modes' strains, which
//! the element's stabilisation carries with a stiffness of its own), the centroid for tets. A ratio, not a bound of its own: it
//! assumes the reference bound's split (mean dilatation, nodal averaging) keeps its share of the
//! pointwise one, and the 10 % headroom of the re-check and the growth watchdog stand behind it.

use crate::element::hex8_full::DXI;
use crate::element::{gradient_eigenbasis, kron, point_bound, Cells, MaterialLaw};
use crate::material::{cofactor, j_m23, Material};
use crate::math::Mat3;
use rayon::prelude::*;

/// Elements per parallel task.
const CHUNK: usize = 256;

/// ∂h_a/∂ξ_k of the trilinear hex at its centre (ξ = 0): the corner signs over 8.
const HEX_CENTRE_DXI: [[[f64; 3]; 8]; 1] = {
    let mut d = [[[0.0; 3]; 8]; 1];
    let mut a = 0;
    while a < 8 {
        let n = crate::mesh::HEX8_NATURAL[a];
        d[0][a] = [n[0] / 8.0, n[1] / 8.0, n[2] / 8.0];
        a += 1;
    }
    d
};

/// ∂h_a/∂ξ_k of the linear tet (constant).
const TET_DXI: [[f64; 3]; 4] = [[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// U = √(FᵀF) of the polar decomposition F = RU (F itself when det F ≤ 0), by Higham's scaled
/// Newton iteration for R, X ← ½(γX + X⁻ᵀ/γ) with γ = |det X|^(−1/3) (a few iterations at DR's
/// moderate stretches; 5–10× cheaper than a symmetric eigensolver), then U = sym(RᵀF). Falls back
/// to the eigensolver if it has not converged in 30 iterations.
fn stretch_of(f: &Mat3) -> Mat3 {
    if !(f.determinant() > 0.0) {
        return *f;
    }
    let mut x = *f;
    for _ in 0..30 {
        let c = cofactor(&x);
        let det = x[(0, 0)] * c[(0, 0)] + x[(0, 1)] * c[(0, 1)] + x[(0, 2)] * c[(0, 2)];
        // γ = det^(−1/3); X⁻ᵀ = cof X / det
        let gamma = j_m23(det).sqrt();
        let next = (x * gamma + c * (1.0 / (gamma * det))) * 0.5;
        let change = (next - x).norm_squared();
        x = next;
        if change < 1e-28 {
            let u = x.transpose() * f;
            return (u + u.transpose()) * 0.5;
        }
    }
    let eig = nalgebra::SymmetricEigen::new(f.transpose() * f);
    let q = eig.eigenvectors;
    let d = Mat3::from_diagonal(&eig.eigenvalues.map(|l| l.max(0.0).sqrt()));
    q * d * q.transpose()
}

/// The reference-configuration part of one point's bound, constant over a run: the eigenbasis Q
/// and eigenvalues Λ of W = Σ_a b_a b_aᵀ, and the row-sum bound at F = I (module docs). `den` is
/// NaN where the reference map is singular.
#[derive(Debug, Clone, Copy)]
struct PointRef {
    q: Mat3,
    lam: [f64; 3],
    den: f64,
}

/// The reference gradients b_a = J0⁻ᵀ ∂h_a/∂ξ at one point; None for a singular reference map.
#[inline(always)]
fn reference_gradients<const N: usize>(x: &[[f64; 3]; N], d: &[[f64; 3]; N]) -> Option<[[f64; 3]; N]> {
    let j0 = Mat3::from_fn(|i, k| (0..N).map(|a| x[a][i] * d[a][k]).sum());
    let ji = j0.try_inverse()?;
    let mut b = [[0.0; 3]; N];
    for a in 0..N {
        for j in 0..3 {
            b[a][j] = d[a][0] * ji[(0, j)] + d[a][1] * ji[(1, j)] + d[a][2] * ji[(2, j)];
        }
    }
    Some(b)
}

fn point_reference<const N: usize>(a_ref: &[[f64; 9]; 9], x: &[[f64; 3]; N], d: &[[f64; 3]; N]) -> PointRef {
    let Some(b) = reference_gradients(x, d) else {
        return PointRef { q: Mat3::identity(), lam: [0.0; 3], den: f64::NAN };
    };
    let (q, lam) = gradient_eigenbasis(&b);
    PointRef { q, lam, den: point_bound(a_ref, &kron(&q), &lam) }
}

/// Growth of one element over its points: `dxi` the natural derivatives per point, `refs` their
/// reference parts.
fn element_growth<M: Material, const N: usize>(
    mat: &M,
    refs: &[PointRef],
    x: &[[f64; 3]; N],
    u: &[[f64; 3]; N],
    dxi: &[[[f64; 3]; N]],
) -> f64 {
    let mut growth = 0.0f64;
    for (d, r) in dxi.iter().zip(refs) {
        let Some(b) = reference_gradients(x, d).filter(|_| r.den.is_finite()) else { return f64::NAN };
        let mut f = Mat3::identity();
        for a in 0..N {
            for i in 0..3 {
                for j in 0..3 {
                    f[(i, j)] += u[a][i] * b[a][j];
                }
            }
        }
        // A(RU) = (R ⊗ I) A(U) (R ⊗ I)ᵀ has the eigenvalues of A(U): evaluate at the stretch
        // U = √(FᵀF), so a rigid rotation does not move the row sums.
        let num = point_bound(&mat.tangent(&stretch_of(&f)), &kron(&r.q), &r.lam);
        let g = num / r.den;
        if !(g <= growth) {
            growth = g;
        }
    }
    growth
}

/// Integration points per element of `cells` (the growth measure's points).
fn points_of(cells: &Cells) -> usize {
    match cells {
        Cells::Hex8(_) => DXI.len(),
        Cells::Hex8Centre(_) | Cells::Tet4(_) => 1,
    }
}

/// Runs `f(element, out)` over the elements, in parallel chunks where there is more than one
/// chunk and thread (`out` holds `per` values per element).
fn for_each_element<T: Send>(out: &mut [T], per: usize, f: impl Fn(usize, &mut [T]) + Sync) {
    let run = |ci: usize, o: &mut [T]| {
        for (k, oe) in o.chunks_mut(per).enumerate() {
            f(ci * CHUNK + k, oe);
        }
    };
    if out.len() <= CHUNK * per || rayon::current_num_threads() == 1 {
        out.chunks_mut(CHUNK * per).enumerate().for_each(|(ci, o)| run(ci, o));
    } else {
        out.par_chunks_mut(CHUNK * per).enumerate().for_each(|(ci, o)| run(ci, o));
    }
}

/// The reference part of every point's bound in a block (built once per run by DR's fictitious
/// mass; [`bound_growth`] then evaluates only the deformed side).
#[derive(Debug, Clone)]
pub struct Reference {
    points: Vec<PointRef>,
}

impl Reference {
    pub fn new(law: &MaterialLaw, nodes: &[[f64; 3]], cells: Cells) -> Reference {
        match *law {
            MaterialLaw::NeoHookean(m) => Self::build(m, nodes, cells),
            MaterialLaw::StVenantKirchhoff(m) => Self::build(m, nodes, cells),
        }
    }

    fn build<M: Material>(mat: M, nodes: &[[f64; 3]], cells: Cells) -> Reference {
        let a_ref = mat.tangent(&Mat3::identity());
        let per = points_of(&cells);
        let empty = PointRef { q: Mat3::identity(), lam: [0.0; 3], den: f64::NAN };
        let mut points = vec![empty; cells.len() * per];
        for_each_element(&mut points, per, |e, o| match cells {
            Cells::Hex8(c) => {
                let x = c[e].map(|n| nodes[n as usize]);
                for (r, d) in o.iter_mut().zip(&DXI) {
                    *r = point_reference(&a_ref, &x, d);
                }
            }
            Cells::Hex8Centre(c) => {
                o[0] = point_reference(&a_ref, &c[e].map(|n| nodes[n as usize]), &HEX_CENTRE_DXI[0])
            }
            Cells::Tet4(c) => o[0] = point_reference(&a_ref, &c[e].map(|n| nodes[n as usize]), &TET_DXI),
        });
        Reference { points }
    }
}

fn growth_kernel<M: Material>(
    mat: M,
    reference: &Reference,
    nodes: &[[f64; 3]],
    u: &[[f64; 3]],
    cells: Cells,
    out: &mut [f64],
) {
    let per = points_of(&cells);
    for_each_element(out, 1, |e, o| {
        let refs = &reference.points[e * per..(e + 1) * per];
        o[0] = match cells {
            Cells::Hex8(c) => {
                element_growth(&mat, refs, &c[e].map(|n| nodes[n as usize]), &c[e].map(|n| u[n as usize]), &DXI)
            }
            Cells::Hex8Centre(c) => element_growth(
                &mat,
                refs,
                &c[e].map(|n| nodes[n as usize]),
                &c[e].map(|n| u[n as usize]),
                &HEX_CENTRE_DXI,
            ),
            Cells::Tet4(c) => {
                element_growth(&mat, refs, &c[e].map(|n| nodes[n as usize]), &c[e].map(|n| u[n as usize]), &[TET_DXI])
            }
        };
    });
}

/// Per element of `cells` (`out.len() == cells.len()`), the growth of its eigenvalue bound in
/// the configuration `u` relative to the reference one (module docs), with `reference` built by
/// [`Reference::new`] for the same law, nodes and cells. NaN for an element whose reference map
/// is singular or whose displacements are not finite.
pub fn bound_growth(
    law: &MaterialLaw,
    reference: &Reference,
    nodes: &[[f64; 3]],
    u: &[[f64; 3]],
    cells: Cells,
    out: &mut [f64],
) {
    assert_eq!(out.len(), cells.len());
    assert_eq!(reference.points.len(), cells.len() * points_of(&cells));
    match *law {
        MaterialLaw::NeoHookean(m) => growth_kernel(m, reference, nodes, u, cells, out),
        MaterialLaw::StVenantKirchhoff(m) => growth_kernel(m, reference, nodes, u, cells, out),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::{Elastic, NeoHookean};
    use crate::mesh::HEX8_NATURAL;

    fn law(nu: f64) -> MaterialLaw {
        let e = Elastic { youngs_modulus: 3000.0, poisson_ratio: nu, density: 1000.0 };
        MaterialLaw::NeoHookean(NeoHookean::from_elastic(&e))
    }

    fn cube() -> Vec<[f64; 3]> {
        HEX8_NATURAL.iter().map(|n| [0.05 * (n[0] + 1.0), 0.05 * (n[1] + 1.0), 0.05 * (n[2] + 1.0)]).collect()
    }

    #[test]
    fn stretch_is_the_symmetric_square_root_of_ftf() {
        let r = nalgebra::Rotation3::from_euler_angles(0.4, -0.7, 1.1).into_inner();
        for s in [
            Mat3::new(1.4, 0.1, 0.0, 0.1, 0.8, 0.05, 0.0, 0.05, 0.95),
            Mat3::new(0.5, 0.0, 0.0, 0.0, 1.41, 0.0, 0.0, 0.0, 1.42),
        ] {
            let f = r * s;
            let u = stretch_of(&f);
            assert!((u - u.transpose()).norm() < 1e-14);
            assert!((u * u - f.transpose() * f).norm() < 1e-12, "{u}");
            assert!(u.symmetric_eigenvalues().min() > 0.0);
        }
    }

    #[test]
    fn growth_is_one_at_rest_and_large_for_a_cube_compressed_to_half_its_height() {
        let nodes = cube();
        let conn = [[0u32, 1, 2, 3, 4, 5, 6, 7]];
        let mut g = [0.0];
        let r = Reference::new(&law(0.499), &nodes, Cells::Hex8(&conn));
        bound_growth(&law(0.499), &r, &nodes, &vec![[0.0; 3]; 8], Cells::Hex8(&conn), &mut g);
        assert!((g[0] - 1.0).abs() < 1e-6, "{}", g[0]);
        // isochoric 1/2 axial: lateral 1/√0.5
        let s = 0.5f64.powf(-0.5);
        let u: Vec<[f64; 3]> = nodes.iter().map(|x| [(s - 1.0) * x[0], (s - 1.0) * x[1], -0.5 * x[2]]).collect();
        bound_growth(&law(0.499), &r, &nodes, &u, Cells::Hex8(&conn), &mut g);
        // 2.6× for this row-sum measure: well above the re-check's 10 % headroom
        assert!(g[0] > 2.0 && g[0] < 5.0, "{}", g[0]);
        // a rigid rotation changes nothing
        let (c, sn) = (0.6f64, 0.8f64);
        let u: Vec<[f64; 3]> =
            nodes.iter().map(|x| [c * x[0] - sn * x[1] - x[0], sn * x[0] + c * x[1] - x[1], 0.0]).collect();
        let r = Reference::new(&law(0.45), &nodes, Cells::Hex8(&conn));
        bound_growth(&law(0.45), &r, &nodes, &u, Cells::Hex8(&conn), &mut g);
        assert!((g[0] - 1.0).abs() < 1e-5, "{}", g[0]);
    }
}
