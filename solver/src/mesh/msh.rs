//! Gmsh MSH reader: format 4.1 (ASCII and binary, through `mshio`) and the older 2.2 ASCII.
//!
//! What is read:
//! * `$MeshFormat` (version 4.1, ASCII or binary, or 2.x ASCII: other versions and binary
//!   2.x are rejected naming the version / file type found),
//! * `$PhysicalNames` (names of physical groups; read here, `mshio` skips them),
//! * `$Entities` (4.1: which physical groups each point/curve/surface/volume belongs to),
//! * `$Nodes` (arbitrary positive node tags, mapped to 0-based indices in order of appearance),
//! * `$Elements`.
//!
//! Every other section (`$NodeData`, `$Periodic`, ...) is skipped.
//!
//! MSH 4.1 is parsed by the `mshio` crate and validated here; MSH 2.2 is parsed here, since
//! `mshio` reads only 4.1. `mshio` limits: parametric nodes are refused, and when the node
//! tags are contiguous (max − min = count − 1) it does not keep them, so node k of the file
//! has tag min + k (as Gmsh and meshio write them). `mshio` indexes and subtracts unchecked
//! on some malformed headers: such a panic is caught and reported as a malformed file.
//!
//! Conventions:
//! * Gmsh types 5 (hex8) and 4 (tet4) become volume [`CellBlock`]s, one block per
//!   [`CellKind`] in order of first appearance, concatenating all entities. Their node order is
//!   the same in Gmsh and VTK, so connectivity is copied unchanged. Other volume types
//!   (tet10, hex27, prism, pyramid, ...) are an error.
//! * A cell's tag is the **first physical tag of its entity, or 0** when the entity is in no
//!   physical group (MSH 2.2: the element's first tag, the physical one).
//! * Every physical group that has elements (of any dimension: points, lines, triangles,
//!   quads, and also volume groups) gives a node set of the sorted unique nodes of its
//!   elements, named by `$PhysicalNames`, or `physical_<dim>_<tag>` when unnamed. Groups of
//!   different dimensions with the same name are merged into one set.
//! * Named volume (dimension 3) physical groups also give `tag_names[tag] = name`.
//! * All nodes of the file are kept, also those no volume cell uses.
//! * The file's node tags and element tags are kept ([`Mesh::node_ids`], [`CellBlock::ids`]),
//!   so that messages name nodes and elements as the file does.
//!
//! Robustness: the 2.2 parser works on whitespace-separated tokens with line numbers, never
//! panics, checks every count against the input that is left before trusting it, and
//! preallocates at most a bounded amount, so that it can be fed arbitrary bytes. Errors
//! name the file and the line (ASCII) or byte offset (binary) and the value.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use super::{CellBlock, CellKind, Mesh};
use crate::error::{Diagnostic, Error, Result};

/// Read a Gmsh MSH file (4.1 ASCII or binary, 2.2 ASCII). See the module documentation.
pub fn read_msh(path: &Path) -> Result<Mesh> {
    let bytes =
        std::fs::read(path).map_err(|e| Diagnostic::new(format!("cannot read mesh file: {e}")).in_file(path))?;
    parse_msh(&bytes, path)
}

/// Parse the bytes of a Gmsh MSH file; `file` is only used in error messages.
pub fn parse_msh(bytes: &[u8], file: &Path) -> Result<Mesh> {
    // A lossy conversion keeps the ASCII sections of a binary file readable.
    let text = String::from_utf8_lossy(bytes);
    Parser::new(&text, file).run(bytes)
}

/// Most elements any single preallocation reserves room for; larger inputs grow normally.
const MAX_PREALLOC: usize = 1 << 20;

/// Supported MSH format families.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Version {
    V41,
    V2,
}

/// A Gmsh element type: name, dimension, number of nodes.
fn gmsh_type(t: i64) -> Option<(&'static str, i32, usize)> {
    Some(match t {
        1 => ("line2", 1, 2),
        2 => ("tri3", 2, 3),
        3 => ("quad4", 2, 4),
        4 => ("tet4", 3, 4),
        5 => ("hex8", 3, 8),
        6 => ("prism6", 3, 6),
        7 => ("pyramid5", 3, 5),
        8 => ("line3", 1, 3),
        9 => ("tri6", 2, 6),
        10 => ("quad9", 2, 9),
        11 => ("tet10", 3, 10),
        12 => ("hex27", 3, 27),
        13 => ("prism18", 3, 18),
        14 => ("pyramid14", 3, 14),
        15 => ("point", 0, 1),
        16 => ("quad8", 2, 8),
        17 => ("hex20", 3, 20),
        18 => ("prism15", 3, 15),
        19 => ("pyramid13", 3, 13),
        20 => ("tri9", 2, 9),
        21 => ("tri10", 2, 10),
        22 => ("tri12", 2, 12),
        23 => ("tri15", 2, 15),
        24 => ("tri15i", 2, 15),
        25 => ("tri21", 2, 21),
        26 => ("line4", 1, 4),
        27 => ("line5", 1, 5),
        28 => ("line6", 1, 6),
        29 => ("tet20", 3, 20),
        30 => ("tet35", 3, 35),
        31 => ("tet56", 3, 56),
        36 => ("quad16", 2, 16),
        37 => ("quad25", 2, 25),
        92 => ("hex64", 3, 64),
        93 => ("hex125", 3, 125),
        _ => return None,
    })
}

/// A token and the (1-based) line it starts on.
#[derive(Debug, Clone, Copy)]
struct Tok<'a> {
    s: &'a str,
    line: usize,
}

/// Quote a token for an error message, shortened so that garbage input gives short messages.
fn show(s: &str) -> String {
    const MAX: usize = 40;
    if s.chars().count() <= MAX {
        format!("'{s}'")
    } else {
        let short: String = s.chars().take(MAX).collect();
        format!("'{short}...'")
    }
}

/// Volume cells being collected for one kind.
struct BlockBuilder {
    kind: CellKind,
    conn: Vec<usize>,
    tags: Vec<i32>,
    /// The file's element tag of each cell.
    ids: Vec<u64>,
}

struct Parser<'a> {
    text: &'a str,
    file: &'a Path,
    pos: usize,
    line: usize,
    version: Option<Version>,
    /// `$MeshFormat` file-type: 0 ASCII, 1 binary.
    binary: bool,
    /// (dim, tag) -> name.
    names: BTreeMap<(i32, i32), String>,
    nodes: Vec<[f64; 3]>,
    node_index: HashMap<u64, usize>,
    /// The file's tag of each node, in node order.
    node_tags: Vec<u64>,
    have_nodes: bool,
    have_elements: bool,
    blocks: Vec<BlockBuilder>,
    /// (dim, physical tag) -> node indices (unsorted, with repeats).
    groups: BTreeMap<(i32, i32), Vec<usize>>,
}

impl<'a> Parser<'a> {
    fn new(text: &'a str, file: &'a Path) -> Self {
        Parser {
            text,
            file,
            pos: 0,
            line: 1,
            version: None,
            binary: false,
            names: BTreeMap::new(),
            nodes: Vec::new(),
            node_index: HashMap::new(),
            node_tags: Vec::new(),
            have_nodes: false,
            have_elements: false,
            blocks: Vec::new(),
            groups: BTreeMap::new(),
        }
    }

    // ---------------------------------------------------------------- diagnostics

    fn err_at(&self, line: usize, msg: impl Into<String>) -> Error {
        Diagnostic::new(msg).in_file(self.file).at_line(line).into()
    }

    // ---------------------------------------------------------------- lexer

    fn skip_ws(&mut self) {
        let bytes = self.text.as_bytes();
        while let Some(&b) = bytes.get(self.pos) {
            if !b.is_ascii_whitespace() {
                break;
            }
            if b == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
    }

    /// Next whitespace-separated token. Token boundaries are ASCII whitespace, so slicing
    /// there is always on a UTF-8 character boundary.
    fn next_tok(&mut self) -> Option<Tok<'a>> {
        self.skip_ws();
        let bytes = self.text.as_bytes();
        let start = self.pos;
        while let Some(&b) = bytes.get(self.pos) {
            if b.is_ascii_whitespace() {
                break;
            }
            self.pos += 1;
        }
        if self.pos == start {
            return None;
        }
        Some(Tok { s: self.text.get(start..self.pos)?, line: self.line })
    }

    /// Bytes of input not yet consumed (used to bound counts read from the file).
    fn remaining(&self) -> usize {
        self.text.len().saturating_sub(self.pos)
    }

    fn expect_tok(&mut self, what: &str) -> Result<Tok<'a>> {
        match self.next_tok() {
            Some(t) => Ok(t),
            None => Err(self.err_at(self.line, format!("unexpected end of file, expected {what}"))),
        }
    }

    /// A token that must not be a section marker: hitting `$EndNodes` while reading a node
    /// means the count in the section header is wrong, which deserves its own message.
    fn data_tok(&mut self, what: &str) -> Result<Tok<'a>> {
        let t = self.expect_tok(what)?;
        if t.s.starts_with('$') {
            return Err(self.err_at(
                t.line,
                format!(
                    "expected {what}, found section marker {} (a count in the section header is too large?)",
                    show(t.s)
                ),
            ));
        }
        Ok(t)
    }

    fn int(&mut self, what: &str) -> Result<(i64, usize)> {
        let t = self.data_tok(what)?;
        match t.s.parse::<i64>() {
            Ok(v) => Ok((v, t.line)),
            Err(_) => Err(self.err_at(t.line, format!("expected {what} (an integer), found {}", show(t.s)))),
        }
    }

    fn i32(&mut self, what: &str) -> Result<(i32, usize)> {
        let (v, line) = self.int(what)?;
        let v = i32::try_from(v).map_err(|_| self.err_at(line, format!("{what} {v} is out of range")))?;
        Ok((v, line))
    }

    fn dim(&mut self, what: &str) -> Result<(i32, usize)> {
        let (v, line) = self.int(what)?;
        if !(0..=3).contains(&v) {
            return Err(self.err_at(line, format!("{what} must be 0, 1, 2 or 3, found {v}")));
        }
        Ok((v as i32, line))
    }

    /// A count of items that each need at least `min_bytes` bytes of the remaining input.
    fn count(&mut self, what: &str, min_bytes: usize) -> Result<(usize, usize)> {
        let t = self.data_tok(what)?;
        let v: usize = t.s.parse().map_err(|_| {
            self.err_at(t.line, format!("expected {what} (a non-negative integer), found {}", show(t.s)))
        })?;
        let fits = self.remaining() / min_bytes.max(1) + 1;
        if v > fits {
            return Err(self.err_at(
                t.line,
                format!("{what} is {v}, but the {} bytes left in the file cannot hold that many", self.remaining()),
            ));
        }
        Ok((v, t.line))
    }

    fn node_tag(&mut self, what: &str) -> Result<(u64, usize)> {
        let t = self.data_tok(what)?;
        match t.s.parse::<u64>() {
            Ok(v) if v > 0 => Ok((v, t.line)),
            _ => Err(self.err_at(t.line, format!("expected {what} (a positive integer), found {}", show(t.s)))),
        }
    }

    fn float(&mut self, what: &str) -> Result<f64> {
        let t = self.data_tok(what)?;
        match t.s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(self.err_at(t.line, format!("{what} must be finite, found {}", show(t.s)))),
            Err(_) => Err(self.err_at(t.line, format!("expected {what} (a number), found {}", show(t.s)))),
        }
    }

    /// A physical name: `"..."` on one line. An unquoted single word is accepted too.
    fn quoted(&mut self, what: &str) -> Result<(String, usize)> {
        self.skip_ws();
        let line = self.line;
        let rest = self.text.get(self.pos..).unwrap_or("");
        if let Some(body) = rest.strip_prefix('"') {
            let end = body.find(['"', '\n']);
            match end {
                Some(i) if body.as_bytes().get(i) == Some(&b'"') => {
                    let name = body.get(..i).unwrap_or("").to_string();
                    self.pos += i + 2; // both quotes; the name has no newline
                    Ok((name, line))
                }
                _ => Err(self
                    .err_at(line, format!("unterminated quoted {what}: {}", show(rest.lines().next().unwrap_or(""))))),
            }
        } else {
            let t = self.data_tok(what)?;
            Ok((t.s.to_string(), t.line))
        }
    }

    fn expect_end(&mut self, section: &str) -> Result<()> {
        let want = format!("$End{section}");
        let t = self.expect_tok(&want)?;
        if t.s != want {
            return Err(self.err_at(t.line, format!("expected {want}, found {}", show(t.s))));
        }
        Ok(())
    }

    // ---------------------------------------------------------------- sections

    fn run(mut self, bytes: &[u8]) -> Result<Mesh> {
        while let Some(t) = self.next_tok() {
            if self.version.is_none() && t.s != "$MeshFormat" {
                // The content is not quoted: a file that is not a mesh may be anything (a
                // secret, a binary); a section header is quoted, it is the format's own word.
                let found = if t.s.starts_with('$') { show(t.s) } else { "text that is not a section header".into() };
                return Err(
                    self.err_at(t.line, format!("not a Gmsh MSH file: expected $MeshFormat first, found {found}"))
                );
            }
            let Some(name) = t.s.strip_prefix('$') else {
                return Err(self.err_at(t.line, format!("unexpected {} outside of a section", show(t.s))));
            };
            match name {
                "MeshFormat" => {
                    self.mesh_format(t.line)?;
                    if self.version == Some(Version::V41) {
                        return self.run41(bytes);
                    }
                }
                "PhysicalNames" => self.physical_names()?,
                "PartitionedEntities" => {
                    return Err(self.err_at(t.line, "partitioned MSH files ($PartitionedEntities) are not supported"))
                }
                "Nodes" => self.nodes_section(t.line)?,
                "Elements" => self.elements_section(t.line)?,
                _ if name.starts_with("End") => {
                    return Err(self.err_at(t.line, format!("{} without a matching section start", show(t.s))))
                }
                _ => self.skip_section(name, t.line)?,
            }
        }
        if self.version.is_none() {
            return Err(Diagnostic::new("not a Gmsh MSH file: no $MeshFormat section").in_file(self.file).into());
        }
        self.finish()
    }

    /// Where byte `offset` of the file is, for messages: its line in ASCII files, the offset in
    /// binary ones.
    fn place(&self, bytes: &[u8], offset: usize) -> String {
        if self.binary {
            format!("byte {offset}")
        } else {
            format!("line {}", bytes.iter().take(offset).filter(|&&b| b == b'\n').count() + 1)
        }
    }

    /// MSH 4.1: `$PhysicalNames` here, everything else by `mshio`, then validated.
    fn run41(mut self, bytes: &[u8]) -> Result<Mesh> {
        if let Some(at) = self.text.find("\n$PhysicalNames") {
            self.line += self.text.get(self.pos..at + 1).map_or(0, |s| s.matches('\n').count());
            self.pos = at + 1;
            self.next_tok();
            self.physical_names()?;
        }
        if let Some(at) = self.text.find("\n$PartitionedEntities") {
            let line = self.text.get(..at + 1).map_or(0, |s| s.matches('\n').count()) + 1;
            return Err(self.err_at(line, "partitioned MSH files ($PartitionedEntities) are not supported"));
        }
        let parsed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match mshio::parse_msh_bytes(bytes) {
            Ok(f) => Ok(f),
            Err(e) => {
                let trace = e.filtered_backtrace();
                let offset = trace.first().map_or(0, |(rest, _)| bytes.len().saturating_sub(rest.len()));
                let what = trace.first().map_or("malformed file".to_string(), |(_, k)| k.to_string());
                let within: Vec<String> =
                    trace.iter().skip(1).rev().filter_map(|(_, k)| k.context().map(str::to_string)).collect();
                Err((offset, what, within.join(" > ")))
            }
        }));
        let msh = match parsed {
            Ok(Ok(f)) => f,
            Ok(Err((offset, what, within))) => {
                let within = if within.is_empty() { String::new() } else { format!(" (in {within})") };
                return Err(Diagnostic::new(format!("MSH 4.1: {what}{within}"))
                    .in_file(self.file)
                    .at(self.place(bytes, offset))
                    .into());
            }
            Err(_) => {
                return Err(Diagnostic::new("MSH 4.1: malformed file (the mshio parser failed on it)")
                    .in_file(self.file)
                    .into())
            }
        };
        let data = msh.data;

        // Entities: (dim, tag) -> physical tags.
        let mut entities: HashMap<(i32, i32), Vec<i32>> = HashMap::new();
        let mut dup = None;
        if let Some(e) = &data.entities {
            let all = e.points.iter().map(|p| (0, p.tag, &p.physical_tags));
            let all = all.chain(e.curves.iter().map(|c| (1, c.tag, &c.physical_tags)));
            let all = all.chain(e.surfaces.iter().map(|s| (2, s.tag, &s.physical_tags)));
            let all = all.chain(e.volumes.iter().map(|v| (3, v.tag, &v.physical_tags)));
            for (dim, tag, phys) in all {
                if entities.insert((dim, tag), phys.clone()).is_some() {
                    dup.get_or_insert((dim, tag));
                }
            }
        }
        if let Some((dim, tag)) = dup {
            return Err(Diagnostic::new(format!("duplicate entity: dimension {dim}, tag {tag}"))
                .in_file(self.file)
                .at("$Entities")
                .into());
        }

        // Nodes.
        let Some(nodes) = data.nodes else {
            return Err(Diagnostic::new("no $Nodes section").in_file(self.file).into());
        };
        self.have_nodes = true;
        let mut next_tag = nodes.min_node_tag;
        for (b, block) in nodes.node_blocks.iter().enumerate() {
            let at =
                || format!("$Nodes block {} (entity dimension {}, tag {})", b + 1, block.entity_dim, block.entity_tag);
            let mut tags: Vec<u64> = match &block.node_tags {
                Some(map) => {
                    let mut t = vec![0; block.nodes.len()];
                    for (&tag, &i) in map {
                        if let Some(slot) = t.get_mut(i) {
                            *slot = tag;
                        }
                    }
                    t
                }
                None => (0..block.nodes.len() as u64).map(|i| next_tag.saturating_add(i)).collect(),
            };
            next_tag = next_tag.saturating_add(block.nodes.len() as u64);
            for (i, (tag, n)) in tags.drain(..).zip(&block.nodes).enumerate() {
                let x = [n.x, n.y, n.z];
                if let Some(bad) = x.iter().find(|v| !v.is_finite()) {
                    return Err(Diagnostic::new(format!(
                        "node {} (tag {tag}) has a non-finite coordinate {bad}",
                        i + 1
                    ))
                    .in_file(self.file)
                    .at(at())
                    .into());
                }
                let idx = self.nodes.len();
                if tag == 0 || self.node_index.insert(tag, idx).is_some() {
                    return Err(Diagnostic::new(format!("duplicate or invalid node tag {tag}"))
                        .in_file(self.file)
                        .at(at())
                        .into());
                }
                self.nodes.push(x);
                self.node_tags.push(tag);
            }
        }
        if self.nodes.len() as u64 != nodes.num_nodes {
            return Err(Diagnostic::new(format!(
                "$Nodes header says {} nodes, but the blocks hold {}",
                nodes.num_nodes,
                self.nodes.len()
            ))
            .in_file(self.file)
            .at("$Nodes")
            .into());
        }

        // Elements.
        let Some(elements) = data.elements else {
            return self.finish();
        };
        self.have_elements = true;
        let mut seen = 0u64;
        let mut conn = Vec::new();
        for (b, block) in elements.element_blocks.iter().enumerate() {
            let at = || {
                format!("$Elements block {} (entity dimension {}, tag {})", b + 1, block.entity_dim, block.entity_tag)
            };
            let ty = block.element_type as i64;
            let Some(info) = gmsh_type(ty) else {
                return Err(Diagnostic::new(format!("unknown Gmsh element type {ty}"))
                    .in_file(self.file)
                    .at(at())
                    .into());
            };
            if info.1 != block.entity_dim {
                return Err(Diagnostic::new(format!(
                    "element type {ty} ({}) is {}-dimensional but its block is on a {}-dimensional entity",
                    info.0, info.1, block.entity_dim
                ))
                .in_file(self.file)
                .at(at())
                .into());
            }
            let phys: Vec<i32> = match data.entities {
                Some(_) => match entities.get(&(block.entity_dim, block.entity_tag)) {
                    Some(p) => p.clone(),
                    None => {
                        return Err(Diagnostic::new(format!(
                            "element block on entity (dimension {}, tag {}) that is not in $Entities",
                            block.entity_dim, block.entity_tag
                        ))
                        .in_file(self.file)
                        .at(at())
                        .into())
                    }
                },
                // Without $Entities there is nothing to map: no physical groups.
                None => Vec::new(),
            };
            for e in &block.elements {
                conn.clear();
                for &tag in &e.nodes {
                    match self.node_index.get(&tag) {
                        Some(&i) => conn.push(i),
                        None => {
                            return Err(Diagnostic::new(format!(
                                "element {} refers to node tag {tag}, which is not in $Nodes",
                                e.element_tag
                            ))
                            .in_file(self.file)
                            .at(at())
                            .into())
                        }
                    }
                }
                if conn.len() != info.2 {
                    return Err(Diagnostic::new(format!(
                        "element {} of type {ty} ({}) has {} nodes, expected {}",
                        e.element_tag,
                        info.0,
                        conn.len(),
                        info.2
                    ))
                    .in_file(self.file)
                    .at(at())
                    .into());
                }
                let nodes = std::mem::take(&mut conn);
                self.add_element(ty, info, &phys, &nodes, e.element_tag, 0).map_err(|mut e| {
                    if let Some(d) = e.diagnostics.first_mut() {
                        d.location = Some(at());
                    }
                    e
                })?;
                conn = nodes;
            }
            seen = seen.saturating_add(block.elements.len() as u64);
        }
        if seen != elements.num_elements {
            return Err(Diagnostic::new(format!(
                "$Elements header says {} elements, but the blocks hold {seen}",
                elements.num_elements
            ))
            .in_file(self.file)
            .at("$Elements")
            .into());
        }
        self.finish()
    }

    fn mesh_format(&mut self, line: usize) -> Result<()> {
        if self.version.is_some() {
            return Err(self.err_at(line, "duplicate $MeshFormat section"));
        }
        let v = self.data_tok("MSH version")?;
        let version = match v.s {
            "4.1" => Version::V41,
            "2" | "2.0" | "2.1" | "2.2" => Version::V2,
            other => {
                return Err(Diagnostic::new(format!(
                    "unsupported MSH format version {} (supported: 4.1, and 2.2 ASCII)",
                    show(other)
                ))
                .in_file(self.file)
                .at_line(v.line)
                .hint("export with gmsh.option.setNumber('Mesh.MshFileVersion', 4.1) or `gmsh -format msh41`")
                .into())
            }
        };
        let ft = self.data_tok("MSH file-type")?;
        match (ft.s, version) {
            ("0", _) => {}
            ("1", Version::V41) => self.binary = true,
            _ => {
                return Err(Diagnostic::new(format!(
                    "file-type {} in $MeshFormat is not supported (0 is ASCII; 1, binary, only for version 4.1)",
                    show(ft.s)
                ))
                .in_file(self.file)
                .at_line(ft.line)
                .hint("export as MSH 4.1, or as ASCII with Mesh.Binary = 0")
                .into())
            }
        }
        let ds = self.data_tok("MSH data-size")?;
        if self.binary && !matches!(ds.s, "4" | "8") {
            return Err(self.err_at(ds.line, format!("data-size {} in $MeshFormat is not 4 or 8", show(ds.s))));
        }
        if !self.binary {
            self.expect_end("MeshFormat")?;
        }
        self.version = Some(version);
        Ok(())
    }

    fn physical_names(&mut self) -> Result<()> {
        let (n, _) = self.count("number of physical names", 6)?;
        for _ in 0..n {
            let (dim, _) = self.dim("physical group dimension")?;
            let (tag, _) = self.i32("physical tag")?;
            let (name, _) = self.quoted("physical name")?;
            self.names.insert((dim, tag), name);
        }
        self.expect_end("PhysicalNames")
    }

    fn add_node(&mut self, tag: u64, line: usize, x: [f64; 3]) -> Result<()> {
        let idx = self.nodes.len();
        if self.node_index.insert(tag, idx).is_some() {
            return Err(self.err_at(line, format!("duplicate node tag {tag}")));
        }
        self.nodes.push(x);
        self.node_tags.push(tag);
        Ok(())
    }

    fn xyz(&mut self) -> Result<[f64; 3]> {
        Ok([self.float("node x coordinate")?, self.float("node y coordinate")?, self.float("node z coordinate")?])
    }

    fn nodes_section(&mut self, line: usize) -> Result<()> {
        if self.have_nodes {
            return Err(self.err_at(line, "duplicate $Nodes section"));
        }
        self.have_nodes = true;
        let (n, _) = self.count("number of nodes", 8)?;
        self.nodes.reserve(n.min(MAX_PREALLOC));
        for _ in 0..n {
            let (tag, l) = self.node_tag("node tag")?;
            let x = self.xyz()?;
            self.add_node(tag, l, x)?;
        }
        self.expect_end("Nodes")
    }

    fn elements_section(&mut self, line: usize) -> Result<()> {
        if self.have_elements {
            return Err(self.err_at(line, "duplicate $Elements section"));
        }
        if !self.have_nodes {
            return Err(self.err_at(line, "$Elements before $Nodes"));
        }
        self.have_elements = true;
        let mut nodes = Vec::new();
        let (n, _) = self.count("number of elements", 8)?;
        let mut phys = Vec::with_capacity(1);
        for _ in 0..n {
            let (etag, eline) = self.int("element tag")?;
            let (ty, _) = self.int("element type")?;
            let Some(info) = gmsh_type(ty) else {
                return Err(self.err_at(eline, format!("unknown Gmsh element type {ty}")));
            };
            let (ntags, _) = self.count("number of element tags", 2)?;
            phys.clear();
            for i in 0..ntags {
                let (t, _) = self.i32("element tag value")?;
                // The first tag is the physical group; 0 means none.
                if i == 0 && t != 0 {
                    phys.push(t);
                }
            }
            nodes.clear();
            for _ in 0..info.2 {
                nodes.push(self.element_node(eline)?);
            }
            self.add_element(ty, info, &phys, &nodes, etag.max(0) as u64, eline)?;
        }
        self.expect_end("Elements")
    }

    /// One node of an element, as a 0-based index.
    fn element_node(&mut self, eline: usize) -> Result<usize> {
        let (tag, l) = self.node_tag("element node tag")?;
        match self.node_index.get(&tag) {
            Some(&i) => Ok(i),
            None => Err(self.err_at(l.max(eline), format!("element refers to node tag {tag}, which is not in $Nodes"))),
        }
    }

    fn add_element(
        &mut self,
        ty: i64,
        (name, dim, _): (&'static str, i32, usize),
        phys: &[i32],
        nodes: &[usize],
        id: u64,
        line: usize,
    ) -> Result<()> {
        if dim == 3 {
            let kind = match ty {
                5 => CellKind::Hex8,
                4 => CellKind::Tet4,
                _ => {
                    return Err(Diagnostic::new(format!(
                        "unsupported volume element type {ty} ({name}); only 4 (tet4) and 5 (hex8) are supported"
                    ))
                    .in_file(self.file)
                    .at_line(line)
                    .hint("mesh with first-order elements (Mesh.ElementOrder = 1) and without prisms/pyramids")
                    .into())
                }
            };
            let block = match self.blocks.iter().position(|b| b.kind == kind) {
                Some(i) => &mut self.blocks[i],
                None => {
                    self.blocks.push(BlockBuilder { kind, conn: Vec::new(), tags: Vec::new(), ids: Vec::new() });
                    let last = self.blocks.len() - 1;
                    &mut self.blocks[last]
                }
            };
            block.conn.extend_from_slice(nodes);
            block.tags.push(phys.first().copied().unwrap_or(0));
            block.ids.push(id);
        }
        for &p in phys {
            self.groups.entry((dim, p)).or_default().extend_from_slice(nodes);
        }
        Ok(())
    }

    /// Skip an unknown section up to its `$End...` marker.
    fn skip_section(&mut self, name: &str, line: usize) -> Result<()> {
        let end = format!("$End{name}");
        while let Some(t) = self.next_tok() {
            if t.s == end {
                return Ok(());
            }
        }
        Err(self.err_at(line, format!("section ${name} is not terminated (no {end})")))
    }

    fn finish(self) -> Result<Mesh> {
        if !self.have_nodes {
            return Err(Diagnostic::new("no $Nodes section").in_file(self.file).into());
        }
        if self.blocks.is_empty() {
            return Err(Diagnostic::new("no volume elements (Gmsh type 4 tet4 or 5 hex8) in the file")
                .in_file(self.file)
                .hint("mesh the volume (gmsh -3) and, if physical groups are used, put the volume in one")
                .into());
        }
        let mut node_sets: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        for ((dim, tag), nodes) in self.groups {
            let name = self.names.get(&(dim, tag)).cloned().unwrap_or_else(|| format!("physical_{dim}_{tag}"));
            node_sets.entry(name).or_default().extend(nodes);
        }
        for set in node_sets.values_mut() {
            set.sort_unstable();
            set.dedup();
        }
        let tag_names =
            self.names.iter().filter(|((dim, _), _)| *dim == 3).map(|((_, tag), name)| (*tag, name.clone())).collect();
        let blocks = self
            .blocks
            .into_iter()
            .map(|b| CellBlock { kind: b.kind, conn: b.conn, tags: b.tags, ids: b.ids })
            .collect();
        Ok(Mesh { nodes: self.nodes, blocks, node_sets, tag_names, node_ids: self.node_tags })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn p() -> &'static Path {
        Path::new("test.msh")
    }

    fn data(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
    }

    /// One hex (nodes 1..8 with tags 11..18) and one tet sharing a face, a named volume group,
    /// a named surface group, an unnamed line group and an unknown section.
    const V41: &str = r#"$MeshFormat
4.1 0 8
$EndMeshFormat
$PhysicalNames
2
2 7 "bottom face"
3 5 "tissue"
$EndPhysicalNames
$Entities
1 1 1 2
1 0 0 0 0
1 0 0 0 1 0 0 1 9 2 1 -1
1 0 0 0 1 1 0 1 7 0
1 0 0 0 1 1 1 1 5 0
2 0 0 1 1 1 2 0 0
$EndEntities
$Nodes
2 9 11 19
3 1 0 8
11
12
13
14
15
16
17
18
0 0 0
1 0 0
1 1 0
0 1 0
0 0 1
1 0 1
1 1 1
0 1 1
3 2 0 1
19
0.5 0.5 2
$EndNodes
$NodeData
1
"displacement"
1
0.0
3
0
3
1
11 0 0 0
$EndNodeData
$Elements
4 4 1 4
1 1 1 1
1 11 12
2 1 3 1
2 11 12 13 14
3 1 5 1
3 11 12 13 14 15 16 17 18
3 2 4 1
4 15 16 17 19
$EndElements
"#;

    #[test]
    fn parses_v41() {
        let m = parse(V41).unwrap();
        assert_eq!(m.nodes.len(), 9);
        assert_eq!(m.nodes[8], [0.5, 0.5, 2.0]);
        assert_eq!(m.blocks.len(), 2);
        assert_eq!(m.blocks[0].kind, CellKind::Hex8);
        assert_eq!(m.blocks[0].conn, (0..8).collect::<Vec<_>>());
        assert_eq!(m.blocks[0].tags, vec![5]);
        assert_eq!(m.blocks[1].kind, CellKind::Tet4);
        assert_eq!(m.blocks[1].conn, vec![4, 5, 6, 8]);
        assert_eq!(m.blocks[1].tags, vec![0], "volume 2 is in no physical group");
        assert_eq!(m.node_sets["bottom face"], vec![0, 1, 2, 3]);
        assert_eq!(m.node_sets["tissue"], (0..8).collect::<Vec<_>>());
        assert_eq!(m.node_sets["physical_1_9"], vec![0, 1]);
        assert_eq!(m.node_sets.len(), 3);
        assert_eq!(m.tag_names.get(&5).map(String::as_str), Some("tissue"));
        assert_eq!(m.tag_names.len(), 1);
    }

    const V22: &str = r#"$MeshFormat
2.2 0 8
$EndMeshFormat
$PhysicalNames
1
3 4 "tissue"
$EndPhysicalNames
$Nodes
5
10 0 0 0
20 1 0 0
30 0 1 0
40 0 0 1
50 1 1 1
$EndNodes
$Elements
4
1 15 2 3 1 50
2 2 2 6 1 10 20 30
3 4 2 4 1 10 20 30 40
4 4 0 20 30 40 50
$EndElements
"#;

    #[test]
    fn parses_v22() {
        let m = parse(V22).unwrap();
        assert_eq!(m.nodes.len(), 5);
        assert_eq!(m.blocks.len(), 1);
        assert_eq!(m.blocks[0].kind, CellKind::Tet4);
        assert_eq!(m.blocks[0].conn, vec![0, 1, 2, 3, 1, 2, 3, 4]);
        assert_eq!(m.blocks[0].tags, vec![4, 0]);
        assert_eq!(m.node_sets["tissue"], vec![0, 1, 2, 3]);
        assert_eq!(m.node_sets["physical_2_6"], vec![0, 1, 2]);
        assert_eq!(m.node_sets["physical_0_3"], vec![4]);
        assert_eq!(m.tag_names[&4], "tissue");
    }

    #[test]
    fn crlf_and_odd_whitespace() {
        let text = V22.replace('\n', "\r\n").replace("10 0 0 0", "10\t0   0 0");
        let m = parse(&text).unwrap();
        assert_eq!(m.num_cells(), 2);
    }

    fn parse(text: &str) -> Result<Mesh> {
        parse_msh(text.as_bytes(), p())
    }

    fn err(text: &str) -> Error {
        match parse(text) {
            Ok(_) => panic!("expected an error for:\n{text}"),
            Err(e) => e,
        }
    }

    #[test]
    fn rejects_binary_and_other_versions() {
        let e = err("$MeshFormat\n2.2 1 8\n\u{1}\0\0\0\n$EndMeshFormat\n");
        assert!(e.mentions("file-type '1'") && e.mentions("line 2") && e.mentions("test.msh"), "{e}");
        let e = err("$MeshFormat\n4.1 1 3\n\u{1}\0\0\0\n$EndMeshFormat\n");
        assert!(e.mentions("data-size '3'") && e.mentions("line 2"), "{e}");
        let e = err("$MeshFormat\n4 0 8\n$EndMeshFormat\n");
        assert!(e.mentions("version '4'") && e.mentions("line 2"), "{e}");
        let e = err("$MeshFormat\n3.0 0 8\n$EndMeshFormat\n");
        assert!(e.mentions("'3.0'"), "{e}");
        let e = err("hello\n");
        assert!(e.mentions("not a Gmsh MSH file") && e.mentions("line 1"), "{e}");
        let e = err("");
        assert!(e.mentions("no $MeshFormat"), "{e}");
    }

    #[test]
    fn rejects_unsupported_volume_types() {
        for (ty, name, n) in [(11, "tet10", 10), (12, "hex27", 27), (6, "prism6", 6), (7, "pyramid5", 5)] {
            let nodes: Vec<String> = (0..n).map(|i| ((i % 5) * 10 + 10).to_string()).collect();
            let text = V22.replace("4 4 0 20 30 40 50", &format!("4 {ty} 0 {}", nodes.join(" ")));
            let e = err(&text);
            assert!(e.mentions(&format!("type {ty} ({name})")) && e.mentions("line 21"), "{e}");
        }
        let e = err(&V22.replace("4 4 0 20 30 40 50", "4 99 0 20 30 40 50"));
        assert!(e.mentions("unknown Gmsh element type 99") && e.mentions("line 21"), "{e}");
    }

    #[test]
    fn rejects_missing_nodes() {
        let e = err(&V22.replace("4 4 0 20 30 40 50", "4 4 0 20 30 40 77"));
        assert!(e.mentions("node tag 77") && e.mentions("line 21"), "{e}");
        let e = err(&V41.replace("4 15 16 17 19", "4 15 16 17 99"));
        assert!(e.mentions("node tag 99") && e.mentions("$Elements block 4"), "{e}");
    }

    #[test]
    fn rejects_bad_values_with_line_and_value() {
        let e = err(&V22.replace("20 1 0 0", "20 1 zero 0"));
        assert!(e.mentions("line 11") && e.mentions("'zero'") && e.mentions("y coordinate"), "{e}");
        let e = err(&V22.replace("20 1 0 0", "20 1 nan 0"));
        assert!(e.mentions("line 11") && e.mentions("finite"), "{e}");
        let e = err(&V22.replace("30 0 1 0", "20 0 1 0"));
        assert!(e.mentions("duplicate node tag 20") && e.mentions("line 12"), "{e}");
        // A count larger than the section: the reader reaches $EndNodes and says so.
        let e = err(&V22.replace("$Nodes\n5\n", "$Nodes\n6\n"));
        assert!(e.mentions("$EndNodes") && e.mentions("line 15"), "{e}");
        // A count that the file cannot possibly hold is refused before anything is allocated.
        let e = err(&V22.replace("$Nodes\n5\n", "$Nodes\n99999999999999\n"));
        assert!(e.mentions("99999999999999") && e.mentions("line 9"), "{e}");
        let e = err(&V22.replace("$Nodes\n5\n", "$Nodes\n-5\n"));
        assert!(e.mentions("'-5'") && e.mentions("line 9"), "{e}");
        let e = err(&V41.replace("2 9 11 19", "2 10 11 19"));
        assert!(e.mentions("10 nodes") && e.mentions("$Nodes"), "{e}");
        let e = err(&V41.replace("4 4 1 4", "4 5 1 4"));
        assert!(e.mentions("5 elements") && e.mentions("$Elements"), "{e}");
        let e = err(&V41.replace("3 2 4 1\n", "3 3 4 1\n"));
        assert!(e.mentions("tag 3") && e.mentions("not in $Entities") && e.mentions("$Elements block 4"), "{e}");
        let e = err(&V41.replace("3 1 5 1\n", "2 1 5 1\n"));
        assert!(e.mentions("3-dimensional") && e.mentions("$Elements block 3"), "{e}");
        let e = err(&V41.replace("$EndNodes", "$EndNode"));
        assert!(e.mentions("MSH 4.1") && e.mentions("test.msh"), "{e}");
        let e = err(&V41.replace("\"bottom face\"", "\"bottom face"));
        assert!(e.mentions("unterminated") && e.mentions("line 6"), "{e}");
        let e = err(&V41.replace("3 1 0 8", "3 1 2 8"));
        assert!(e.mentions("parametric") && e.mentions("test.msh"), "{e}");
        let e = err(&V22.replace(
            "$Elements\n4\n1 15 2 3 1 50\n2 2 2 6 1 10 20 30\n3 4 2 4 1 10 20 30 40\n4 4 0 20 30 40 50\n",
            "$Elements\n0\n",
        ));
        assert!(e.mentions("no volume elements"), "{e}");
        let e = err(&V41.replace("$EndNodeData\n", ""));
        assert!(e.mentions("MSH 4.1") && e.mentions("test.msh"), "{e}");
        let e = err(&format!("{V22}garbage\n"));
        assert!(e.mentions("'garbage'") && e.mentions("line 23"), "{e}");
        let e = err("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$PartitionedEntities\n");
        assert!(e.mentions("partitioned") && e.mentions("line 4"), "{e}");
    }

    /// Every prefix and a few thousand byte-flipped variants: errors are fine, panics are not.
    #[test]
    fn mutated_inputs_never_panic() {
        for text in [V41, V22] {
            let bytes = text.as_bytes();
            for n in 0..bytes.len() {
                let _ = parse_msh(&bytes[..n], p());
            }
            let mut state: u64 = 0x2545_f491_4f6c_dd1d;
            let mut lcg = || {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (state >> 33) as usize
            };
            const NASTY: &[u8] = b"0123456789-.e$ \n\"9";
            for _ in 0..3000 {
                let mut b = bytes.to_vec();
                for _ in 0..1 + lcg() % 4 {
                    let i = lcg() % b.len();
                    b[i] = if lcg() % 2 == 0 { NASTY[lcg() % NASTY.len()] } else { lcg() as u8 };
                }
                let _ = parse_msh(&b, p());
            }
        }
    }

    /// Signed volume of tet (a, b, c, d) times 6.
    fn tet_vol6(x: &[[f64; 3]], t: &[usize]) -> f64 {
        let d = |i: usize| [x[t[i]][0] - x[t[0]][0], x[t[i]][1] - x[t[0]][1], x[t[i]][2] - x[t[0]][2]];
        let (a, b, c) = (d(1), d(2), d(3));
        a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0])
    }

    fn check_box_fixture(m: &Mesh) {
        // Box [0,1] x [0,1] x [0,2]; "fixed" is z = 0, physical surface 3 (unnamed) is z = 2.
        let on = |z: f64| -> Vec<usize> { (0..m.nodes.len()).filter(|&i| m.nodes[i][2] == z).collect() };
        assert_eq!(m.node_sets["fixed"], on(0.0));
        assert_eq!(m.node_sets["physical_2_3"], on(2.0));
        assert_eq!(m.node_sets["tissue"], (0..m.nodes.len()).collect::<Vec<_>>());
        assert_eq!(m.tag_names[&1], "tissue");
        assert!(m.blocks.iter().all(|b| b.tags.iter().all(|&t| t == 1)));
        // Gmsh and VTK node orders agree: every tet and every corner tet of every hex is
        // positively oriented, and the volumes add up to the box's.
        let mut vol = 0.0;
        for b in &m.blocks {
            for c in 0..b.len() {
                let cell = b.cell(c);
                match b.kind {
                    CellKind::Tet4 => {
                        let v = tet_vol6(&m.nodes, cell);
                        assert!(v > 0.0);
                        vol += v / 6.0;
                    }
                    CellKind::Hex8 => {
                        // Corner tets at node 0 and node 6 (VTK order).
                        assert!(tet_vol6(&m.nodes, &[cell[0], cell[1], cell[3], cell[4]]) > 0.0);
                        assert!(tet_vol6(&m.nodes, &[cell[6], cell[2], cell[5], cell[7]]) > 0.0);
                        for t in [[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]] {
                            vol += tet_vol6(&m.nodes, &t.map(|a| cell[a])) / 6.0;
                        }
                    }
                }
            }
        }
        assert!((vol - 2.0).abs() < 1e-12, "volume {vol}");
    }

    #[test]
    fn gmsh_fixtures() {
        let m = read_msh(&data("box_hex.msh")).unwrap();
        assert_eq!((m.nodes.len(), m.blocks.len(), m.num_cells()), (36, 1, 12));
        assert_eq!(m.blocks[0].kind, CellKind::Hex8);
        assert_eq!(m.node_sets["fixed"].len(), 9);
        check_box_fixture(&m);

        let m = read_msh(&data("box_tet.msh")).unwrap();
        assert_eq!((m.nodes.len(), m.blocks.len(), m.num_cells()), (62, 1, 144));
        assert_eq!(m.blocks[0].kind, CellKind::Tet4);
        check_box_fixture(&m);

        let m22 = read_msh(&data("box_tet_v22.msh")).unwrap();
        check_box_fixture(&m22);
        assert_eq!(m22, m, "the 2.2 and 4.1 exports of the same mesh read the same");

        let e = read_msh(&data("does_not_exist.msh")).unwrap_err();
        assert!(e.mentions("does_not_exist.msh") && e.mentions("cannot read"), "{e}");
    }

    #[test]
    fn truncated_fixture_never_panics() {
        let text = std::fs::read_to_string(data("box_hex.msh")).unwrap();
        for n in (0..text.len()).step_by(7) {
            assert!(parse(&text[..n]).is_err() || n + 16 > text.len());
        }
    }

    /// Byte flips in a real file (from Gmsh / meshio): errors are fine, panics are not.
    #[test]
    fn mutated_fixture_never_panics() {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/box_hex.msh");
        let bytes = std::fs::read(path).unwrap();
        let mut state: u64 = 0x5851_f42d_4c95_7f2d;
        let mut lcg = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 33) as usize
        };
        for _ in 0..FIXTURE_MUTATIONS {
            let mut b = bytes.clone();
            for _ in 0..1 + lcg() % 3 {
                let i = lcg() % b.len();
                b[i] = lcg() as u8;
            }
            let _ = parse_msh(&b, p());
        }
    }

    const FIXTURE_MUTATIONS: usize = 300;
}
