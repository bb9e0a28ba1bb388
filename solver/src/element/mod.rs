//! Element blocks: one block per (formulation, material), each with its own Total Lagrangian
//! precomputation and a monomorphised force kernel. Blocks write per-element nodal forces into
//! "slots" (one 3-vector per element node); the model gathers the slots per node through an
//! incidence list, so the assembly has no atomics and is bit-for-bit independent of threads.
//! Formulations: [`hex8`] (hex8_ui), [`hex8_full`], [`hex8_ps`], [`tet4`] (tet4, tet4_anp, tet4_ianp, tet4_vanp); the
//! averaged tets also read a nodal field that the model computes in a first pass
//! ([`crate::model::NodalAverage`]).

pub mod hex8;
pub mod hex8_full;
pub mod hex8_ps;
pub mod inversion;
pub mod tet4;

use crate::material::{Elastic, Material, NeoHookean, StVenantKirchhoff};
use crate::math::Mat3;

/// Element formulations selectable per element set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Formulation {
    /// Hex8, one-point (uniform-gradient) integration with TL hourglass control.
    Hex8Ui,
    /// Hex8, 2×2×2 Gauss with the volumetric term at one point (mean dilatation): "Hexa".
    Hex8Full,
    /// Hex8, one-point with physical (assumed-strain) hourglass stabilisation, no parameter.
    Hex8Ps,
    /// Linear tet, one point (locks as ν → 0.5; the contrast).
    Tet4,
    /// Linear tet with average nodal pressure from nodal volumes (Bonet & Burton 1998).
    Tet4Anp,
    /// Linear tet with averaged element pressures (improved ANP, Joldes et al. 2009).
    Tet4Ianp,
    /// Linear tet with a nodal average that stays variational across materials (tet4 docs).
    Tet4Vanp,
}

impl Formulation {
    pub const ALL: [(&'static str, Formulation); 7] = [
        ("hex8_ui", Formulation::Hex8Ui),
        ("hex8_full", Formulation::Hex8Full),
        ("hex8_ps", Formulation::Hex8Ps),
        ("tet4", Formulation::Tet4),
        ("tet4_anp", Formulation::Tet4Anp),
        ("tet4_ianp", Formulation::Tet4Ianp),
        ("tet4_vanp", Formulation::Tet4Vanp),
    ];
    pub fn name(self) -> &'static str {
        match self {
            Formulation::Hex8Ui => "hex8_ui",
            Formulation::Hex8Full => "hex8_full",
            Formulation::Hex8Ps => "hex8_ps",
            Formulation::Tet4 => "tet4",
            Formulation::Tet4Anp => "tet4_anp",
            Formulation::Tet4Ianp => "tet4_ianp",
            Formulation::Tet4Vanp => "tet4_vanp",
        }
    }
    pub fn cell_kind(self) -> crate::mesh::CellKind {
        match self {
            Formulation::Hex8Ui | Formulation::Hex8Full | Formulation::Hex8Ps => crate::mesh::CellKind::Hex8,
            Formulation::Tet4 | Formulation::Tet4Anp | Formulation::Tet4Ianp | Formulation::Tet4Vanp => {
                crate::mesh::CellKind::Tet4
            }
        }
    }
    /// The nodal average a tet formulation needs before its forces (ANP, IANP), if any.
    pub fn volumetric(self) -> Option<tet4::Volumetric> {
        match self {
            Formulation::Hex8Ui | Formulation::Hex8Full | Formulation::Hex8Ps => None,
            Formulation::Tet4 => Some(tet4::Volumetric::Element),
            Formulation::Tet4Anp => Some(tet4::Volumetric::NodalVolume),
            Formulation::Tet4Ianp => Some(tet4::Volumetric::NodalPressure),
            Formulation::Tet4Vanp => Some(tet4::Volumetric::NodalStrain),
        }
    }
}

/// The material law of a block, dispatched once per block to a monomorphised kernel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MaterialLaw {
    NeoHookean(NeoHookean),
    StVenantKirchhoff(StVenantKirchhoff),
}

impl MaterialLaw {
    pub fn energy(&self, f: &Mat3) -> f64 {
        match self {
            MaterialLaw::NeoHookean(m) => m.energy(f),
            MaterialLaw::StVenantKirchhoff(m) => m.energy(f),
        }
    }
    pub fn pk1(&self, f: &Mat3) -> Mat3 {
        match self {
            MaterialLaw::NeoHookean(m) => m.pk1(f),
            MaterialLaw::StVenantKirchhoff(m) => m.pk1(f),
        }
    }
}

/// A material as it is assigned to an element set: the law and its elastic constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaterialSpec {
    pub law: MaterialLaw,
    pub elastic: Elastic,
}

/// Result of an element pass: the smallest J = det F seen and where (for divergence diagnosis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElementCheck {
    pub min_j: f64,
    /// Global element index of the element with the smallest J (or a non-finite force).
    pub element: usize,
    /// False if any force was NaN or infinite.
    pub finite: bool,
}

impl ElementCheck {
    pub const NONE: ElementCheck = ElementCheck { min_j: f64::INFINITY, element: usize::MAX, finite: true };
    pub fn merge(self, other: ElementCheck) -> ElementCheck {
        let mut r = if other.min_j < self.min_j || other.min_j.is_nan() { other } else { self };
        r.finite = self.finite && other.finite;
        if !self.finite && other.finite {
            r.element = self.element;
        } else if !other.finite && self.finite {
            r.element = other.element;
        }
        r
    }
    pub fn ok(&self) -> bool {
        self.finite && self.min_j > 0.0
    }
    /// Record element `element`'s J and whether its forces are finite: the lowest J wins (a NaN
    /// J counts as −∞), and the first non-finite element is kept once one is seen.
    #[inline(always)]
    pub fn note(&mut self, element: usize, j: f64, finite: bool) {
        if j < self.min_j || j.is_nan() || !finite {
            if self.finite {
                self.element = element;
            }
            self.min_j = if j.is_nan() { f64::NEG_INFINITY } else { j.min(self.min_j) };
            self.finite &= finite;
        }
    }
}

/// Q ⊗ Q as a 9 × 9 matrix.
#[inline(always)]
pub(crate) fn kron(q: &Mat3) -> [[f64; 9]; 9] {
    let mut t = [[0.0; 9]; 9];
    for (r, row) in t.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = q[(r / 3, c / 3)] * q[(r % 3, c % 3)];
        }
    }
    t
}

/// The eigenbasis Q and eigenvalues Λ of W = Σ_a b_a b_aᵀ for the reference gradients
/// b_a = ∂h_a/∂X of one integration point, W = Q Λ Qᵀ: the reference part of [`point_bound`]
/// (hex8_ui's current bound, DR's growth measure in `integrator::bound`).
pub(crate) fn gradient_eigenbasis(b: &[[f64; 3]]) -> (Mat3, [f64; 3]) {
    let mut w = Mat3::zeros();
    for ba in b {
        for i in 0..3 {
            for j in 0..3 {
                w[(i, j)] += ba[i] * ba[j];
            }
        }
    }
    let eig = nalgebra::SymmetricEigen::new(w);
    (eig.eigenvectors, [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]])
}

/// The row-sum bound of one integration point's stiffness B_pᵀ A B_p for the tangent `a`, the
/// rotation `t` = Q ⊗ Q and the eigenvalues `lam` of W = Σ_a b_a b_aᵀ = Q Λ Qᵀ: the smaller of
/// the largest row sums of |A'(I⊗Λ)| and |(I⊗Λ)A'|, A' = Tᵀ A T (hex8_ui's `current_bounds`
/// derives it; DR's growth measure in `integrator::bound` uses it per point).
///
/// The products are summed in k order for each entry, as the plain triple loop would; the loops
/// run over a whole row at a time so that they vectorise across the columns (callgrind, the
/// ellipsoid's DR at 4,320 hexes on one thread: 320 → 228 M instructions here over the run).
pub(crate) fn point_bound(a: &[[f64; 9]; 9], t: &[[f64; 9]; 9], lam: &[f64; 3]) -> f64 {
    let mut at = [[0.0; 9]; 9];
    for (row, ar) in at.iter_mut().zip(a) {
        for (&ark, tk) in ar.iter().zip(t) {
            for (x, &tkc) in row.iter_mut().zip(tk) {
                *x += ark * tkc;
            }
        }
    }
    let (mut rows_aw, mut rows_wa) = (0.0f64, 0.0f64);
    for r in 0..9 {
        // row r of A' = Tᵀ (A T)
        let mut a1 = [0.0; 9];
        for (tk, atk) in t.iter().zip(&at) {
            let tkr = tk[r];
            for (x, &v) in a1.iter_mut().zip(atk) {
                *x += tkr * v;
            }
        }
        let (mut sum_aw, mut sum_wa) = (0.0, 0.0);
        for (c, &a1) in a1.iter().enumerate() {
            sum_aw += (a1 * lam[c % 3]).abs();
            sum_wa += (lam[r % 3] * a1).abs();
        }
        rows_aw = rows_aw.max(sum_aw);
        rows_wa = rows_wa.max(sum_wa);
    }
    rows_aw.min(rows_wa)
}

/// The 8 nodal displacements of a hex, gathered from the model's `u`.
#[inline(always)]
pub(crate) fn gather8(conn: &[u32; 8], u: &[[f64; 3]]) -> [[f64; 3]; 8] {
    let mut ue = [[0.0; 3]; 8];
    for a in 0..8 {
        ue[a] = u[conn[a] as usize];
    }
    ue
}

/// Energies of a configuration.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Energies {
    /// Total strain energy (including the hourglass energy) [J].
    pub strain: f64,
    /// Hourglass-control energy ½ k uᵀγγᵀu [J].
    pub hourglass: f64,
}

impl Energies {
    /// The sum of per-block energies (in block order, so a model's total is reproducible).
    pub fn total(parts: &[Energies]) -> Energies {
        parts.iter().fold(Energies::default(), |a, b| Energies {
            strain: a.strain + b.strain,
            hourglass: a.hourglass + b.hourglass,
        })
    }
}

/// The connectivity of one block, by cell kind (for checks that need only the cells).
#[derive(Debug, Clone, Copy)]
pub enum Cells<'a> {
    /// Hexes whose stiffness is integrated at the 2×2×2 Gauss points (hex8_full).
    Hex8(&'a [[u32; 8]]),
    /// Hexes with one-point kinematics (the stiffness follows the centre's F: hex8_ps).
    Hex8Centre(&'a [[u32; 8]]),
    Tet4(&'a [[u32; 4]]),
}

impl Cells<'_> {
    pub fn len(&self) -> usize {
        match self {
            Cells::Hex8(c) | Cells::Hex8Centre(c) => c.len(),
            Cells::Tet4(c) => c.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A formulation's element kernel: its per-element precomputed data and the loops over a chunk
/// of elements, generic over the material so that each (formulation, material) pair is
/// monomorphised. [`ElementBlock`] holds the data and runs these per chunk; nothing here is
/// called per element through a dynamic dispatch. A new formulation is one file with one
/// `impl Kernel` and one arm in [`Block::new`].
pub trait Kernel: std::fmt::Debug + Clone + Send + Sync + 'static {
    /// Node indices of one element ([u32; NODES]).
    type Conn: Copy + Default + AsRef<[u32]> + AsMut<[u32]> + Send + Sync + std::fmt::Debug + 'static;
    /// Per-element precomputed data (Total Lagrangian: constant over the run).
    type Pre: Copy + Send + Sync + std::fmt::Debug + 'static;
    /// Nodes per element.
    const NODES: usize;
    /// What a failed precomputation measured, for the diagnostic.
    const QUANTITY: &'static str;
    /// The reordering that fixes a mirrored element.
    const MIRROR_FIX: &'static str;
    /// Whether [`Kernel::current_bounds`] gives a current-configuration eigenvalue bound.
    const CURRENT_BOUND: bool = false;
    /// f64 values per element of the bound's reference-configuration part, which the block
    /// computes once ([`Kernel::bound_constants`]) and hands to [`Kernel::current_bounds`].
    const BOUND_CONSTANTS: usize = 0;

    fn formulation(&self) -> Formulation;
    /// Precompute one element from its reference node coordinates (`x.len() == NODES`), or the
    /// offending value and whether the node order is mirrored.
    fn precompute(&self, x: &[[f64; 3]], elastic: &Elastic) -> std::result::Result<Self::Pre, (f64, bool)>;
    /// Reference volume V0 of an element.
    fn volume(pre: &Self::Pre) -> f64;
    /// Element forces of a chunk into `out` (NODES slots per element); `first` is the global
    /// index of the chunk's first element, `nodal` the model's nodal average (empty unless
    /// [`Kernel::nodal_average`]). Implementations are `#[inline(always)]`: the block layer
    /// compiles each into its non-inlined per-chunk functions ([`chunk_forces`]).
    #[allow(clippy::too_many_arguments)]
    fn forces<M: Material>(
        &self,
        mat: M,
        conn: &[Self::Conn],
        pre: &[Self::Pre],
        first: usize,
        u: &[[f64; 3]],
        nodal: &[f64],
        out: &mut [[f64; 3]],
    ) -> ElementCheck;
    /// [`Kernel::forces`] as the AVX2 per-chunk function runs it: the same results, bit for bit.
    /// The default is `forces` itself (compiled there with 4-wide vectors); a kernel the
    /// compiler does not vectorise well overrides it with explicit vector code.
    ///
    /// # Safety
    /// Only called when the CPU has AVX2 ([`wide_vectors`]).
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn forces_avx2<M: Material>(
        &self,
        mat: M,
        conn: &[Self::Conn],
        pre: &[Self::Pre],
        first: usize,
        u: &[[f64; 3]],
        nodal: &[f64],
        out: &mut [[f64; 3]],
    ) -> ElementCheck {
        self.forces(mat, conn, pre, first, u, nodal, out)
    }
    /// Strain (and hourglass) energy of a range of elements.
    fn energies<M: Material>(
        &self,
        mat: M,
        elastic: &Elastic,
        conn: &[Self::Conn],
        pre: &[Self::Pre],
        u: &[[f64; 3]],
        nodal: &[f64],
    ) -> Energies;
    /// Characteristic length L_e with Δt_e = L_e / c.
    fn critical_length(&self, pre: &Self::Pre, elastic: &Elastic) -> f64;
    /// Reference eigenvalue bound coefficient k_e (see [`ElementOps::eigenvalue_bound_coefficients`]).
    fn eigenvalue_bound(&self, pre: &Self::Pre, elastic: &Elastic) -> f64;
    /// One element's constants of the current bound (`out.len() == BOUND_CONSTANTS`).
    fn bound_constants(&self, _pre: &Self::Pre, _out: &mut [f64]) {}
    /// Current-configuration bound coefficients of a chunk (only if [`Kernel::CURRENT_BOUND`]);
    /// `constants`: the chunk's [`Kernel::bound_constants`], `BOUND_CONSTANTS` per element.
    fn current_bounds<M: Material>(
        &self,
        _mat: M,
        _conn: &[Self::Conn],
        _pre: &[Self::Pre],
        _constants: &[f64],
        _u: &[[f64; 3]],
        _out: &mut [f64],
    ) {
    }
    /// J and von Mises stress of one element, for output.
    fn element_field<M: Material>(&self, mat: M, conn: &Self::Conn, pre: &Self::Pre, u: &[[f64; 3]]) -> (f64, f64);
    /// The model-level nodal average the forces need (ANP, IANP), if any.
    fn nodal_average(&self) -> Option<tet4::Volumetric> {
        None
    }
    /// Pass 1 of the averaged formulations for a chunk: each element's V0 J or V0 p(J).
    fn volumetric_values<M: Material>(
        &self,
        _mat: M,
        _conn: &[Self::Conn],
        _pre: &[Self::Pre],
        _u: &[[f64; 3]],
        _out: &mut [f64],
    ) {
    }
    /// The hourglass-control coefficient κ_HG of a formulation with hourglass modes, or None.
    fn hourglass_kappa(&self) -> Option<f64> {
        None
    }
    /// The element's stiffness ∂f/∂u at its local displacements `ue`, row-major (3·NODES)²
    /// into `k`, where the formulation has a closed form: Some(false) where a value is not
    /// finite. None: no closed form (the block layer forms it by differences of the forces).
    fn stiffness<M: Material>(&self, _mat: M, _pre: &Self::Pre, _ue: &[[f64; 3]], _k: &mut [f64]) -> Option<bool> {
        None
    }
    /// The block's connectivity by cell kind.
    fn cells(conn: &[Self::Conn]) -> Cells<'_>;
    /// For a formulation whose integration points do not see a fold at a corner (hex8_full):
    /// the smallest corner Jacobian of the block in `u` and its local element (usize::MAX if
    /// the block is empty). None: no corner check (the formulation's own checks suffice).
    fn corner_jacobian(&self, _nodes: &[[f64; 3]], _conn: &[Self::Conn], _u: &[[f64; 3]]) -> Option<(f64, usize)> {
        None
    }
    /// The energy the hourglass modes of `u` would store under hourglass control κ (see
    /// [`ElementOps::hourglass_energy_at`]); 0 for formulations without hourglass modes.
    fn hourglass_energy_at(
        &self,
        _elastic: &Elastic,
        _conn: &[Self::Conn],
        _pre: &[Self::Pre],
        _u: &[[f64; 3]],
        _kappa: f64,
    ) -> f64 {
        0.0
    }
}

/// One element block: a formulation's kernel `K` with one material `M`, the block's
/// connectivity and precomputed data, held once.
#[derive(Debug, Clone)]
pub struct ElementBlock<K: Kernel, M: Material> {
    pub name: String,
    pub kernel: K,
    pub material: M,
    /// The material as assigned (law and elastic constants).
    pub spec: MaterialSpec,
    pub conn: Vec<K::Conn>,
    pub pre: Vec<K::Pre>,
    /// Global index of the first element (elements are numbered block after block).
    pub first_element: usize,
    /// [`Kernel::bound_constants`] of every element, built on the first bound re-check (DR,
    /// TLED's Δt re-check) and kept: constant over a Total Lagrangian run.
    bound_constants: std::sync::OnceLock<Vec<f64>>,
}

impl<K: Kernel, M: Material> ElementBlock<K, M> {
    /// Precompute a block from flat connectivity (`K::NODES` node indices per cell);
    /// `first_element` numbers its elements globally for diagnostics.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        kernel: K,
        material: M,
        spec: MaterialSpec,
        name: &str,
        nodes: &[[f64; 3]],
        conn: &[usize],
        first_element: usize,
        ids: crate::mesh::FileIds<'_>,
    ) -> crate::error::Result<Self> {
        let conn: Vec<K::Conn> = conn
            .chunks(K::NODES)
            .map(|c| {
                let mut k = K::Conn::default();
                for (a, &n) in k.as_mut().iter_mut().zip(c) {
                    *a = n as u32;
                }
                k
            })
            .collect();
        let pre = precompute_block(name, nodes, &conn, first_element, ids, K::QUANTITY, K::MIRROR_FIX, |x| {
            kernel.precompute(x, &spec.elastic)
        })?;
        Ok(ElementBlock {
            name: name.to_string(),
            kernel,
            material,
            spec,
            conn,
            pre,
            first_element,
            bound_constants: std::sync::OnceLock::new(),
        })
    }

    pub fn len(&self) -> usize {
        self.conn.len()
    }
    pub fn is_empty(&self) -> bool {
        self.conn.is_empty()
    }
    fn range(&self, ci: usize) -> std::ops::Range<usize> {
        ci * CHUNK..((ci + 1) * CHUNK).min(self.len())
    }
    /// Characteristic length of element `e` (Δt_e = L_e / c).
    pub fn critical_length(&self, e: usize) -> f64 {
        self.kernel.critical_length(&self.pre[e], &self.spec.elastic)
    }
}

/// What the model and the integrators ask of a block, whatever its formulation and material:
/// one dynamic dispatch per block per call, monomorphised loops inside.
pub trait ElementOps: std::fmt::Debug + Send + Sync {
    fn formulation(&self) -> Formulation;
    fn name(&self) -> &str;
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn nodes_per_element(&self) -> usize;
    /// Global index of this block's first element.
    fn first_element(&self) -> usize;
    /// Node indices of local element `e`.
    fn element_nodes(&self, e: usize) -> &[u32];
    /// Reference volume V0 of local element `e`.
    fn element_volume(&self, e: usize) -> f64;
    /// Σ V0 of the block's elements.
    fn reference_volume(&self) -> f64 {
        (0..self.len()).map(|e| self.element_volume(e)).sum()
    }
    fn material(&self) -> &MaterialSpec;
    /// The model-level nodal average this block's forces need (ANP: volume ratios, IANP:
    /// pressures), or None (no averaging pass).
    fn nodal_average(&self) -> Option<tet4::Volumetric>;
    /// Pass 1 of the averaged formulations: each element's V0 J (ANP) or V0 p(J) (IANP) into
    /// `out` (len = len()); nothing for blocks without a nodal average.
    fn volumetric_values_into(&self, u: &[[f64; 3]], out: &mut [f64]);
    /// Write per-element nodal forces into `slots` (len = len() × nodes_per_element()).
    /// `nodal` is the model's nodal average for blocks with [`ElementOps::nodal_average`] (one
    /// value per node, from [`crate::model::Model::nodal_averages_into`]); empty for the others.
    /// `chunk_checks` is scratch of `num_chunks()` entries.
    fn forces_into(
        &self,
        u: &[[f64; 3]],
        nodal: &[f64],
        slots: &mut [[f64; 3]],
        chunk_checks: &mut [ElementCheck],
    ) -> ElementCheck;
    fn num_chunks(&self) -> usize {
        self.len().div_ceil(CHUNK)
    }
    /// Strain (and hourglass) energy; `nodal` as for [`ElementOps::forces_into`].
    fn energies(&self, u: &[[f64; 3]], nodal: &[f64]) -> Energies;
    /// Add each element's lumped mass ρ V0 / nodes to its nodes.
    fn accumulate_mass(&self, mass: &mut [f64]);
    /// Add each element's lumped mass with a per-element density `density[e]` to its nodes.
    fn accumulate_mass_with_density(&self, density: &[f64], mass: &mut [f64]);
    /// Smallest element critical time step L_e / c_e and its global element index.
    fn critical_dt(&self) -> (f64, usize);
    /// Dynamic relaxation: per element (`out.len() == len()`), the coefficient k_e such that the
    /// largest eigenvalue of the element's stiffness against its lumped mass with density ρ_e is
    /// at most k_e / ρ_e, in the reference configuration. DR sets ρ_e = k_e / Am so that every
    /// element bound equals Am (the assembled maximum is bounded by the largest element one).
    /// A block without a bound of its own can use [`eigenvalue_bound_from_critical_dt`] with its
    /// per-element Courant step. Blocks that couple elements (nodal averaging) must bound the
    /// coupled stiffness instead.
    fn eigenvalue_bound_coefficients(&self, out: &mut [f64]);
    /// As [`ElementOps::eigenvalue_bound_coefficients`], in the configuration `u` (the tangent
    /// stiffness there), for DR's re-check as elements deform. Returns false if the block has
    /// no current-configuration bound and wrote the reference one (DR's growth watchdog then
    /// remains the only guard for that block).
    fn current_eigenvalue_bound_coefficients(&self, u: &[[f64; 3]], out: &mut [f64]) -> bool;
    /// Per-element J and von Mises stress for output.
    fn element_fields_into(&self, u: &[[f64; 3]], j: &mut [f64], von_mises: &mut [f64]);
    /// κ_HG of a formulation with hourglass control (hex8_ui), None for the others.
    fn hourglass_kappa(&self) -> Option<f64>;
    /// True for a formulation with hourglass modes whose control is off (κ_HG = 0).
    fn hourglass_control_off(&self) -> bool {
        self.hourglass_kappa() == Some(0.0)
    }
    /// The energy Σ ½ k(κ) Σ_α |q_α|² the hourglass modes of `u` would store under hourglass
    /// control κ, whatever the block's own κ_HG: with control off it measures the hourglass
    /// content of a result (diagnostics). 0 without hourglass modes.
    fn hourglass_energy_at(&self, u: &[[f64; 3]], kappa: f64) -> f64;
    /// Bytes of connectivity and precomputed data per element (what the force pass streams).
    fn bytes_per_element(&self) -> usize;
    /// The block's connectivity by cell kind.
    fn cells(&self) -> Cells<'_>;
    /// See [`Kernel::corner_jacobian`]: the smallest corner Jacobian in `u` and its local
    /// element, for the formulations that need a corner check; None for the others.
    fn corner_jacobian(&self, nodes: &[[f64; 3]], u: &[[f64; 3]]) -> Option<(f64, usize)>;
    /// Tangent stiffness K_e = ∂f_e/∂u_e of local element `e` in the configuration `u`, row-major
    /// `(3·NODES)²` into `k` (row and column 3a + i: node a, component i): the kernel's closed
    /// form where it has one ([`Kernel::stiffness`]: hex8_full), else forward differences
    /// of the element's own forces, symmetrised (the forces of these formulations are the gradient
    /// of an energy, so the exact tangent is symmetric). False, with `k` untouched, for a block
    /// whose forces need a model-level nodal average (ANP, IANP, VANP: the element alone has no
    /// stiffness) or for a state where a perturbed force is not finite. The static Newton solver
    /// ([`crate::integrator::newton`]) assembles these.
    fn element_stiffness(&self, e: usize, u: &[[f64; 3]], k: &mut [f64]) -> bool;
    /// The concrete block, for code that needs its layout (the GPU backend's upload).
    fn as_any(&self) -> &dyn std::any::Any;
    fn clone_box(&self) -> Box<dyn ElementOps>;
}

impl<K: Kernel, M: Material + std::fmt::Debug> ElementOps for ElementBlock<K, M> {
    fn formulation(&self) -> Formulation {
        self.kernel.formulation()
    }
    fn name(&self) -> &str {
        &self.name
    }
    fn len(&self) -> usize {
        self.conn.len()
    }
    fn nodes_per_element(&self) -> usize {
        K::NODES
    }
    fn first_element(&self) -> usize {
        self.first_element
    }
    fn element_nodes(&self, e: usize) -> &[u32] {
        self.conn[e].as_ref()
    }
    fn element_volume(&self, e: usize) -> f64 {
        K::volume(&self.pre[e])
    }
    fn reference_volume(&self) -> f64 {
        self.pre.iter().map(K::volume).sum()
    }
    fn material(&self) -> &MaterialSpec {
        &self.spec
    }
    fn nodal_average(&self) -> Option<tet4::Volumetric> {
        self.kernel.nodal_average()
    }
    fn volumetric_values_into(&self, u: &[[f64; 3]], out: &mut [f64]) {
        if self.kernel.nodal_average().is_none() {
            return;
        }
        debug_assert_eq!(out.len(), self.len());
        let wide = wide_vectors();
        for_chunks(self.len(), out, 1, |ci, o| {
            let r = self.range(ci);
            chunk_volumetric_values(&self.kernel, self.material, &self.conn[r.clone()], &self.pre[r], u, o, wide)
        });
    }
    fn forces_into(
        &self,
        u: &[[f64; 3]],
        nodal: &[f64],
        slots: &mut [[f64; 3]],
        chunk_checks: &mut [ElementCheck],
    ) -> ElementCheck {
        debug_assert_eq!(slots.len(), K::NODES * self.len());
        debug_assert!(
            self.kernel.nodal_average().is_none() || nodal.len() == u.len(),
            "averaged blocks need the nodal average"
        );
        let wide = wide_vectors();
        let run = |ci: usize, out: &mut [[f64; 3]]| {
            let r = self.range(ci);
            let first = self.first_element + r.start;
            let (conn, pre) = (&self.conn[r.clone()], &self.pre[r]);
            chunk_forces(&self.kernel, self.material, conn, pre, first, u, nodal, out, wide)
        };
        chunked_forces(self.len(), K::NODES, slots, chunk_checks, run)
    }
    fn energies(&self, u: &[[f64; 3]], nodal: &[f64]) -> Energies {
        self.kernel.energies(self.material, &self.spec.elastic, &self.conn, &self.pre, u, nodal)
    }
    fn accumulate_mass(&self, mass: &mut [f64]) {
        let rho = self.spec.elastic.density;
        let share = 1.0 / K::NODES as f64;
        for (c, p) in self.conn.iter().zip(&self.pre) {
            for &n in c.as_ref() {
                mass[n as usize] += rho * K::volume(p) * share;
            }
        }
    }
    fn accumulate_mass_with_density(&self, density: &[f64], mass: &mut [f64]) {
        let share = 1.0 / K::NODES as f64;
        for ((c, p), &rho) in self.conn.iter().zip(&self.pre).zip(density) {
            for &n in c.as_ref() {
                mass[n as usize] += rho * K::volume(p) * share;
            }
        }
    }
    fn critical_dt(&self) -> (f64, usize) {
        let c = self.spec.elastic.wave_speed();
        (0..self.len())
            .map(|e| (self.critical_length(e) / c, self.first_element + e))
            .fold((f64::INFINITY, usize::MAX), |a, b| if b.0 < a.0 { b } else { a })
    }
    fn eigenvalue_bound_coefficients(&self, out: &mut [f64]) {
        for (k, p) in out.iter_mut().zip(&self.pre) {
            *k = self.kernel.eigenvalue_bound(p, &self.spec.elastic);
        }
    }
    fn current_eigenvalue_bound_coefficients(&self, u: &[[f64; 3]], out: &mut [f64]) -> bool {
        if !K::CURRENT_BOUND {
            self.eigenvalue_bound_coefficients(out);
            return false;
        }
        let nc = K::BOUND_CONSTANTS;
        let constants = self.bound_constants.get_or_init(|| {
            let mut c = vec![0.0; nc * self.len()];
            if nc > 0 {
                for (p, ce) in self.pre.iter().zip(c.chunks_exact_mut(nc)) {
                    self.kernel.bound_constants(p, ce);
                }
            }
            c
        });
        for_chunks(self.len(), out, 1, |ci, o| {
            let r = self.range(ci);
            let c = &constants[nc * r.start..nc * r.end];
            self.kernel.current_bounds(self.material, &self.conn[r.clone()], &self.pre[r], c, u, o)
        });
        true
    }
    fn element_stiffness(&self, e: usize, u: &[[f64; 3]], k: &mut [f64]) -> bool {
        if self.kernel.nodal_average().is_some() {
            return false;
        }
        let n = 3 * K::NODES;
        debug_assert_eq!(k.len(), n * n);
        let mut ul = [[0.0f64; 3]; 8];
        for (a, &g) in self.conn[e].as_ref().iter().enumerate() {
            ul[a] = u[g as usize];
        }
        if let Some(ok) = self.kernel.stiffness(self.material, &self.pre[e], &ul[..K::NODES], k) {
            return ok;
        }
        // The element alone: local node numbers 0..NODES over the local copy of its displacements.
        let mut conn = K::Conn::default();
        for (a, c) in conn.as_mut().iter_mut().enumerate() {
            *c = a as u32;
        }
        let mut fp = [[0.0f64; 3]; 8];
        let mut fm = [[0.0f64; 3]; 8];
        // Forward differences, step 1e-7 of the element's size (V0^(1/3)): truncation and
        // round-off both ~1e-8 of the force scale, so Newton converges quadratically to ~1e-8
        // relative and at a rate ~1e-8 per iteration below; half the force calls of central ones.
        let h = 1e-7 * K::volume(&self.pre[e]).cbrt();
        let (pre, first) = (std::slice::from_ref(&self.pre[e]), self.first_element + e);
        let conn = std::slice::from_ref(&conn);
        let m = K::NODES;
        if !self.kernel.forces(self.material, conn, pre, first, &ul[..m], &[], &mut fm[..m]).finite {
            return false;
        }
        for col in 0..n {
            let (b, j) = (col / 3, col % 3);
            let keep = ul[b][j];
            ul[b][j] = keep + h;
            let cp = self.kernel.forces(self.material, conn, pre, first, &ul[..m], &[], &mut fp[..m]);
            ul[b][j] = keep;
            if !cp.finite {
                return false;
            }
            for a in 0..m {
                for i in 0..3 {
                    k[(3 * a + i) * n + col] = (fp[a][i] - fm[a][i]) / h;
                }
            }
        }
        for r in 0..n {
            for c in r + 1..n {
                let s = 0.5 * (k[r * n + c] + k[c * n + r]);
                k[r * n + c] = s;
                k[c * n + r] = s;
            }
        }
        true
    }
    fn element_fields_into(&self, u: &[[f64; 3]], j: &mut [f64], von_mises: &mut [f64]) {
        for (e, (c, p)) in self.conn.iter().zip(&self.pre).enumerate() {
            (j[e], von_mises[e]) = self.kernel.element_field(self.material, c, p, u);
        }
    }
    fn hourglass_kappa(&self) -> Option<f64> {
        self.kernel.hourglass_kappa()
    }
    fn hourglass_energy_at(&self, u: &[[f64; 3]], kappa: f64) -> f64 {
        self.kernel.hourglass_energy_at(&self.spec.elastic, &self.conn, &self.pre, u, kappa)
    }
    fn bytes_per_element(&self) -> usize {
        std::mem::size_of::<K::Conn>() + std::mem::size_of::<K::Pre>()
    }
    fn cells(&self) -> Cells<'_> {
        K::cells(&self.conn)
    }
    fn corner_jacobian(&self, nodes: &[[f64; 3]], u: &[[f64; 3]]) -> Option<(f64, usize)> {
        self.kernel.corner_jacobian(nodes, &self.conn, u)
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
    fn clone_box(&self) -> Box<dyn ElementOps> {
        Box::new(self.clone())
    }
}

static WIDE_VECTORS: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

/// Allow (the default) or forbid the force kernels' wide-vector (AVX2) versions. Both give
/// bit-identical results (the same operations in the same order, no fused multiply-add): the
/// switch is for the benchmark's side-by-side timing and for tests.
pub fn set_wide_vectors(enabled: bool) {
    WIDE_VECTORS.store(enabled, std::sync::atomic::Ordering::Relaxed);
}

/// Whether the force kernels run their wide-vector versions: allowed and the CPU has AVX2.
pub fn wide_vectors() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        WIDE_VECTORS.load(std::sync::atomic::Ordering::Relaxed) && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The per-chunk force function: one non-inlined function per (kernel, material), called by
/// both the serial and the parallel path (a kernel inlined into the rayon closure was measured to
/// make 2 threads slower than 1), with the kernel inlined into it. With `wide` it runs
/// [`Kernel::forces_avx2`] compiled for AVX2 (four f64 per vector; explicit vector code for
/// hex8_ui); without it, the portable build (SSE2, two f64 per vector).
#[inline(never)]
#[allow(clippy::too_many_arguments)]
pub fn chunk_forces<K: Kernel, M: Material>(
    kernel: &K,
    mat: M,
    conn: &[K::Conn],
    pre: &[K::Pre],
    first: usize,
    u: &[[f64; 3]],
    nodal: &[f64],
    out: &mut [[f64; 3]],
    wide: bool,
) -> ElementCheck {
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: `wide` is only true when the CPU has AVX2 (`wide_vectors`).
        return unsafe { chunk_forces_avx2(kernel, mat, conn, pre, first, u, nodal, out) };
    }
    let _ = wide;
    kernel.forces(mat, conn, pre, first, u, nodal, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline(never)]
#[allow(clippy::too_many_arguments)]
unsafe fn chunk_forces_avx2<K: Kernel, M: Material>(
    kernel: &K,
    mat: M,
    conn: &[K::Conn],
    pre: &[K::Pre],
    first: usize,
    u: &[[f64; 3]],
    nodal: &[f64],
    out: &mut [[f64; 3]],
) -> ElementCheck {
    // SAFETY: as in `chunk_forces`.
    unsafe { kernel.forces_avx2(mat, conn, pre, first, u, nodal, out) }
}

/// [`chunk_forces`] for pass 1 of the averaged formulations.
#[inline(never)]
fn chunk_volumetric_values<K: Kernel, M: Material>(
    kernel: &K,
    mat: M,
    conn: &[K::Conn],
    pre: &[K::Pre],
    u: &[[f64; 3]],
    out: &mut [f64],
    wide: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: as in `chunk_forces`.
        return unsafe { chunk_volumetric_values_avx2(kernel, mat, conn, pre, u, out) };
    }
    let _ = wide;
    kernel.volumetric_values(mat, conn, pre, u, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline(never)]
unsafe fn chunk_volumetric_values_avx2<K: Kernel, M: Material>(
    kernel: &K,
    mat: M,
    conn: &[K::Conn],
    pre: &[K::Pre],
    u: &[[f64; 3]],
    out: &mut [f64],
) {
    kernel.volumetric_values(mat, conn, pre, u, out)
}

/// One element block of any formulation and material (see [`ElementOps`] for what it does).
#[derive(Debug)]
pub struct Block(Box<dyn ElementOps>);

impl Clone for Block {
    fn clone(&self) -> Self {
        Block(self.0.clone_box())
    }
}

impl std::ops::Deref for Block {
    type Target = dyn ElementOps;
    fn deref(&self) -> &Self::Target {
        &*self.0
    }
}

/// Instantiate `ElementBlock<K, M>` for the law's material type: the one place a material law
/// is matched (a new material is one type, one `impl Material` and one arm here).
fn build<K: Kernel>(
    kernel: K,
    name: &str,
    nodes: &[[f64; 3]],
    conn: &[usize],
    spec: MaterialSpec,
    first_element: usize,
    ids: crate::mesh::FileIds<'_>,
) -> crate::error::Result<Block> {
    fn boxed<K: Kernel, M: Material + std::fmt::Debug>(
        b: crate::error::Result<ElementBlock<K, M>>,
    ) -> crate::error::Result<Block> {
        b.map(|b| Block(Box::new(b)))
    }
    match spec.law {
        MaterialLaw::NeoHookean(m) => boxed(ElementBlock::new(kernel, m, spec, name, nodes, conn, first_element, ids)),
        MaterialLaw::StVenantKirchhoff(m) => {
            boxed(ElementBlock::new(kernel, m, spec, name, nodes, conn, first_element, ids))
        }
    }
}

impl Block {
    /// Precompute a block of `formulation` from flat connectivity (`cell_kind().nodes_per_cell()`
    /// node indices per cell). `hourglass_kappa` is used by hex8_ui only; `first_element` numbers
    /// the elements globally for diagnostics, and `ids` holds the mesh file's ids of the cells and
    /// nodes (`FileIds::default()`: none), which its errors name. The registry of formulations:
    /// one arm each.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        formulation: Formulation,
        name: &str,
        nodes: &[[f64; 3]],
        conn: &[usize],
        material: MaterialSpec,
        hourglass_kappa: f64,
        first_element: usize,
        ids: crate::mesh::FileIds<'_>,
    ) -> crate::error::Result<Block> {
        let (m, first) = (material, first_element);
        match formulation {
            Formulation::Hex8Ui => build(hex8::Hex8Ui { kappa_hg: hourglass_kappa }, name, nodes, conn, m, first, ids),
            Formulation::Hex8Full => build(hex8_full::Hex8Full, name, nodes, conn, m, first, ids),
            Formulation::Hex8Ps => build(hex8_ps::Hex8Ps::new(&m.elastic), name, nodes, conn, m, first, ids),
            Formulation::Tet4 | Formulation::Tet4Anp | Formulation::Tet4Ianp | Formulation::Tet4Vanp => {
                let volumetric = formulation.volumetric().expect("tet formulations have a volumetric treatment");
                build(tet4::Tet4 { volumetric }, name, nodes, conn, m, first, ids)
            }
        }
    }

    /// All cells of the formulation's kind in `mesh` as one block (element numbering from 0).
    pub fn from_mesh(
        formulation: Formulation,
        name: &str,
        mesh: &crate::mesh::Mesh,
        material: MaterialSpec,
        hourglass_kappa: f64,
    ) -> crate::error::Result<Block> {
        let kind = formulation.cell_kind();
        let conn: Vec<usize> =
            mesh.blocks.iter().filter(|b| b.kind == kind).flat_map(|b| b.conn.iter().copied()).collect();
        Block::new(formulation, name, &mesh.nodes, &conn, material, hourglass_kappa, 0, crate::mesh::FileIds::default())
    }

    /// The concrete block, if it is `ElementBlock<K, M>`.
    pub fn downcast<K: Kernel, M: Material>(&self) -> Option<&ElementBlock<K, M>> {
        self.0.as_any().downcast_ref()
    }
}

/// Precompute every element of a block. `pre(x)` returns the element's data from its reference
/// node coordinates, or, for an inverted or degenerate element, the offending value and whether
/// the node order is mirrored. Each bad element gets a diagnostic naming it, its block and nodes,
/// `quantity` and the value, with `mirror_fix` as the hint when mirrored; at most 20 are listed.
/// `ids` (the mesh file's ids of the block's cells and of the nodes, or none) name the elements
/// and their nodes as the file does.
#[allow(clippy::too_many_arguments)]
pub fn precompute_block<C: AsRef<[u32]>, P>(
    name: &str,
    nodes: &[[f64; 3]],
    conn: &[C],
    first_element: usize,
    ids: crate::mesh::FileIds<'_>,
    quantity: &str,
    mirror_fix: &str,
    pre: impl Fn(&[[f64; 3]]) -> std::result::Result<P, (f64, bool)>,
) -> crate::error::Result<Vec<P>> {
    let mut out = Vec::with_capacity(conn.len());
    let mut errors = Vec::new();
    let mut x = Vec::new();
    for (e, c) in conn.iter().enumerate() {
        let c = c.as_ref();
        x.clear();
        x.extend(c.iter().map(|&n| nodes[n as usize]));
        match pre(&x) {
            Ok(p) => out.push(p),
            Err((value, mirrored)) => {
                let mut d = crate::error::Diagnostic::new(format!(
                    "{} (block '{name}', nodes {:?}) has a non-positive {quantity} = {value:.3e}: it is inverted or degenerate",
                    crate::mesh::element_name(ids.elements.get(e).copied(), first_element + e),
                    ids.nodes_of(c)
                ))
                .at(format!("element_sets.{name}"));
                if mirrored {
                    d = d.hint(format!("the node order is mirrored: {mirror_fix}"));
                }
                errors.push(d);
                if errors.len() >= 20 {
                    break;
                }
            }
        }
    }
    if errors.is_empty() {
        Ok(out)
    } else {
        Err(crate::error::Error { diagnostics: errors })
    }
}

/// The reordering fix for a mirrored hexahedron.
pub const HEX8_MIRROR_FIX: &str =
    "swap nodes 1↔3 and 5↔7 (VTK hexahedron order: bottom face counter-clockwise seen from the top face)";

/// Elements per parallel work item: large enough to amortise scheduling, small enough to balance.
pub const CHUNK: usize = 512;

/// Run `body(chunk index, that chunk's part of out)` over the CHUNK-element chunks of a block of
/// `len` elements with `per_element` entries of `out` each: in parallel when there are several
/// chunks and threads, serially otherwise (waking rayon's workers costs more than a small block's
/// work). Deterministic: each chunk writes only its own part.
pub fn for_chunks<T: Send>(len: usize, out: &mut [T], per_element: usize, body: impl Fn(usize, &mut [T]) + Sync) {
    use rayon::prelude::*;
    if rayon::current_num_threads() == 1 || len <= CHUNK {
        for (ci, o) in out.chunks_mut(per_element * CHUNK).enumerate() {
            body(ci, o);
        }
    } else {
        out.par_chunks_mut(per_element * CHUNK).enumerate().for_each(|(ci, o)| body(ci, o));
    }
}

/// [`for_chunks`] for force kernels: `kernel(chunk index, its slots)` returns the chunk's element
/// check, kept in `chunk_checks` (scratch, one per chunk) and merged in chunk order.
pub fn chunked_forces(
    len: usize,
    nodes_per_element: usize,
    slots: &mut [[f64; 3]],
    chunk_checks: &mut [ElementCheck],
    kernel: impl Fn(usize, &mut [[f64; 3]]) -> ElementCheck + Sync,
) -> ElementCheck {
    use rayon::prelude::*;
    let stride = nodes_per_element * CHUNK;
    if rayon::current_num_threads() == 1 || len <= CHUNK {
        for (ci, (out, chk)) in slots.chunks_mut(stride).zip(chunk_checks.iter_mut()).enumerate() {
            *chk = kernel(ci, out);
        }
    } else {
        slots
            .par_chunks_mut(stride)
            .zip(chunk_checks.par_iter_mut())
            .enumerate()
            .for_each(|(ci, (out, chk))| *chk = kernel(ci, out));
    }
    chunk_checks.iter().fold(ElementCheck::NONE, |a, &b| a.merge(b))
}

/// Eigenvalue bound coefficient k_e (see [`Block::eigenvalue_bound_coefficients`]) from an
/// element's own critical time step Δt_e = 2/ω_e at its physical density ρ: the lumped-mass
/// eigenvalues scale as 1/ρ, so λ_max^e = ω_e² = 4/Δt_e² at ρ gives k_e = 4 ρ / Δt_e².
pub fn eigenvalue_bound_from_critical_dt(dt_e: f64, density: f64) -> f64 {
    4.0 * density / (dt_e * dt_e)
}

#[cfg(test)]
mod tests {
    /// The row-at-a-time point_bound gives the entry-by-entry triple loop's value bit for bit
    /// (each entry's products are summed in the same order), on pseudo-random tensors.
    #[test]
    fn point_bound_matches_the_entry_by_entry_sums_bit_for_bit() {
        fn reference(a: &[[f64; 9]; 9], t: &[[f64; 9]; 9], lam: &[f64; 3]) -> f64 {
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
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..200 {
            let a: [[f64; 9]; 9] = std::array::from_fn(|_| std::array::from_fn(|_| 1e4 * next()));
            let q = nalgebra::Rotation3::from_euler_angles(3.0 * next(), 3.0 * next(), 3.0 * next()).into_inner();
            let t = super::kron(&q);
            let lam = [1e3 * next().abs(), 1e3 * next().abs(), 1e3 * next().abs()];
            let (got, want) = (super::point_bound(&a, &t, &lam), reference(&a, &t, &lam));
            assert_eq!(got.to_bits(), want.to_bits(), "{got:e} vs {want:e}");
        }
    }
}
