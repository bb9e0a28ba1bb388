//! Linear tetrahedra (docs/algorithms.md §4): the plain one-point tet4 and the two averaged-volume
//! variants tet4_anp (Bonet & Burton 1998) and tet4_ianp (Joldes, Wittek & Miller 2009).
//!
//! Gradient: with D = [X1−X0, X2−X0, X3−X0] (columns), h_a = (D⁻¹(X − X0))_a for a = 1, 2, 3,
//! so ∂h_a/∂X is row a−1 of D⁻¹ and ∂h_0/∂X = −Σ_a ∂h_a/∂X; V0 = det D / 6. F is constant:
//! F = I + Σ_{a=1..3} (u_a − u_0) ⊗ ∂h_a/∂X. Forces f_a = V0 P ∂h_a/∂X (exact, one point).
//!
//! Averaged-volume variants. Each element's own volumetric response is replaced by an averaged
//! one: with U(J) the material's volumetric energy and p(J) = U'(J) its pressure
//! ([`Material::volumetric_energy`], [`Material::pressure`]),
//!   P̂ = P(F) + (p(J̃_e) − p(J_e)) cof(F),   i.e. σ̂ = σ(F) − p(J_e) I + p(J̃_e) I,
//! and f_a = V0 P̂ ∂h_a/∂X. J̃_e is the averaged volume ratio:
//! - ANP: nodal volume ratios J_a = v_a / V_a, v_a = Σ_{e∋a} v_e/4 and V_a = Σ_{e∋a} V0_e/4 (each
//!   node's share of each tet around it, over all ANP tets whatever their material), and
//!   J̃_e = ¼ Σ_{a∈e} J_a.
//! - IANP: element pressures p_e = p(J_e), volume-weighted nodal pressures
//!   p_a = Σ_{e∋a} V0_e p_e / Σ_{e∋a} V0_e (across materials), p̃_e = ¼ Σ_{a∈e} p_a, and the
//!   element's own bulk modulus turns it into a volume ratio, J̃_e = p̃_e/κ_e + 1.
//! - VANP (tet4_vanp, variational across materials): nodal averages of the scaled volumetric
//!   strain, m_a = Σ_{e∋a} V0_e √κ_e (J_e − 1) / Σ_{e∋a} V0_e, m̃_e = ¼ Σ_{a∈e} m_a, and
//!   J̃_e = m̃_e/√κ_e + 1, i.e. the element pressure p(J̃_e) = √κ_e m̃_e.
//!
//! Force derivation (why P̂ and not P(F̃)). Bonet & Burton's element is variational: on a mesh
//! with one material, the ANP forces above are exactly the gradient of
//!   W = Σ_e V0_e [Ψ(F_e) − U(J_e)] + Σ_a V_a U(J_a),
//! since ∂(V_a U(J_a))/∂x = p(J_a) ∂v_a/∂x, ∂v_e/∂x_b = V0 cof(F_e) ∂h_b/∂X, and
//! ¼ Σ_{a∈e} p(J_a) = p(J̃_e) for the linear p(J) = κ(J − 1) of the materials here. This holds
//! for every material law (Ψ − U need not be isochoric; for SVK it is, to first order). The
//! Joldes et al. / NiftySim form evaluates the whole stress at F̃ = (J̃_e/J_e)^(1/3) F,
//! f_a = V0 P(F̃) ∂h_a/∂X; for the decoupled neo-Hookean both give the same pressure p(J̃_e) and
//! their deviatoric parts differ by the factor (J_e/J̃_e)^(1/3) = 1 + O(J̃_e − J_e), but P(F̃) has
//! no potential. P̂ keeps the energy balance of the explicit integrator exact and the stiffness
//! symmetric, and its volumetric stiffness is a nodal average of the tet4 one (Jensen), so the
//! tet4 critical time step stays conservative.
//! IANP uses the same P̂ with its J̃_e: p(J̃_e) = p̃_e. On a single-material mesh
//! p_a = κ (Σ V0_e J_e / Σ V0_e − 1) = κ (J_a − 1), so IANP and ANP coincide to round-off; across
//! materials IANP averages pressures (its point: a soft element next to a stiff one takes the
//! interface pressure, not the stiff element's volume change times its own κ), and neither
//! variant is variational there. With δ_e = J_e − 1, S_ee' = V0_e V0_e' Σ_{a∈e∩e'} 1/(16 V_a)
//! (symmetric) and K = diag(κ_e), the volumetric forces are V0_e p̃_e ∂δ_e/∂x with
//! V0 p̃ = K S δ (ANP) or S K δ (IANP): a potential needs a symmetric Hessian, and K S is
//! symmetric only where neighbouring κ are equal. The linearised operator is then non-symmetric
//! (tests/anp_rest.rs measures it); coupled with the deviatoric stiffness it can have complex
//! eigenvalue pairs, i.e. modes that grow while they oscillate, which mass damping removes only
//! while it outpaces their growth. VANP symmetrises the coupling as K^½ S K^½: the forces above
//! with its J̃_e are exactly the gradient of
//!   W = Σ_e V0_e [Ψ(F_e) − U_e(J_e)] + Σ_a ½ V_a m_a²
//! (∂(½ V_a m_a²)/∂δ_e = ¼ V0_e √κ_e m_a for the quadratic U_e = κ_e (J − 1)²/2 of the materials
//! here), on one material it is ANP (m_a = √κ (J_a − 1)), and between materials the soft element
//! takes the geometric mean √(κ_s κ_h)-weighted share of its stiff neighbour's volume change:
//! between ANP (κ_s) and IANP. By Jensen Σ_a V_a m_a² ≤ Σ_e V0_e κ_e δ_e², so its volumetric
//! stiffness is below tet4's and the tet4 critical time step stays a bound.
//!
//! The whole-stress form F̃ = (J̃/J)^(1/3) F (P(F̃): deviatoric forces scaled by (J/J̃)^(1/3),
//! volumetric by (J̃/J)^(2/3)) is Joldes, Wittek & Miller's (2009) IANP as in NiftySim; Bonet &
//! Burton's (1998) ANP replaces only the pressure (σ = dev σ(F) + p̃ I), the form used here. Of the
//! two only the latter is the gradient of an energy (of W above, on one material); P(F̃) is not
//! even there, as its deviatoric part depends on the neighbours' volumes. The energy reported is the ANP one (above) with each element's
//! share of its nodes, W_vol,e = V0_e ¼ Σ_{a∈e} U_e(Ĵ_a), Ĵ_a = J_a (ANP) or p_a/κ_e + 1 (IANP):
//! the potential of the forces wherever one exists, and for IANP across materials the energy
//! stored in the averaged volumetric state.
//!
//! Mixed meshes: tet blocks share nodes with hex blocks, and the averages run over the tets only.
//! A hex face against two tet faces is not conforming (a bilinear trace against two linear
//! ones): a uniform traction t on the interface gives nodal forces tA/4 on the hex side and tA/3
//! (the ends of the triangles' diagonal) or tA/6 on the tet side, so the patch test fails across
//! an interface that carries traction (`mixed_hex_tet_mesh_reproduces_the_homogeneous_stretch`
//! in tests/elements.rs measures it); use conforming transitions where accuracy there matters.
//!
//! The averages need a model-level pass before the forces (see [`crate::model::Model`]): each
//! element writes V0_e J_e (ANP) or V0_e p_e (IANP) ([`Kernel::volumetric_values`]), the
//! model sums them per node through a tet-only incidence list and divides by Σ V0_e, and the force
//! kernel reads the nodal field.
//!
//! Critical length: L_e = (Σ_a |∂h_a/∂X|²)^(−1/2). Element bound: with a lumped mass ρV0/4 per
//! node, uᵀK_e u = V0 ε:C:ε ≤ V0 (λ+2μ) |u|² Σ_a |∂h_a/∂X|² (Cauchy–Schwarz on tr ε = Σ u_a·∂h_a/∂X
//! and on |Σ u_a ⊗ ∂h_a/∂X|), so ω_max² ≤ 4 c² Σ_a |∂h_a/∂X|² and Δt_cr = 2/ω_max ≥ L_e / c.
//! |∂h_a/∂X| = 1/H_a with H_a the altitude from node a, so L_e = (Σ_a H_a⁻²)^(−1/2) lies between
//! H_min/2 and H_min: the spec's smallest altitude 3V/A_max is NOT conservative (a regular
//! tet's own breathing mode has exactly ω² = 4c²Σ|∂h/∂X|² = 16c²/H², i.e. Δt = H/(2c) for ν → ½;
//! see the test `critical_time_step_is_conservative` in tests/elements.rs for meshes).

use super::{ElementCheck, Energies, Formulation, Kernel};
use crate::material::{von_mises, Elastic, Material};
use crate::math::{cofactor_lanes, det_lanes, lane, set_lane, Mat3, IDENTITY_LANES};

/// How a tet block takes its volumetric response.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Volumetric {
    /// The element's own J (plain tet4; locks as ν → 0.5).
    Element,
    /// ANP: the mean of the nodal volume ratios J_a = v_a / V_a.
    NodalVolume,
    /// IANP: the mean of the volume-weighted nodal pressures, J̃_e = p̃_e/κ_e + 1.
    NodalPressure,
    /// VANP (variational across materials): the mean of the nodal averages
    /// m_a = Σ V0_e √κ_e (J_e − 1) / Σ V0_e, J̃_e = m̃_e/√κ_e + 1 (module docs).
    NodalStrain,
}

/// Per-element precomputed data (TL: constant over the run). 10 f64 = 80 bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tet4Pre {
    /// D⁻¹, D = [X1−X0, X2−X0, X3−X0]: row a−1 is ∂h_a/∂X for a = 1, 2, 3.
    pub dinv: [[f64; 3]; 3],
    /// Reference volume V0 = det D / 6.
    pub v0: f64,
}

impl Tet4Pre {
    /// Precompute one element from its reference node coordinates; Err(6 V0) if V0 ≤ 0.
    pub fn new(x: &[[f64; 3]; 4]) -> std::result::Result<Self, f64> {
        let d = Mat3::from_fn(|i, a| x[a + 1][i] - x[0][i]);
        let det = d.determinant();
        // Relative to the edge lengths: a flat tet with round-off volume is degenerate too.
        let scale: f64 = (0..3).map(|a| (0..3).map(|i| d[(i, a)].powi(2)).sum::<f64>().sqrt()).product();
        if !(det > 1e-12 * scale) {
            return Err(det);
        }
        let di = d.try_inverse().ok_or(det)?;
        Ok(Tet4Pre { dinv: std::array::from_fn(|a| std::array::from_fn(|j| di[(a, j)])), v0: det / 6.0 })
    }

    /// ∂h_a/∂X for the four nodes.
    pub fn gradients(&self) -> [[f64; 3]; 4] {
        let r = &self.dinv;
        let g0 = std::array::from_fn(|j| -(r[0][j] + r[1][j] + r[2][j]));
        [g0, r[0], r[1], r[2]]
    }

    fn sum_sq_gradient(&self) -> f64 {
        self.gradients().iter().flatten().map(|v| v * v).sum()
    }
}

/// The tet4 kernel, with its volumetric treatment (tet4, tet4_anp, tet4_ianp, tet4_vanp).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tet4 {
    pub volumetric: Volumetric,
}

/// F = I + Σ_{a=1..3} (u_a − u_0) ⊗ ∂h_a/∂X.
#[inline(always)]
fn deformation_gradient(p: &Tet4Pre, c: &[u32; 4], u: &[[f64; 3]]) -> Mat3 {
    let u0 = u[c[0] as usize];
    let mut f = Mat3::identity();
    for a in 0..3 {
        let ua = u[c[a + 1] as usize];
        for i in 0..3 {
            let d = ua[i] - u0[i];
            for j in 0..3 {
                f[(i, j)] += d * p.dinv[a][j];
            }
        }
    }
    f
}

/// f_a = V0 P ∂h_a/∂X for a = 1..3, f_0 = −Σ f_a (∂h_0/∂X = −Σ ∂h_a/∂X).
#[inline(always)]
fn nodal_forces(p: &Tet4Pre, pk: &Mat3) -> [[f64; 3]; 4] {
    let mut fe = [[0.0; 3]; 4];
    for a in 0..3 {
        let d = &p.dinv[a];
        for i in 0..3 {
            let v = p.v0 * (pk[(i, 0)] * d[0] + pk[(i, 1)] * d[1] + pk[(i, 2)] * d[2]);
            fe[a + 1][i] = v;
            fe[0][i] -= v;
        }
    }
    fe
}

/// Record element `e`'s J and force finiteness in the running check. As in the hex8 kernels, the
/// test is on the forces' sum: a NaN or infinity anywhere makes it non-finite, and one test has
/// no branch per value (twelve `is_finite` tests with early exit took 16 % of the tet4 kernel's
/// samples). The sum of twelve finite forces overflows only beyond 1e307 N, which the check may
/// then call non-finite. The sum is a tree, not a chain of twelve dependent additions.
#[inline(always)]
fn note(check: &mut ElementCheck, e: usize, j: f64, fe: &[[f64; 3]; 4]) {
    let s = ((fe[0][0] + fe[0][1]) + (fe[0][2] + fe[1][0]))
        + ((fe[1][1] + fe[1][2]) + (fe[2][0] + fe[2][1]))
        + ((fe[2][2] + fe[3][0]) + (fe[3][1] + fe[3][2]));
    check.note(e, j, s.is_finite());
}

/// Elements per group of the force kernels: the material law runs on a group at once, one element
/// per lane ([`crate::math::Lanes`]).
const GROUP: usize = 8;

/// Force kernel of the tet formulations, inlined into the block layer's per-chunk functions. The
/// elements go in groups of [`GROUP`]: F of each, then the stress of the whole group with the
/// elements as lanes, then each element's nodal forces. A tet's F and forces are a few dozen
/// operations; its stress is a chain of dependent ones (J^(−2/3) by four Newton steps above all),
/// which one element at a time left the core waiting on; as lanes the chain runs once per group,
/// and vectorised. Each lane's arithmetic is the law's scalar `pk1_and_j` (`Material::pk1_lanes`
/// matches it bit for bit, for every law), so a result does not depend on where an
/// element falls in a group; lanes past the end of the range hold F = I and are discarded.
///
/// `averaged` = (scale, shift, nodal) for ANP/IANP/VANP: P̂ = P(F) + (p(J̃) − p(J)) cof(F) with
/// J̃ = scale · ¼ Σ_a nodal[a] + shift ((1, 0) for ANP's nodal J_a; (1/κ, 1) for IANP's p_a).
#[inline(always)]
fn forces_kernel<M: Material>(
    mat: M,
    averaged: Option<(f64, f64, &[f64])>,
    conn: &[[u32; 4]],
    pre: &[Tet4Pre],
    first: usize,
    u: &[[f64; 3]],
    out: &mut [[f64; 3]],
) -> ElementCheck {
    let mut check = ElementCheck::NONE;
    // Every lane of a full group is overwritten; only a last, partial group needs its lanes past
    // the range reset to F = I (a fresh copy of IDENTITY_LANES per group was a memcpy call).
    let mut f = IDENTITY_LANES;
    for (k, (cg, pg)) in conn.chunks(GROUP).zip(pre.chunks(GROUP)).enumerate() {
        for (l, (c, p)) in cg.iter().zip(pg).enumerate() {
            set_lane(&mut f, l, &deformation_gradient(p, c, u));
        }
        for l in cg.len()..GROUP {
            set_lane(&mut f, l, &Mat3::identity());
        }
        let cof = cofactor_lanes(&f);
        let js = det_lanes(&f, &cof);
        let mut pk = mat.pk1_lanes(&f, &cof, &js);
        if let Some((scale, shift, nodal)) = averaged {
            let mut dp = [0.0; GROUP];
            for (l, c) in cg.iter().enumerate() {
                let mean =
                    0.25 * (nodal[c[0] as usize] + nodal[c[1] as usize] + nodal[c[2] as usize] + nodal[c[3] as usize]);
                dp[l] = mat.pressure(scale * mean + shift) - mat.pressure(js[l]);
            }
            for i in 0..3 {
                for j in 0..3 {
                    for l in 0..GROUP {
                        pk[i][j][l] += cof[i][j][l] * dp[l];
                    }
                }
            }
        }
        for (l, p) in pg.iter().enumerate() {
            let e = k * GROUP + l;
            let fe = nodal_forces(p, &lane(&pk, l));
            out[4 * e..4 * e + 4].copy_from_slice(&fe);
            note(&mut check, first + e, js[l], &fe);
        }
    }
    check
}

/// Pass 1 of the averaged variants, per element: V0 (a J + b) (PRESSURE = false; ANP: a = 1,
/// b = 0; VANP: a = √κ, b = −√κ) or V0 p(J) (IANP).
#[inline(always)]
fn volumetric_kernel<M: Material, const PRESSURE: bool>(
    mat: M,
    (a, b): (f64, f64),
    conn: &[[u32; 4]],
    pre: &[Tet4Pre],
    u: &[[f64; 3]],
    out: &mut [f64],
) {
    for ((c, p), o) in conn.iter().zip(pre).zip(out.iter_mut()) {
        let j = deformation_gradient(p, c, u).determinant();
        *o = p.v0 * if PRESSURE { mat.pressure(j) } else { a * j + b };
    }
}

/// Strain energy of a range (module docs: Σ V0 Ψ for tet4; the averaged form otherwise).
fn energy_kernel<M: Material>(
    mat: M,
    avg: Option<(f64, f64)>,
    conn: &[[u32; 4]],
    pre: &[Tet4Pre],
    nodal: &[f64],
    u: &[[f64; 3]],
) -> f64 {
    let mut w = 0.0;
    for (c, p) in conn.iter().zip(pre) {
        let f = deformation_gradient(p, c, u);
        let mut psi = mat.energy(&f);
        if let Some((scale, shift)) = avg {
            let j = f.determinant();
            let shared: f64 = c.iter().map(|&n| mat.volumetric_energy(scale * nodal[n as usize] + shift)).sum();
            psi += 0.25 * shared - mat.volumetric_energy(j);
        }
        w += p.v0 * psi;
    }
    w
}

impl Tet4 {
    /// (scale, shift) turning the nodal field into the volume ratio an element sees:
    /// J_a itself (ANP), p_a/κ_e + 1 (IANP); None for plain tet4.
    fn average_map<M: Material>(&self, mat: &M) -> Option<(f64, f64)> {
        match self.volumetric {
            Volumetric::Element => None,
            Volumetric::NodalVolume => Some((1.0, 0.0)),
            Volumetric::NodalPressure => Some((1.0 / mat.bulk_modulus(), 1.0)),
            Volumetric::NodalStrain => Some((1.0 / mat.bulk_modulus().sqrt(), 1.0)),
        }
    }
}

impl Kernel for Tet4 {
    type Conn = [u32; 4];
    fn cells(conn: &[Self::Conn]) -> super::Cells<'_> {
        super::Cells::Tet4(conn)
    }
    type Pre = Tet4Pre;
    const NODES: usize = 4;
    const QUANTITY: &'static str = "reference volume (6 V0)";
    const MIRROR_FIX: &'static str =
        "swap nodes 1↔2 (VTK tetrahedron order: nodes 0-1-2 counter-clockwise seen from node 3)";

    fn formulation(&self) -> Formulation {
        match self.volumetric {
            Volumetric::Element => Formulation::Tet4,
            Volumetric::NodalVolume => Formulation::Tet4Anp,
            Volumetric::NodalPressure => Formulation::Tet4Ianp,
            Volumetric::NodalStrain => Formulation::Tet4Vanp,
        }
    }
    fn precompute(&self, x: &[[f64; 3]], _elastic: &Elastic) -> std::result::Result<Tet4Pre, (f64, bool)> {
        Tet4Pre::new(x.try_into().expect("4 nodes")).map_err(|det| (det, det < 0.0))
    }
    fn volume(pre: &Tet4Pre) -> f64 {
        pre.v0
    }
    /// Element forces (4 slots per element); `nodal` is the model's nodal average for ANP/IANP
    /// (J_a or p_a per node; empty for plain tet4).
    #[inline(always)]
    fn forces<M: Material>(
        &self,
        mat: M,
        conn: &[[u32; 4]],
        pre: &[Tet4Pre],
        first: usize,
        u: &[[f64; 3]],
        nodal: &[f64],
        out: &mut [[f64; 3]],
    ) -> ElementCheck {
        match self.average_map(&mat) {
            None => forces_kernel(mat, None, conn, pre, first, u, out),
            Some((s, t)) => forces_kernel(mat, Some((s, t, nodal)), conn, pre, first, u, out),
        }
    }
    /// Strain energy (module docs); `nodal` as for [`Kernel::forces`].
    fn energies<M: Material>(
        &self,
        mat: M,
        _elastic: &Elastic,
        conn: &[[u32; 4]],
        pre: &[Tet4Pre],
        u: &[[f64; 3]],
        nodal: &[f64],
    ) -> Energies {
        Energies { strain: energy_kernel(mat, self.average_map(&mat), conn, pre, nodal, u), hourglass: 0.0 }
    }
    /// Characteristic length (module docs): L_e = (Σ_a |∂h_a/∂X|²)^(−1/2).
    fn critical_length(&self, pre: &Tet4Pre, _elastic: &Elastic) -> f64 {
        1.0 / pre.sum_sq_gradient().sqrt()
    }
    /// Reference eigenvalue bound coefficient k_e = 4 (λ+2μ) / L_e² (λ_max(M_e⁻¹K_e) ≤ k_e/ρ_e for
    /// the lumped mass ρ_e V0/4, module docs). ANP's averaged volumetric stiffness is below the
    /// tet4 one, so the bound holds for it; for IANP across materials it is not a proven bound
    /// (the coupled stiffness mixes the neighbours' κ; checked by power iteration in the tests).
    fn eigenvalue_bound(&self, pre: &Tet4Pre, elastic: &Elastic) -> f64 {
        4.0 * elastic.p_modulus() * pre.sum_sq_gradient()
    }
    /// J = det F and von Mises stress. The averaged variants only change the pressure, so their
    /// von Mises stress is that of F too.
    fn element_field<M: Material>(&self, mat: M, c: &[u32; 4], p: &Tet4Pre, u: &[[f64; 3]]) -> (f64, f64) {
        let f = deformation_gradient(p, c, u);
        (f.determinant(), von_mises(&f, &mat.pk1(&f)))
    }
    fn nodal_average(&self) -> Option<Volumetric> {
        (self.volumetric != Volumetric::Element).then_some(self.volumetric)
    }
    /// Pass 1 of ANP/IANP/VANP: V0_e J_e (ANP), V0_e p(J_e) (IANP) or V0_e √κ (J_e − 1) (VANP) per element.
    #[inline(always)]
    fn volumetric_values<M: Material>(
        &self,
        mat: M,
        conn: &[[u32; 4]],
        pre: &[Tet4Pre],
        u: &[[f64; 3]],
        out: &mut [f64],
    ) {
        match self.volumetric {
            Volumetric::Element => {}
            Volumetric::NodalVolume => volumetric_kernel::<_, false>(mat, (1.0, 0.0), conn, pre, u, out),
            Volumetric::NodalPressure => volumetric_kernel::<_, true>(mat, (1.0, 0.0), conn, pre, u, out),
            Volumetric::NodalStrain => {
                let root = mat.bulk_modulus().sqrt();
                volumetric_kernel::<_, false>(mat, (root, -root), conn, pre, u, out)
            }
        }
    }
}

impl<M: Material> super::ElementBlock<Tet4, M> {
    /// Smallest altitude 3V/A_max of element `e` (the spec's length; not conservative, see the
    /// module docs; for reports and tests).
    pub fn smallest_altitude(&self, e: usize) -> f64 {
        // |∂h_a/∂X| = 1 / H_a.
        1.0 / self.pre[e]
            .gradients()
            .iter()
            .map(|g| (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt())
            .fold(0.0, f64::max)
    }
}
