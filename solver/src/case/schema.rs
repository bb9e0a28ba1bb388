//! The case-file schema (TOML), as typed serde structures. Every field, unit and default is
//! documented in `cases/README.md`; keep the two in step. Unknown keys are rejected.

use std::collections::BTreeMap;

use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaseFile {
    /// Case name (default: the case folder's name).
    pub name: Option<String>,
    #[serde(default)]
    pub description: String,
    pub mesh: MeshSpec,
    pub materials: BTreeMap<String, MaterialSpec>,
    pub element_sets: Vec<ElementSetSpec>,
    #[serde(default)]
    pub node_sets: BTreeMap<String, NodeSetSpec>,
    #[serde(default)]
    pub boundary: BTreeMap<String, BoundarySpec>,
    pub solver: SolverSpec,
    #[serde(default)]
    pub output: OutputSpec,
    /// Frictionless contact with a rigid master surface (absent: no contact code runs).
    pub contact: Option<ContactSpec>,
    /// Named variants: each is a table of overrides merged into the case (plus a description).
    #[serde(default)]
    pub scenes: BTreeMap<String, toml::Table>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum MeshSpec {
    /// Structured box of hex8 cells.
    Box {
        #[serde(default)]
        origin: [f64; 3],
        size: [f64; 3],
        cells: [usize; 3],
        /// Split each hex into 6 tets.
        #[serde(default)]
        tetrahedra: bool,
    },
    /// Structured all-hex ellipsoid centred at the origin ("cube-sphere" core and shell,
    /// `mesh::generate::ellipsoid_hex8`), with the node set "surface" (its outer nodes).
    Ellipsoid {
        /// Semi-axes (a, b, c) along x, y, z [m], each > 0.
        semi_axes: [f64; 3],
        /// Cells along an edge of the core block (default 10; range [1, 200]).
        #[serde(default = "default_n_core")]
        n_core: usize,
        /// Cell layers between the core and the surface (default 2; range [1, 100]).
        #[serde(default = "default_n_shell")]
        n_shell: usize,
    },
    /// A mesh file (.msh v4 or .vtu), relative to the case file.
    File {
        path: String,
        /// Multiply coordinates by this (e.g. 0.001 for a mesh in mm).
        #[serde(default = "one")]
        scale: f64,
    },
}

fn one() -> f64 {
    1.0
}
fn default_n_core() -> usize {
    10
}
fn default_n_shell() -> usize {
    2
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MaterialModel {
    NeoHookean,
    /// St Venant–Kirchhoff ("linear elastic" in TL form).
    Svk,
}

impl MaterialModel {
    /// The name as written in a case file.
    pub fn name(self) -> &'static str {
        match self {
            MaterialModel::NeoHookean => "neo_hookean",
            MaterialModel::Svk => "svk",
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    pub model: MaterialModel,
    /// E [Pa].
    pub youngs_modulus: f64,
    /// ν [-].
    pub poisson_ratio: f64,
    /// ρ [kg/m³].
    pub density: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElementSetSpec {
    pub name: String,
    pub material: String,
    pub formulation: String,
    /// Which cells: "all" (default), or a selector table.
    #[serde(default)]
    pub cells: CellSelector,
}

#[derive(Debug, Clone, Deserialize, Default)]
#[serde(untagged)]
pub enum CellSelector {
    #[default]
    #[serde(skip)]
    Default,
    All(AllKeyword),
    Select(CellSelect),
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AllKeyword {
    All,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellSelect {
    /// Cells whose tag (Gmsh physical group / VTU "tag" cell data) is one of these.
    pub tags: Option<Vec<i32>>,
    /// Cells of the mesh file's named volume physical group.
    pub tag_name: Option<String>,
    /// Cells whose centroid lies in this box.
    #[serde(rename = "box")]
    pub bbox: Option<BoxSpec>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlaneSpec {
    pub axis: Axis,
    pub value: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

/// A node set: the nodes meeting every criterion given (intersection), or the one node
/// `nearest` a point.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeSetSpec {
    pub plane: Option<PlaneSpec>,
    #[serde(rename = "box")]
    pub bbox: Option<BoxSpec>,
    /// A node set of the mesh file, by name.
    pub mesh_set: Option<String>,
    /// Nodes by index (0-based, as in result.vtu).
    pub ids: Option<Vec<usize>>,
    /// The one node nearest this point [m]; it must lie within `tolerance` of it. Not combined
    /// with the other criteria.
    pub nearest: Option<[f64; 3]>,
    /// Geometric tolerance [m] for plane, box and nearest (default 1e-6 × bounding-box diagonal).
    pub tolerance: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CurveKind {
    Smooth345,
    Linear,
    Constant,
}

impl CurveKind {
    /// The name as written in a case file.
    pub fn name(self) -> &'static str {
        match self {
            CurveKind::Smooth345 => "smooth345",
            CurveKind::Linear => "linear",
            CurveKind::Constant => "constant",
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum BoundarySpec {
    /// u = 0 on the given DOFs.
    Fixed {
        set: String,
        #[serde(default = "all_dofs")]
        dofs: Vec<Axis>,
    },
    /// u = value · s(t/duration) on the given DOFs.
    Displacement {
        set: String,
        /// Final displacement [m], all three components (a non-zero component not in `dofs` is
        /// an error).
        value: [f64; 3],
        #[serde(default = "all_dofs")]
        dofs: Vec<Axis>,
        #[serde(default = "default_curve")]
        curve: CurveKind,
        /// Loading time T [s]: TLED: required for smooth345 and linear; DR: optional pseudo
        /// time (the load is given in iterations, `solver.load_iterations`; durations only set
        /// the curves' relative lengths). Not allowed with `constant`.
        duration: Option<f64>,
    },
}

fn all_dofs() -> Vec<Axis> {
    vec![Axis::X, Axis::Y, Axis::Z]
}
fn default_curve() -> CurveKind {
    CurveKind::Smooth345
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolverKind {
    /// Explicit dynamics (time-accurate).
    Tled,
    /// Adaptive dynamic relaxation (steady state).
    Dr,
    /// Static equilibrium by Newton's method with a sparse direct solve (no contact, no nodal
    /// averaging; `integrator::newton`).
    Newton,
}

impl SolverKind {
    /// The name as written in a case file.
    pub fn name(self) -> &'static str {
        match self {
            SolverKind::Tled => "tled",
            SolverKind::Dr => "dr",
            SolverKind::Newton => "newton",
        }
    }
    /// A solver of the static equilibrium (DR, Newton): load curves are pseudo time.
    pub fn is_static(self) -> bool {
        self != SolverKind::Tled
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverSpec {
    #[serde(rename = "type")]
    pub kind: SolverKind,
    /// End time [s] (TLED: required, > 0; not used by DR).
    pub end_time: Option<f64>,
    /// Δt = dt_safety × Δt_cr (default 0.9 when `dt` is not given).
    pub dt_safety: Option<f64>,
    /// Explicit Δt [s] (instead of dt_safety).
    pub dt: Option<f64>,
    /// Mass-proportional damping α [1/s] (default 0).
    #[serde(default)]
    pub damping: f64,
    /// Hourglass control κ_HG for hex8_ui element sets (default 0.075; 0 turns it off).
    #[serde(default = "default_kappa")]
    pub hourglass_kappa: f64,
    /// Accept Δt > Δt_cr (stability studies); the run is watched and stopped on blow-up.
    #[serde(default)]
    pub allow_unstable_dt: bool,
    /// Energy-balance check interval [steps] (default 100).
    #[serde(default = "default_check")]
    pub check_every: usize,
    /// TLED: uniform mass scaling factor f on Δt_cr (nodal masses × f²; default 1: off;
    /// range [1, 1000]).
    pub mass_scaling: Option<f64>,
    // Dynamic relaxation (type = "dr") only; the defaults are in `DrParams::default` and
    // applied by the validation, which rejects these fields for TLED.
    /// DR: ε, the absolute error estimate to reach [m] (default 1e-5; range (0, 1]).
    pub tolerance: Option<f64>,
    /// DR: iteration limit; reaching it ends the run as "not_converged" (default 100000;
    /// range [1, 1e9]).
    pub max_iterations: Option<usize>,
    /// DR: iterations over which the prescribed displacements follow their curves (the curves'
    /// durations are pseudo time, scaled so the longest ends at this iteration; default 500;
    /// range [0, max_iterations)).
    pub load_iterations: Option<usize>,
    /// DR: A0 estimate, fixed-point refresh and Am re-check interval N [iterations] (default
    /// 100; range [10, 100000]).
    pub refresh_every: Option<usize>,
    /// DR: a fixed A0 [1/s²] (the fixed-parameter variant; must lie in (0, Am), Am is in the
    /// summary); absent: A0 adaptive by the Rayleigh quotient.
    pub a0: Option<f64>,
    /// DR: ζ of the corrected spectral radius ρ∞ = ρc + ζ(1 − ρc) (default 0.2; range [0, 1)).
    pub zeta: Option<f64>,
    /// DR: consecutive iterations the estimate must stay below ε (default 10; range [1, 1e6]).
    pub hold_iterations: Option<usize>,
    /// DR: hold the answer mirror-symmetric about the mesh's mid-plane normal to this axis
    /// ("x", "y" or "z"; `model::Mirror`): the mesh and the prescribed displacements must be
    /// mirror-symmetric. Keeps DR on a symmetric branch that round-off would otherwise leave
    /// (a column compressed past buckling). Default: not imposed.
    pub mirror_symmetry: Option<Axis>,
    /// Newton: initial number of equal load increments, each halved on failure (default 1;
    /// range [1, 100000]). Newton also takes `tolerance` (the estimated distance to the
    /// solution [m], default 1e-5) and `max_iterations` (per increment, default 30).
    pub increments: Option<usize>,
}

fn default_kappa() -> f64 {
    crate::element::hex8::DEFAULT_KAPPA_HG
}
fn default_check() -> usize {
    100
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Node sets whose reaction resultants are reported (default: every set with a
    /// displacement or fixed boundary condition).
    pub reactions: Option<Vec<String>>,
    /// Energy history sample interval [steps] (0: only at the checks).
    #[serde(default)]
    pub history_every: usize,
    /// Encoding of the result `.vtu` files: "binary" (raw appended, the default), "zlib"
    /// (the same, compressed) or "ascii" (validated into [`crate::case::OutputSettings`]).
    #[serde(default)]
    pub format: OutputFormat,
    /// TLED: also write the state every N steps as `result_NNNN.vtu`, indexed with their
    /// times in `result.pvd` (0: only the final `result.vtu`); not with `solver.type = "dr"`.
    #[serde(default)]
    pub every: usize,
}

/// `output.format`: how result files encode their arrays.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutputFormat {
    Ascii,
    #[default]
    Binary,
    Zlib,
}

/// `[contact]`: frictionless contact of a node set with a rigid triangulated surface.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactSpec {
    /// The node set (of `[node_sets]`) whose nodes are the slave nodes.
    pub slave: String,
    /// "inside": the body lies inside the closed master; "outside": outside it / on the side
    /// its normals point to.
    pub side: ContactSideSpec,
    /// Allow an open master surface (a plane); otherwise an open surface is an error.
    #[serde(default)]
    pub open: bool,
    /// Residual penetration allowed after correction [m] (default 1e-6).
    pub tolerance: Option<f64>,
    /// Accept slave nodes that start inside the master by more than the tolerance (the first
    /// step snaps them onto it); otherwise that is an input error naming the deepest node.
    #[serde(default)]
    pub resolve_initial_penetration: bool,
    pub master: MasterSpec,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactSideSpec {
    Inside,
    Outside,
}

pub const DEFAULT_CONTACT_TOLERANCE: f64 = 1e-6;

#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum MasterSpec {
    /// A triangulated ellipsoid (cube sphere, `divisions` cells along each cube-face edge).
    Ellipsoid { center: [f64; 3], semi_axes: [f64; 3], divisions: usize },
    /// An STL file, relative to the case file.
    Stl { file: String },
    /// The boundary faces of a volume mesh file (.msh v4 or .vtu), relative to the case file.
    Mesh { file: String },
}
