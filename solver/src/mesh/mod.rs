//! Meshes: nodes, cell blocks and named node sets, generators and file readers/writers.
//!
//! Node ordering conventions (VTK's): hex8 nodes 0-3 counter-clockwise on the bottom face
//! (ζ = −1), 4-7 above them; tet4 nodes 0-2 counter-clockwise seen from node 3. Reference
//! (natural) coordinates of hex8 node a are `HEX8_NATURAL[a]`.

pub mod generate;
pub mod msh;
pub mod stl;
pub mod vtu;

use std::collections::BTreeMap;

/// Cell types the solver knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CellKind {
    Hex8,
    Tet4,
}

impl CellKind {
    pub fn nodes_per_cell(self) -> usize {
        match self {
            CellKind::Hex8 => 8,
            CellKind::Tet4 => 4,
        }
    }
    /// VTK cell type id.
    pub fn vtk_id(self) -> u8 {
        match self {
            CellKind::Hex8 => 12,
            CellKind::Tet4 => 10,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            CellKind::Hex8 => "hex8",
            CellKind::Tet4 => "tet4",
        }
    }
}

/// Natural coordinates (ξ, η, ζ) of the hex8 nodes in VTK order.
pub const HEX8_NATURAL: [[f64; 3]; 8] = [
    [-1.0, -1.0, -1.0],
    [1.0, -1.0, -1.0],
    [1.0, 1.0, -1.0],
    [-1.0, 1.0, -1.0],
    [-1.0, -1.0, 1.0],
    [1.0, -1.0, 1.0],
    [1.0, 1.0, 1.0],
    [-1.0, 1.0, 1.0],
];

/// A block of cells of one kind. `tag` is the physical group (Gmsh) or the `block`/`tag`
/// cell-data value (VTU) of each cell, so element sets can be selected by tag.
#[derive(Debug, Clone, PartialEq)]
pub struct CellBlock {
    pub kind: CellKind,
    /// Flattened connectivity, `kind.nodes_per_cell()` node indices (0-based) per cell.
    pub conn: Vec<usize>,
    /// One tag per cell (0 when the file has none).
    pub tags: Vec<i32>,
    /// The mesh file's own id of each cell (Gmsh: the element tag; VTU: the 0-based cell index
    /// in the file, kept only where the blocks do not hold the cells in file order), so that
    /// messages name cells as the file and ParaView do. Empty where the cells are numbered from
    /// 0 in block order (generated meshes, most VTU files).
    pub ids: Vec<u64>,
}

impl CellBlock {
    pub fn len(&self) -> usize {
        self.conn.len() / self.kind.nodes_per_cell()
    }
    pub fn is_empty(&self) -> bool {
        self.conn.is_empty()
    }
    pub fn cell(&self, i: usize) -> &[usize] {
        let n = self.kind.nodes_per_cell();
        &self.conn[i * n..(i + 1) * n]
    }
    /// How messages name cell `i`: `hex8 cell 123 (the mesh file's id)`, or `hex8 cell 5
    /// (0-based)` without file ids.
    pub fn cell_label(&self, i: usize) -> String {
        match self.ids.get(i) {
            Some(id) => format!("{} cell {id} (the mesh file's id)", self.kind.name()),
            None => format!("{} cell {i} (0-based)", self.kind.name()),
        }
    }
}

/// A volume mesh with named node sets (from the file's physical groups or point data).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub nodes: Vec<[f64; 3]>,
    pub blocks: Vec<CellBlock>,
    /// Named node sets, sorted node indices.
    pub node_sets: BTreeMap<String, Vec<usize>>,
    /// Names of cell tags (Gmsh physical names of volume groups), tag -> name.
    pub tag_names: BTreeMap<i32, String>,
    /// The mesh file's own id of each node where it differs from the 0-based node index (Gmsh
    /// node tags); empty otherwise (generated meshes, VTU).
    pub node_ids: Vec<u64>,
}

impl Mesh {
    pub fn num_nodes(&self) -> usize {
        self.nodes.len()
    }
    pub fn num_cells(&self) -> usize {
        self.blocks.iter().map(|b| b.len()).sum()
    }
    /// How messages name node `i`: by the file's tag where the file has one.
    pub fn node_label(&self, i: usize) -> String {
        node_label(&self.node_ids, i)
    }
    /// Nodes of a cell as the file names them (its node tags where it has them).
    pub fn file_nodes(&self, cell: &[usize]) -> Vec<u64> {
        cell.iter().map(|&n| file_node(&self.node_ids, n)).collect()
    }
    /// Axis-aligned bounding box (min, max).
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        bounds(&self.nodes)
    }
}

/// Axis-aligned bounding box (min, max) of points.
pub fn bounds(points: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for x in points {
        for d in 0..3 {
            lo[d] = lo[d].min(x[d]);
            hi[d] = hi[d].max(x[d]);
        }
    }
    (lo, hi)
}

/// Read a volume mesh by its file extension (`.msh`: Gmsh, `.vtu`: VTK XML, any case). An
/// extension it does not know (or none) is `Err` with the words to say about it.
pub fn read_by_extension(path: &std::path::Path) -> std::result::Result<crate::error::Result<Mesh>, String> {
    match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("msh") => Ok(msh::read_msh(path)),
        Some("vtu") => Ok(vtu::read_vtu(path)),
        Some(other) => Err(format!("unsupported mesh format '.{other}' (use .msh v4 or .vtu)")),
        None => Err(
            "the file name has no extension, so its format is unknown (name it .msh for Gmsh v4 or .vtu for VTK XML)"
                .into(),
        ),
    }
}

/// The mesh file's own ids of a block's cells and of the mesh's nodes, where it has them (empty
/// slices: none; the solver's 0-based numbering is then the only one).
#[derive(Debug, Clone, Copy, Default)]
pub struct FileIds<'a> {
    pub elements: &'a [u64],
    pub nodes: &'a [u64],
}

impl FileIds<'_> {
    /// An element's nodes as the file names them: its node tags, or the 0-based indices.
    pub fn nodes_of(&self, conn: &[u32]) -> Vec<u64> {
        conn.iter().map(|&n| file_node(self.nodes, n as usize)).collect()
    }
}

/// Node `n` as the file names it: its tag in `ids`, or `n` itself without file ids.
fn file_node(ids: &[u64], n: usize) -> u64 {
    ids.get(n).copied().unwrap_or(n as u64)
}

/// Node `i` named for a user: `node 17` (0-based) without file ids, `node tag 18 (index 17)`
/// with them.
pub fn node_label(ids: &[u64], i: usize) -> String {
    match ids.get(i) {
        Some(id) => format!("node tag {id} (0-based index {i})"),
        None => format!("node {i} (0-based)"),
    }
}

/// Element `e` named for a user: `element 17` (0-based, the solver's order) without file ids,
/// `mesh-file element 123 (solver index 17)` with them.
pub fn element_label(ids: &[u64], e: usize) -> String {
    element_name(ids.get(e).copied(), e)
}

/// Element `e` (the solver's index) with the mesh file's id `id`, if it has one.
pub fn element_name(id: Option<u64>, e: usize) -> String {
    match id {
        Some(id) if id != e as u64 => format!("mesh-file element {id} (solver index {e})"),
        _ => format!("element {e}"),
    }
}
