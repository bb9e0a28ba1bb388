//! Element blocks: one block per (formulation, material), each with its own Total Lagrangian
//! precomputation and a monomorphised force kernel. Blocks write per-element nodal forces into
//! "slots" (one 3-vector per element node); the model gathers the slots per node through an
//! incidence list, so the assembly has no atomics and is bit-for-bit independent of threads.
//! Formulations: [`hex8`] (hex8_ui), [`hex8_full`], [`hex8_ps`], [`tet4`] (tet4, tet4_anp, tet4_ianp); the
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

/// One element block.
#[derive(Debug, Clone)]
pub enum Block {
    Hex8Ui(hex8::Hex8UiBlock),
    Hex8Full(hex8_full::Hex8FullBlock),
    Hex8Ps(hex8_ps::Hex8PsBlock),
    /// tet4, tet4_anp, tet4_ianp and tet4_vanp (by [`tet4::Tet4Block::volumetric`]).
    Tet4(tet4::Tet4Block),
}

impl Block {
    /// Precompute a block of `formulation` from flat connectivity (`cell_kind().nodes_per_cell()`
    /// node indices per cell). `hourglass_kappa` is used by hex8_ui only; `first_element` numbers
    /// the elements globally for diagnostics.
    pub fn new(
        formulation: Formulation,
        name: &str,
        nodes: &[[f64; 3]],
        conn: &[usize],
        material: MaterialSpec,
        hourglass_kappa: f64,
        first_element: usize,
    ) -> crate::error::Result<Block> {
        fn cells<const N: usize>(conn: &[usize]) -> Vec<[u32; N]> {
            conn.chunks(N).map(|c| std::array::from_fn(|a| c[a] as u32)).collect()
        }
        match formulation {
            Formulation::Hex8Ui => {
                hex8::Hex8UiBlock::new(name, nodes, cells(conn), material, hourglass_kappa, first_element)
                    .map(Block::Hex8Ui)
            }
            Formulation::Hex8Full => {
                hex8_full::Hex8FullBlock::new(name, nodes, cells(conn), material, first_element).map(Block::Hex8Full)
            }
            Formulation::Hex8Ps => {
                hex8_ps::Hex8PsBlock::new(name, nodes, cells(conn), material, first_element).map(Block::Hex8Ps)
            }
            Formulation::Tet4 | Formulation::Tet4Anp | Formulation::Tet4Ianp | Formulation::Tet4Vanp => {
                let v = formulation.volumetric().expect("tet formulations have a volumetric treatment");
                tet4::Tet4Block::new(name, nodes, cells(conn), material, v, first_element).map(Block::Tet4)
            }
        }
    }
    pub fn formulation(&self) -> Formulation {
        match self {
            Block::Hex8Ui(_) => Formulation::Hex8Ui,
            Block::Hex8Full(_) => Formulation::Hex8Full,
            Block::Hex8Ps(_) => Formulation::Hex8Ps,
            Block::Tet4(b) => match b.volumetric {
                tet4::Volumetric::Element => Formulation::Tet4,
                tet4::Volumetric::NodalVolume => Formulation::Tet4Anp,
                tet4::Volumetric::NodalPressure => Formulation::Tet4Ianp,
                tet4::Volumetric::NodalStrain => Formulation::Tet4Vanp,
            },
        }
    }
    /// The model-level nodal average this block's forces need (ANP: volume ratios, IANP:
    /// pressures), or None (no averaging pass).
    pub fn nodal_average(&self) -> Option<tet4::Volumetric> {
        match self {
            Block::Tet4(b) if b.volumetric != tet4::Volumetric::Element => Some(b.volumetric),
            _ => None,
        }
    }
    /// Pass 1 of the averaged formulations: each element's V0 J (ANP) or V0 p(J) (IANP) into
    /// `out` (len = len()); nothing for blocks without a nodal average.
    pub fn volumetric_values_into(&self, u: &[[f64; 3]], out: &mut [f64]) {
        if let Block::Tet4(b) = self {
            b.volumetric_values_into(u, out)
        }
    }
    pub fn name(&self) -> &str {
        match self {
            Block::Hex8Ui(b) => &b.name,
            Block::Hex8Full(b) => &b.name,
            Block::Hex8Ps(b) => &b.name,
            Block::Tet4(b) => &b.name,
        }
    }
    pub fn len(&self) -> usize {
        match self {
            Block::Hex8Ui(b) => b.len(),
            Block::Hex8Full(b) => b.len(),
            Block::Hex8Ps(b) => b.len(),
            Block::Tet4(b) => b.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn nodes_per_element(&self) -> usize {
        match self {
            Block::Hex8Ui(_) | Block::Hex8Full(_) | Block::Hex8Ps(_) => 8,
            Block::Tet4(_) => 4,
        }
    }
    /// Global index of this block's first element.
    pub fn first_element(&self) -> usize {
        match self {
            Block::Hex8Ui(b) => b.first_element,
            Block::Hex8Full(b) => b.first_element,
            Block::Hex8Ps(b) => b.first_element,
            Block::Tet4(b) => b.first_element,
        }
    }
    /// Node indices of local element `e`.
    pub fn element_nodes(&self, e: usize) -> &[u32] {
        match self {
            Block::Hex8Ui(b) => &b.conn[e],
            Block::Hex8Full(b) => &b.conn[e],
            Block::Hex8Ps(b) => &b.conn[e],
            Block::Tet4(b) => &b.conn[e],
        }
    }
    /// Write per-element nodal forces into `slots` (len = len() × nodes_per_element()).
    /// `nodal` is the model's nodal average for blocks with [`Block::nodal_average`] (one value
    /// per node, from [`crate::model::Model::nodal_averages_into`]); empty for the others.
    pub fn forces_into(
        &self,
        u: &[[f64; 3]],
        nodal: &[f64],
        slots: &mut [[f64; 3]],
        chunk_checks: &mut [ElementCheck],
    ) -> ElementCheck {
        match self {
            Block::Hex8Ui(b) => b.forces_into(u, slots, chunk_checks),
            Block::Hex8Full(b) => b.forces_into(u, slots, chunk_checks),
            Block::Hex8Ps(b) => b.forces_into(u, slots, chunk_checks),
            Block::Tet4(b) => b.forces_into(u, nodal, slots, chunk_checks),
        }
    }
    pub fn num_chunks(&self) -> usize {
        self.len().div_ceil(CHUNK)
    }
    /// Strain (and hourglass) energy; `nodal` as for [`Block::forces_into`].
    pub fn energies(&self, u: &[[f64; 3]], nodal: &[f64]) -> Energies {
        match self {
            Block::Hex8Ui(b) => b.energies(u),
            Block::Hex8Full(b) => b.energies(u),
            Block::Hex8Ps(b) => b.energies(u),
            Block::Tet4(b) => b.energies(u, nodal),
        }
    }
    /// Add each element's lumped mass to its nodes.
    pub fn accumulate_mass(&self, mass: &mut [f64]) {
        match self {
            Block::Hex8Ui(b) => b.accumulate_mass(mass),
            Block::Hex8Full(b) => b.accumulate_mass(mass),
            Block::Hex8Ps(b) => b.accumulate_mass(mass),
            Block::Tet4(b) => b.accumulate_mass(mass),
        }
    }
    /// Critical time step of each element (its own, from L_e / c_e), with the minimum.
    pub fn critical_dt(&self) -> (f64, usize) {
        match self {
            Block::Hex8Ui(b) => b.critical_dt(),
            Block::Hex8Full(b) => b.critical_dt(),
            Block::Hex8Ps(b) => b.critical_dt(),
            Block::Tet4(b) => b.critical_dt(),
        }
    }
    /// Dynamic relaxation: per element (`out.len() == len()`), the coefficient k_e such that the
    /// largest eigenvalue of the element's stiffness against its lumped mass with density ρ_e is
    /// at most k_e / ρ_e, in the reference configuration. DR sets ρ_e = k_e / Am so that every
    /// element bound equals Am (the assembled maximum is bounded by the largest element one).
    /// A block without a bound of its own can use [`eigenvalue_bound_from_critical_dt`] with its
    /// per-element Courant step. Blocks that couple elements (nodal averaging) must bound the
    /// coupled stiffness instead.
    pub fn eigenvalue_bound_coefficients(&self, out: &mut [f64]) {
        match self {
            Block::Hex8Ui(b) => b.eigenvalue_bound_coefficients(out),
            Block::Hex8Full(b) => b.eigenvalue_bound_coefficients(out),
            Block::Hex8Ps(b) => b.eigenvalue_bound_coefficients(out),
            Block::Tet4(b) => b.eigenvalue_bound_coefficients(out),
        }
    }
    /// As [`Block::eigenvalue_bound_coefficients`], in the configuration `u` (the tangent
    /// stiffness there), for DR's re-check as elements deform. Returns false if the block has
    /// no current-configuration bound and wrote the reference one (DR's growth watchdog then
    /// remains the only guard for that block).
    pub fn current_eigenvalue_bound_coefficients(&self, u: &[[f64; 3]], out: &mut [f64]) -> bool {
        match self {
            Block::Hex8Ui(b) => {
                b.current_eigenvalue_bound_coefficients(u, out);
                true
            }
            Block::Hex8Full(_) | Block::Hex8Ps(_) | Block::Tet4(_) => {
                self.eigenvalue_bound_coefficients(out);
                false
            }
        }
    }
    /// Add each element's lumped mass with a per-element density `density[e]` to its nodes.
    pub fn accumulate_mass_with_density(&self, density: &[f64], mass: &mut [f64]) {
        match self {
            Block::Hex8Ui(b) => b.accumulate_mass_with_density(density, mass),
            Block::Hex8Full(b) => b.accumulate_mass_with_density(density, mass),
            Block::Hex8Ps(b) => b.accumulate_mass_with_density(density, mass),
            Block::Tet4(b) => b.accumulate_mass_with_density(density, mass),
        }
    }
    /// Per-element J and von Mises stress for output.
    pub fn element_fields_into(&self, u: &[[f64; 3]], j: &mut [f64], von_mises: &mut [f64]) {
        match self {
            Block::Hex8Ui(b) => b.element_fields_into(u, j, von_mises),
            Block::Hex8Full(b) => b.element_fields_into(u, j, von_mises),
            Block::Hex8Ps(b) => b.element_fields_into(u, j, von_mises),
            Block::Tet4(b) => b.element_fields_into(u, j, von_mises),
        }
    }
    /// Σ V0 of the block's elements.
    pub fn reference_volume(&self) -> f64 {
        match self {
            Block::Hex8Ui(b) => b.pre.iter().map(|p| p.v0).sum(),
            Block::Hex8Full(b) => b.pre.iter().map(|p| p.v0).sum(),
            Block::Hex8Ps(b) => b.pre.iter().map(|p| p.v0).sum(),
            Block::Tet4(b) => b.pre.iter().map(|p| p.v0).sum(),
        }
    }
    pub fn material(&self) -> &MaterialSpec {
        match self {
            Block::Hex8Ui(b) => &b.material,
            Block::Hex8Full(b) => &b.material,
            Block::Hex8Ps(b) => &b.material,
            Block::Tet4(b) => &b.material,
        }
    }
}

/// Precompute every element of a block. `pre(x)` returns the element's data from its reference
/// node coordinates, or, for an inverted or degenerate element, the offending value and whether
/// the node order is mirrored. Each bad element gets a diagnostic naming it, its block and nodes,
/// `quantity` and the value, with `mirror_fix` as the hint when mirrored; at most 20 are listed.
pub fn precompute_block<const N: usize, P>(
    name: &str,
    nodes: &[[f64; 3]],
    conn: &[[u32; N]],
    first_element: usize,
    quantity: &str,
    mirror_fix: &str,
    pre: impl Fn(&[[f64; 3]; N]) -> std::result::Result<P, (f64, bool)>,
) -> crate::error::Result<Vec<P>> {
    let mut out = Vec::with_capacity(conn.len());
    let mut errors = Vec::new();
    for (e, c) in conn.iter().enumerate() {
        let x: [[f64; 3]; N] = std::array::from_fn(|a| nodes[c[a] as usize]);
        match pre(&x) {
            Ok(p) => out.push(p),
            Err((value, mirrored)) => {
                let mut d = crate::error::Diagnostic::new(format!(
                    "element {} (block '{name}', nodes {:?}) has a non-positive {quantity} = {value:.3e}: it is inverted or degenerate",
                    first_element + e,
                    c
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
