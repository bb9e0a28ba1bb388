//! VTK XML UnstructuredGrid (`.vtu`) writer and reader.
//!
//! Writer ([`write_vtu_as`], [`write_vtu`] for the default [`VtuFormat::Binary`]): Float64
//! points, Int64 connectivity/offsets, UInt8 types, cells block after block in order. Binary
//! formats put every array in one raw `<AppendedData>` section (UInt64 size headers; with
//! [`VtuFormat::Zlib`] compressed in 32 KiB blocks, `vtkZLibDataCompressor`); ASCII writes
//! full `f64` precision (shortest round-trip formatting) and non-finite values as
//! `NaN`/`inf`/`-inf`, which this reader and numpy accept (VTK's own ASCII parser may not).
//! Besides the fields passed in, it writes every node set of the mesh as a UInt8 point-data
//! array `set_<name>` (1 for members) and the cells' tags as the Int32 cell data `tag`,
//! unless a field of that name is passed explicitly. The output reads in meshio and VTK
//! (tests/io). Reading a written file gives back the same [`Mesh`], except that `tag_names`
//! is not stored and several blocks of one kind come back as one block.
//!
//! Reader ([`read_vtu`], [`parse_vtu`]): what meshio, VTK and ParaView write: `ascii`,
//! inline `binary` and `appended` arrays (raw or base64), UInt32 or UInt64 size headers,
//! either byte order, uncompressed or compressed with zlib, LZ4 or LZMA. The XML is parsed
//! by `quick-xml`, base64 by `base64`, the blocks decompressed by `flate2`, `lz4_flex` and
//! `lzma-rs`. `vtkio` (0.7.0-rc2) is not used: it cannot read raw appended data (ParaView's
//! default), indexes slices unchecked on malformed block headers (a panic) and allocates
//! the sizes they claim, so VTK's block layout is decoded here, with bounds checks.
//! Conventions:
//! * cells of VTK type 12 (hexahedron) and 10 (tetra) become blocks, one per [`CellKind`] in
//!   order of first appearance; type 11 (voxel) is read as a hexahedron (nodes reordered);
//!   other 3D types are an error; 2D, 1D and vertex cells are ignored;
//! * tags come from the first cell-data array that exists among `tag`, `block`,
//!   `gmsh:physical`, `CellEntityIds` (in that order of preference; integer or integral
//!   float values), else 0;
//! * each point-data array `set_<name>` gives the node set `<name>` of the points whose
//!   value is nonzero (an all-zero array gives an empty set, so that empty sets round-trip);
//! * all points are kept, also those no volume cell uses; one `<Piece>` only; `FieldData`
//!   and other arrays are ignored;
//! * `tag_names` is left empty (VTU has no place for them).
//!
//! Errors name the file, the line of the element (or the array) and the value. The reader
//! never panics and never allocates more than the input can justify (decompressed sizes are
//! checked against what the blocks can hold).

use std::collections::BTreeMap;
use std::io::{self, Read, Write};
use std::path::Path;

use base64::Engine as _;

use super::{CellBlock, CellKind, Mesh};
use crate::error::{Diagnostic, Error, Result};

// ====================================================================== writer

/// A point- or cell-data field to write: one value (or vector) per point / cell.
#[derive(Debug, Clone, Copy)]
pub enum Field<'a> {
    /// Float64 scalars.
    Scalar(&'a [f64]),
    /// Float64 3-vectors.
    Vector(&'a [[f64; 3]]),
    /// Int32 scalars.
    Int(&'a [i32]),
    /// UInt8 scalars (flags, set membership).
    Byte(&'a [u8]),
    /// Int64 scalars (connectivity, offsets).
    Long(&'a [i64]),
}

/// How [`write_vtu_as`] encodes the data arrays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VtuFormat {
    /// Text, full precision: large and slow, but readable.
    Ascii,
    /// Raw little-endian binary in `<AppendedData>` (the default).
    #[default]
    Binary,
    /// As `Binary`, compressed with zlib (level 1) in 32 KiB blocks.
    Zlib,
}

/// Uncompressed bytes per compressed block, as VTK writes them.
const BLOCK: usize = 1 << 15;

impl Field<'_> {
    /// Number of tuples (points or cells) the field covers.
    pub fn len(&self) -> usize {
        match self {
            Field::Scalar(v) => v.len(),
            Field::Vector(v) => v.len(),
            Field::Int(v) => v.len(),
            Field::Byte(v) => v.len(),
            Field::Long(v) => v.len(),
        }
    }

    /// True if the field has no tuples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn vtk_type(&self) -> &'static str {
        match self {
            Field::Scalar(_) | Field::Vector(_) => "Float64",
            Field::Int(_) => "Int32",
            Field::Byte(_) => "UInt8",
            Field::Long(_) => "Int64",
        }
    }

    fn components(&self) -> usize {
        match self {
            Field::Vector(_) => 3,
            _ => 1,
        }
    }

    /// Size of the binary data in bytes.
    fn nbytes(&self) -> usize {
        match self {
            Field::Scalar(v) => 8 * v.len(),
            Field::Vector(v) => 24 * v.len(),
            Field::Int(v) => 4 * v.len(),
            Field::Byte(v) => v.len(),
            Field::Long(v) => 8 * v.len(),
        }
    }

    /// Write the values as little-endian binary.
    fn write_le(&self, w: &mut dyn Write) -> io::Result<()> {
        match self {
            Field::Scalar(v) => v.iter().try_for_each(|x| w.write_all(&x.to_le_bytes())),
            Field::Vector(v) => v.iter().flatten().try_for_each(|x| w.write_all(&x.to_le_bytes())),
            Field::Int(v) => v.iter().try_for_each(|x| w.write_all(&x.to_le_bytes())),
            Field::Byte(v) => w.write_all(v),
            Field::Long(v) => v.iter().try_for_each(|x| w.write_all(&x.to_le_bytes())),
        }
    }

    fn write_values(&self, w: &mut dyn Write) -> io::Result<()> {
        match self {
            Field::Scalar(v) => write_rows(w, v.chunks(6), |w, x| write_f64(w, *x)),
            Field::Vector(v) => write_rows(w, v.iter().map(std::slice::from_ref), |w, x| {
                write_f64(w, x[0])?;
                w.write_all(b" ")?;
                write_f64(w, x[1])?;
                w.write_all(b" ")?;
                write_f64(w, x[2])
            }),
            Field::Int(v) => write_rows(w, v.chunks(12), |w, x| write!(w, "{x}")),
            Field::Byte(v) => write_rows(w, v.chunks(24), |w, x| write!(w, "{x}")),
            Field::Long(v) => write_rows(w, v.chunks(12), |w, x| write!(w, "{x}")),
        }
    }
}

/// Write `f64` so that it reads back bit-identically: Rust's shortest round-trip
/// representation, in exponent form for very large or small magnitudes (keeps lines short).
/// Non-finite values come out as `NaN`, `inf`, `-inf`.
fn write_f64(w: &mut dyn Write, x: f64) -> io::Result<()> {
    let a = x.abs();
    if a == 0.0 || (1e-5..1e16).contains(&a) || !x.is_finite() {
        write!(w, "{x}")
    } else {
        write!(w, "{x:e}")
    }
}

/// Write rows of items, items separated by spaces, each row indented on its own line.
fn write_rows<'a, T: 'a, I, F>(w: &mut dyn Write, rows: I, mut item: F) -> io::Result<()>
where
    I: Iterator<Item = &'a [T]>,
    F: FnMut(&mut dyn Write, &T) -> io::Result<()>,
{
    for row in rows {
        w.write_all(b"          ")?;
        for (i, x) in row.iter().enumerate() {
            if i > 0 {
                w.write_all(b" ")?;
            }
            item(w, x)?;
        }
        w.write_all(b"\n")?;
    }
    Ok(())
}

/// Escape a string for use inside a double-quoted XML attribute.
fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\n' => out.push_str("&#10;"),
            '\t' => out.push_str("&#9;"),
            '\r' => out.push_str("&#13;"),
            c => out.push(c),
        }
    }
    out
}

fn invalid(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
}

/// Check that every field has one tuple per point (cell) and that names are unique.
fn check_fields(kind: &str, fields: &[(&str, Field<'_>)], n: usize) -> io::Result<()> {
    for (i, (name, f)) in fields.iter().enumerate() {
        if f.len() != n {
            return Err(invalid(format!("{kind} field '{name}' has {} values, expected {n}", f.len())));
        }
        if fields[..i].iter().any(|(other, _)| other == name) {
            return Err(invalid(format!("{kind} field '{name}' is given twice")));
        }
    }
    Ok(())
}

/// Compress `bytes` as VTK does: zlib blocks of [`BLOCK`] bytes behind the UInt64 header
/// `[nblocks][block size][last block size (0: full)][compressed size of each block]`.
fn zlib_blocks(bytes: &[u8]) -> io::Result<Vec<u8>> {
    let blocks: Vec<Vec<u8>> = bytes
        .chunks(BLOCK)
        .map(|b| {
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(1));
            z.write_all(b)?;
            z.finish()
        })
        .collect::<io::Result<_>>()?;
    let last = bytes.len() % BLOCK;
    let mut out = Vec::with_capacity(8 * (3 + blocks.len()) + blocks.iter().map(Vec::len).sum::<usize>());
    for h in [blocks.len(), BLOCK, last].into_iter().chain(blocks.iter().map(Vec::len)) {
        out.extend_from_slice(&(h as u64).to_le_bytes());
    }
    blocks.iter().for_each(|b| out.extend_from_slice(b));
    Ok(out)
}

/// Write `mesh` and its fields as a binary `.vtu` file ([`VtuFormat::Binary`]); see
/// [`write_vtu_as`].
pub fn write_vtu(
    path: &Path,
    mesh: &Mesh,
    point_data: &[(&str, Field<'_>)],
    cell_data: &[(&str, Field<'_>)],
) -> io::Result<()> {
    write_vtu_as(path, mesh, point_data, cell_data, VtuFormat::default())
}

/// Write `mesh` and its fields as a `.vtu` file in `format`, atomically (see
/// [`crate::io::atomic_write`]).
///
/// `point_data` fields need one tuple per node, `cell_data` one per cell (cells counted block
/// after block). Node sets are added as UInt8 point data `set_<name>`, cell tags as Int32 cell
/// data `tag`, except where a field of the same name is given. Fails with
/// `ErrorKind::InvalidInput` if a field has the wrong length, a name is repeated, or the mesh
/// is inconsistent (connectivity not a multiple of the cell size, tag count, node index out
/// of range).
pub fn write_vtu_as(
    path: &Path,
    mesh: &Mesh,
    point_data: &[(&str, Field<'_>)],
    cell_data: &[(&str, Field<'_>)],
    format: VtuFormat,
) -> io::Result<()> {
    let np = mesh.num_nodes();
    let nc = mesh.num_cells();
    for (bi, b) in mesh.blocks.iter().enumerate() {
        let npc = b.kind.nodes_per_cell();
        if b.conn.len() % npc != 0 || b.tags.len() != b.conn.len() / npc {
            return Err(invalid(format!(
                "block {bi} ({}): {} connectivity entries and {} tags are inconsistent",
                b.kind.name(),
                b.conn.len(),
                b.tags.len()
            )));
        }
        if let Some(&bad) = b.conn.iter().find(|&&i| i >= np) {
            return Err(invalid(format!("block {bi}: node index {bad} out of range ({np} nodes)")));
        }
    }
    for (name, set) in &mesh.node_sets {
        if let Some(&bad) = set.iter().find(|&&i| i >= np) {
            return Err(invalid(format!("node set '{name}': node index {bad} out of range ({np} nodes)")));
        }
    }
    check_fields("point", point_data, np)?;
    check_fields("cell", cell_data, nc)?;

    // Implicit arrays: node sets and tags, unless overridden by an explicit field.
    let set_flags: Vec<(String, Vec<u8>)> = mesh
        .node_sets
        .iter()
        .map(|(name, set)| (format!("set_{name}"), set))
        .filter(|(name, _)| !point_data.iter().any(|(n, _)| n == name))
        .map(|(name, set)| {
            let mut flags = vec![0u8; np];
            for &i in set {
                flags[i] = 1;
            }
            (name, flags)
        })
        .collect();
    let tags: Vec<i32> = mesh.blocks.iter().flat_map(|b| b.tags.iter().copied()).collect();
    let write_tags = !cell_data.iter().any(|(n, _)| *n == "tag");
    let conn: Vec<i64> = mesh.blocks.iter().flat_map(|b| b.conn.iter().map(|&i| i as i64)).collect();
    let mut offset = 0i64;
    let offsets: Vec<i64> = mesh
        .blocks
        .iter()
        .flat_map(|b| std::iter::repeat_n(b.kind.nodes_per_cell() as i64, b.len()))
        .map(|n| {
            offset += n;
            offset
        })
        .collect();
    let types: Vec<u8> = mesh.blocks.iter().flat_map(|b| std::iter::repeat_n(b.kind.vtk_id(), b.len())).collect();

    // Every array in file order, by section.
    let mut pd: Vec<(&str, Field<'_>)> = point_data.to_vec();
    pd.extend(set_flags.iter().map(|(n, f)| (n.as_str(), Field::Byte(f))));
    let mut cd: Vec<(&str, Field<'_>)> = cell_data.to_vec();
    if write_tags {
        cd.push(("tag", Field::Int(&tags)));
    }
    let points = [("Points", Field::Vector(&mesh.nodes))];
    let cells =
        [("connectivity", Field::Long(&conn)), ("offsets", Field::Long(&offsets)), ("types", Field::Byte(&types))];
    let sections: [(&str, &[(&str, Field<'_>)]); 4] =
        [("PointData", &pd), ("CellData", &cd), ("Points", &points), ("Cells", &cells)];

    // Binary payloads and their offsets in the appended data.
    let all = || sections.iter().flat_map(|(_, arrays)| arrays.iter());
    let compressed: Vec<Vec<u8>> = match format {
        VtuFormat::Zlib => all()
            .map(|(_, f)| {
                let mut raw = Vec::with_capacity(f.nbytes());
                f.write_le(&mut raw)?;
                zlib_blocks(&raw)
            })
            .collect::<io::Result<_>>()?,
        _ => Vec::new(),
    };
    let sizes: Vec<usize> = match format {
        VtuFormat::Zlib => compressed.iter().map(Vec::len).collect(),
        _ => all().map(|(_, f)| 8 + f.nbytes()).collect(),
    };

    crate::io::atomic_write(path, |w| {
        writeln!(w, "<?xml version=\"1.0\"?>")?;
        let compressor = if format == VtuFormat::Zlib { " compressor=\"vtkZLibDataCompressor\"" } else { "" };
        writeln!(
            w,
            "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\"{compressor}>"
        )?;
        writeln!(w, "  <UnstructuredGrid>")?;
        writeln!(w, "    <Piece NumberOfPoints=\"{np}\" NumberOfCells=\"{nc}\">")?;
        let mut k = 0;
        let mut at = 0usize;
        for (section, arrays) in sections {
            writeln!(w, "      <{section}>")?;
            for (name, f) in arrays {
                let ncomp = f.components();
                let comps = if ncomp > 1 { format!(" NumberOfComponents=\"{ncomp}\"") } else { String::new() };
                let head = format!("        <DataArray type=\"{}\" Name=\"{}\"{comps}", f.vtk_type(), xml_escape(name));
                if format == VtuFormat::Ascii {
                    writeln!(w, "{head} format=\"ascii\">")?;
                    f.write_values(w)?;
                    writeln!(w, "        </DataArray>")?;
                } else {
                    writeln!(w, "{head} format=\"appended\" offset=\"{at}\"/>")?;
                    at += sizes[k];
                }
                k += 1;
            }
            writeln!(w, "      </{section}>")?;
        }
        writeln!(w, "    </Piece>")?;
        writeln!(w, "  </UnstructuredGrid>")?;
        if format != VtuFormat::Ascii {
            write!(w, "  <AppendedData encoding=\"raw\">\n   _")?;
            match format {
                VtuFormat::Zlib => compressed.iter().try_for_each(|c| w.write_all(c))?,
                _ => {
                    for (_, f) in all() {
                        w.write_all(&(f.nbytes() as u64).to_le_bytes())?;
                        f.write_le(w)?;
                    }
                }
            }
            writeln!(w, "\n  </AppendedData>")?;
        }
        writeln!(w, "</VTKFile>")
    })
}

// ====================================================================== reader

/// Read a `.vtu` file. See the module documentation for what is supported.
pub fn read_vtu(path: &Path) -> Result<Mesh> {
    let bytes =
        std::fs::read(path).map_err(|e| Diagnostic::new(format!("cannot read mesh file: {e}")).in_file(path))?;
    parse_vtu(&bytes, path)
}

/// Parse the bytes of a `.vtu` file; `file` is only used in error messages.
pub fn parse_vtu(bytes: &[u8], file: &Path) -> Result<Mesh> {
    // Raw appended data is not text: the XML before it is parsed, the data is cut off.
    let (xml, appended) = split_appended(bytes);
    let text = String::from_utf8_lossy(xml);
    let doc = scan_document(&text, file)?;
    Reader { text: &text, file, doc, appended }.build()
}

/// Most elements any single preallocation reserves room for; larger inputs grow normally.
const MAX_PREALLOC: usize = 1 << 20;

/// Cell-data names used as cell tags, in order of preference.
const TAG_ARRAYS: [&str; 4] = ["tag", "block", "gmsh:physical", "CellEntityIds"];

/// Quote a value for an error message, shortened so that garbage input gives short messages.
fn show(s: &str) -> String {
    const MAX: usize = 40;
    if s.chars().count() <= MAX {
        format!("'{s}'")
    } else {
        let short: String = s.chars().take(MAX).collect();
        format!("'{short}...'")
    }
}

/// 1-based line number of byte offset `pos`.
fn line_of(text: &str, pos: usize) -> usize {
    text.as_bytes().iter().take(pos).filter(|&&b| b == b'\n').count() + 1
}

/// Split the file into its XML part, up to and including the `<AppendedData ...>` start tag,
/// and the appended data after its `_` marker (`Some(&[])` when the marker is missing).
fn split_appended(bytes: &[u8]) -> (&[u8], Option<&[u8]>) {
    let find = |hay: &[u8], pat: &[u8]| hay.windows(pat.len()).position(|w| w == pat);
    let Some(at) = find(bytes, b"<AppendedData") else { return (bytes, None) };
    let Some(gt) = bytes[at..].iter().position(|&b| b == b'>').map(|i| at + i + 1) else { return (bytes, None) };
    let rest = &bytes[gt..];
    let data = match rest.iter().position(|b| !b.is_ascii_whitespace()) {
        Some(i) if rest[i] == b'_' => &rest[i + 1..],
        _ => &[],
    };
    (&bytes[..gt], Some(data))
}

// ---------------------------------------------------------------------- document structure

/// A start tag with its (unescaped) attributes.
#[derive(Debug)]
struct Tag {
    name: String,
    attrs: Vec<(String, String)>,
    /// Byte offset of `<`.
    start: usize,
}

impl Tag {
    fn attr(&self, name: &str) -> Option<&str> {
        self.attrs.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Section {
    PointData,
    CellData,
    Points,
    Cells,
}

/// A `<DataArray>` inside a Piece section, not yet decoded.
#[derive(Debug)]
struct RawArray<'a> {
    section: Section,
    tag: Tag,
    /// Raw content between the start and end tags.
    content: &'a str,
    /// `Name` (empty if none).
    name: String,
}

#[derive(Debug)]
struct Document<'a> {
    root: Tag,
    piece: Tag,
    arrays: Vec<RawArray<'a>>,
    /// The `<AppendedData>` start tag, if any.
    appended: Option<Tag>,
}

/// Parse the XML (with `quick-xml`) and collect the VTKFile and Piece tags and the data
/// arrays of the piece. Scanning stops at `<AppendedData>`.
fn scan_document<'a>(text: &'a str, file: &Path) -> Result<Document<'a>> {
    use quick_xml::events::Event;
    let err_at =
        |pos: usize, msg: String| -> Error { Diagnostic::new(msg).in_file(file).at_line(line_of(text, pos)).into() };
    let mut rd = quick_xml::Reader::from_str(text);
    // End tags are matched below, with a message that names both.
    rd.config_mut().check_end_names = false;
    // Names of the open elements, outermost first.
    let mut stack: Vec<String> = Vec::new();
    let mut root: Option<Tag> = None;
    let mut grid = false;
    let mut piece: Option<Tag> = None;
    let mut arrays: Vec<RawArray<'a>> = Vec::new();
    let mut appended: Option<Tag> = None;
    // The data array whose end tag is awaited (index into `arrays`), and where its data
    // starts (after any element nested in it).
    let mut open_array: Option<usize> = None;
    let mut content_from = 0usize;
    loop {
        let pos = rd.buffer_position() as usize;
        let ev = rd.read_event().map_err(|e| {
            let at = (rd.error_position() as usize).min(text.len());
            err_at(at, format!("malformed XML: {e}"))
        })?;
        let end = rd.buffer_position() as usize;
        match ev {
            Event::Eof => break,
            Event::Start(ref t) | Event::Empty(ref t) => {
                let self_closing = matches!(ev, Event::Empty(_));
                let name = t.name().0.to_string();
                let mut attrs = Vec::new();
                for a in t.attributes() {
                    let a = a.map_err(|e| err_at(pos, format!("malformed tag <{name}>: {e}")))?;
                    let key = a.key.0.to_string();
                    let value = a
                        .normalized_value(quick_xml::XmlVersion::Implicit1_0)
                        .map_err(|e| err_at(pos, format!("malformed attribute {key} of <{name}>: {e}")))?;
                    attrs.push((key, value.into_owned()));
                }
                let tag = Tag { name, attrs, start: pos };
                if open_array.is_some() {
                    // ParaView puts <InformationKey> elements inside data arrays.
                    if !self_closing {
                        stack.push(tag.name);
                    }
                    continue;
                }
                let parent = stack.last().map(String::as_str);
                let grandparent = stack.len().checked_sub(2).and_then(|i| stack.get(i)).map(String::as_str);
                let name = tag.name.clone();
                match (parent, name.as_str()) {
                    (None, "VTKFile") if root.is_none() => {
                        let ty = tag.attr("type").unwrap_or("");
                        if ty != "UnstructuredGrid" {
                            return Err(err_at(
                                pos,
                                format!(
                                    "<VTKFile type={}> is not supported: expected type 'UnstructuredGrid'",
                                    show(ty)
                                ),
                            ));
                        }
                        root = Some(tag);
                    }
                    (None, _) => {
                        let what =
                            if root.is_some() { "a second root element" } else { "not a VTK XML file: root element" };
                        return Err(err_at(pos, format!("{what} <{name}>, expected <VTKFile>")));
                    }
                    (Some("VTKFile"), "UnstructuredGrid") => grid = true,
                    // The appended data was cut off (see `split_appended`): the XML ends here.
                    (Some("VTKFile"), "AppendedData") => {
                        appended = Some(tag);
                        return finish_scan(root, piece, arrays, appended, file, grid);
                    }
                    (Some("UnstructuredGrid"), "Piece") => {
                        if piece.is_some() {
                            return Err(err_at(pos, "more than one <Piece> is not supported".to_string()));
                        }
                        piece = Some(tag);
                    }
                    (Some(p), "DataArray") if grandparent == Some("Piece") => {
                        let section = match p {
                            "PointData" => Some(Section::PointData),
                            "CellData" => Some(Section::CellData),
                            "Points" => Some(Section::Points),
                            "Cells" => Some(Section::Cells),
                            _ => None,
                        };
                        if let Some(section) = section {
                            let aname = tag.attr("Name").unwrap_or("").to_string();
                            arrays.push(RawArray { section, tag, content: "", name: aname });
                            if !self_closing {
                                open_array = Some(arrays.len() - 1);
                                content_from = end;
                            }
                        }
                    }
                    _ => {}
                }
                if !self_closing {
                    stack.push(name);
                }
            }
            Event::End(ref e) => {
                let name = e.name().0.to_string();
                match stack.pop() {
                    Some(open) if open == name => {}
                    Some(open) => {
                        return Err(err_at(pos, format!("mismatched closing tag </{name}>, expected </{open}>")));
                    }
                    None => return Err(err_at(pos, format!("unexpected closing tag </{name}>"))),
                }
                if open_array.is_some() && name != "DataArray" {
                    content_from = end; // the end of an element nested in the array
                } else if let Some(a) = open_array.take().and_then(|i| arrays.get_mut(i)) {
                    a.content = text.get(content_from..pos).unwrap_or("");
                }
            }
            _ => {}
        }
    }
    if let Some(open) = stack.last() {
        return Err(err_at(text.len(), format!("unexpected end of file: <{open}> is not closed (truncated file?)")));
    }
    finish_scan(root, piece, arrays, appended, file, grid)
}

fn finish_scan<'a>(
    root: Option<Tag>,
    piece: Option<Tag>,
    arrays: Vec<RawArray<'a>>,
    appended: Option<Tag>,
    file: &Path,
    grid: bool,
) -> Result<Document<'a>> {
    let fail = |msg: &str| -> Error { Diagnostic::new(msg).in_file(file).into() };
    let root = root.ok_or_else(|| fail("not a VTK XML file: no <VTKFile> element"))?;
    if !grid {
        return Err(fail("no <UnstructuredGrid> element in <VTKFile>"));
    }
    let piece = piece.ok_or_else(|| fail("no <Piece> element in <UnstructuredGrid>"))?;
    Ok(Document { root, piece, arrays, appended })
}

// ---------------------------------------------------------------------- data arrays

/// VTK scalar types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "Int8" | "Char" => Scalar::I8,
            "UInt8" | "UnsignedChar" => Scalar::U8,
            "Int16" | "Short" => Scalar::I16,
            "UInt16" | "UnsignedShort" => Scalar::U16,
            "Int32" | "Int" => Scalar::I32,
            "UInt32" | "UnsignedInt" => Scalar::U32,
            "Int64" | "Long" | "LongLong" | "IdType" => Scalar::I64,
            "UInt64" | "UnsignedLong" | "UnsignedLongLong" => Scalar::U64,
            "Float32" | "Float" => Scalar::F32,
            "Float64" | "Double" => Scalar::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::I64 | Scalar::U64 | Scalar::F64 => 8,
        }
    }
    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
    fn signed(self) -> bool {
        matches!(self, Scalar::I8 | Scalar::I16 | Scalar::I32 | Scalar::I64)
    }
    /// Range of values representable in both the type and `i64`.
    fn int_range(self) -> (i64, i64) {
        match self {
            Scalar::I8 => (i8::MIN as i64, i8::MAX as i64),
            Scalar::U8 => (0, u8::MAX as i64),
            Scalar::I16 => (i16::MIN as i64, i16::MAX as i64),
            Scalar::U16 => (0, u16::MAX as i64),
            Scalar::I32 => (i32::MIN as i64, i32::MAX as i64),
            Scalar::U32 => (0, u32::MAX as i64),
            Scalar::I64 | Scalar::F32 | Scalar::F64 => (i64::MIN, i64::MAX),
            Scalar::U64 => (0, i64::MAX),
        }
    }
}

/// Decoded array values.
#[derive(Debug)]
enum Values {
    Int(Vec<i64>),
    Float(Vec<f64>),
}

/// Read `bytes` (1 to 8 of them) as an unsigned integer.
fn uint_from(bytes: &[u8], little: bool) -> u64 {
    let fold = |v: u64, &b: &u8| (v << 8) | b as u64;
    if little {
        bytes.iter().rev().fold(0, fold)
    } else {
        bytes.iter().fold(0, fold)
    }
}

/// Base64 as VTK writes it: standard alphabet, padding optional at the very end.
const B64: base64::engine::GeneralPurpose = base64::engine::GeneralPurpose::new(
    &base64::alphabet::STANDARD,
    base64::engine::GeneralPurposeConfig::new()
        .with_decode_padding_mode(base64::engine::DecodePaddingMode::Indifferent)
        .with_decode_allow_trailing_bits(true),
);

/// Decode base64, ignoring whitespace. Padding may also appear in the middle: VTK writers
/// encode the size header and the data of an array either as one stream or as two padded
/// ones, so each padded segment is decoded on its own.
fn base64_decode(s: &[u8]) -> std::result::Result<Vec<u8>, String> {
    let clean: Vec<u8> = s.iter().copied().filter(|b| !b.is_ascii_whitespace()).collect();
    let mut out = Vec::with_capacity(clean.len() / 4 * 3 + 3);
    let mut rest = clean.as_slice();
    while !rest.is_empty() {
        let mut end = rest.iter().position(|&b| b == b'=').unwrap_or(rest.len());
        while rest.get(end) == Some(&b'=') {
            end += 1;
        }
        B64.decode_vec(&rest[..end], &mut out).map_err(|e| match e {
            base64::DecodeError::InvalidByte(_, b) => format!("invalid base64 character {:?}", b as char),
            e => format!("invalid base64 data: {e}"),
        })?;
        // Padding closes a segment only at a whole quad; the engine alone would accept "QU=".
        if rest[..end].last() == Some(&b'=') && end % 4 != 0 {
            return Err(format!(
                "invalid base64 data: padding '=' at offset {} is not at the end of a 4-character group",
                clean.len() - rest.len() + end - 1
            ));
        }
        rest = &rest[end..];
    }
    Ok(out)
}

/// VTK's data compressors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Compressor {
    Zlib,
    Lz4,
    Lzma,
}

/// A `Write` that refuses more than `left` bytes (bounds what a decompressor may produce).
struct Capped {
    out: Vec<u8>,
    left: usize,
}

impl Write for Capped {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if buf.len() > self.left {
            return Err(io::Error::other("more data than the block header says"));
        }
        self.left -= buf.len();
        self.out.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// Decompress one block that must give exactly `size` bytes.
fn decompress(c: Compressor, block: &[u8], size: usize) -> std::result::Result<Vec<u8>, String> {
    let out = match c {
        Compressor::Zlib => {
            let mut out = Vec::with_capacity(size.min(8 * MAX_PREALLOC));
            flate2::read::ZlibDecoder::new(block)
                .take(size as u64 + 1)
                .read_to_end(&mut out)
                .map_err(|e| format!("zlib: {e}"))?;
            out
        }
        Compressor::Lz4 => {
            // LZ4 expands at most 255-fold: a larger claimed size is not allocated.
            if size / 255 > block.len() + 16 {
                return Err(format!("an LZ4 block of {} bytes cannot hold {size} bytes", block.len()));
            }
            lz4_flex::block::decompress(block, size).map_err(|e| format!("lz4: {e}"))?
        }
        Compressor::Lzma => {
            let mut w = Capped { out: Vec::with_capacity(size.min(8 * MAX_PREALLOC)), left: size };
            lzma_rs::xz_decompress(&mut io::BufReader::new(block), &mut w).map_err(|e| format!("lzma: {e}"))?;
            w.out
        }
    };
    if out.len() != size {
        return Err(format!("a compressed block gives {} bytes, its header says {size}", out.len()));
    }
    Ok(out)
}

/// The data bytes of one binary array: `bytes` starts with the array's size header (and may
/// go on past its end). Uncompressed: `[nbytes]` then the data. Compressed:
/// `[nblocks][block size][last block size, 0 if full][compressed size of each block]` then
/// the blocks.
fn unpack(bytes: &[u8], little: bool, hb: usize, c: Option<Compressor>) -> std::result::Result<Vec<u8>, String> {
    let num = |i: usize| bytes.get(i * hb..(i + 1) * hb).map(|h| uint_from(h, little));
    let short = || "binary data is shorter than its size header".to_string();
    let Some(c) = c else {
        let n = num(0).ok_or_else(short)?;
        let data = &bytes[hb..];
        return usize::try_from(n)
            .ok()
            .and_then(|n| data.get(..n))
            .map(<[u8]>::to_vec)
            .ok_or_else(|| format!("size header says {n} bytes, but only {} follow", data.len()));
    };
    let nb = num(0).ok_or_else(short)?;
    let nb = usize::try_from(nb).ok().filter(|&n| n <= bytes.len() / hb).ok_or_else(|| {
        format!("compression header says {nb} blocks, more than the {} bytes of data can hold", bytes.len())
    })?;
    let (nu, np) = match (num(1), num(2)) {
        (Some(nu), Some(np)) => (nu, np),
        _ => return Err(short()),
    };
    let mut at = (3 + nb) * hb;
    let mut out = Vec::new();
    for k in 0..nb {
        let nc = num(3 + k).ok_or_else(short)?;
        let size = if k + 1 == nb && np != 0 { np } else { nu };
        let block = usize::try_from(nc)
            .ok()
            .and_then(|nc| bytes.get(at..at.checked_add(nc)?))
            .ok_or_else(|| format!("compressed block {k} of {nb} has {nc} bytes, more than the data that is left"))?;
        at += block.len();
        let size = usize::try_from(size).map_err(|_| format!("block size {size} is too large"))?;
        out.extend_from_slice(&decompress(c, block, size).map_err(|e| format!("block {k} of {nb}: {e}"))?);
    }
    Ok(out)
}

/// VTK cell types: name and dimension (0 for vertices and the empty cell).
fn vtk_cell(t: i64) -> Option<(&'static str, u8)> {
    Some(match t {
        0 => ("empty_cell", 0),
        1 => ("vertex", 0),
        2 => ("poly_vertex", 0),
        3 => ("line", 1),
        4 => ("poly_line", 1),
        5 => ("triangle", 2),
        6 => ("triangle_strip", 2),
        7 => ("polygon", 2),
        8 => ("pixel", 2),
        9 => ("quad", 2),
        10 => ("tetra", 3),
        11 => ("voxel", 3),
        12 => ("hexahedron", 3),
        13 => ("wedge", 3),
        14 => ("pyramid", 3),
        15 => ("pentagonal_prism", 3),
        16 => ("hexagonal_prism", 3),
        21 => ("quadratic_edge", 1),
        22 => ("quadratic_triangle", 2),
        23 => ("quadratic_quad", 2),
        24 => ("quadratic_tetra", 3),
        25 => ("quadratic_hexahedron", 3),
        26 => ("quadratic_wedge", 3),
        27 => ("quadratic_pyramid", 3),
        28 => ("biquadratic_quad", 2),
        29 => ("triquadratic_hexahedron", 3),
        30 => ("quadratic_linear_quad", 2),
        31 => ("quadratic_linear_wedge", 3),
        32 => ("biquadratic_quadratic_wedge", 3),
        33 => ("biquadratic_quadratic_hexahedron", 3),
        34 => ("biquadratic_triangle", 2),
        35 => ("cubic_line", 1),
        36 => ("quadratic_polygon", 2),
        37 => ("triquadratic_pyramid", 3),
        41 => ("convex_point_set", 3),
        42 => ("polyhedron", 3),
        51 => ("parametric_curve", 1),
        52 => ("parametric_surface", 2),
        53 => ("parametric_tri_surface", 2),
        54 => ("parametric_quad_surface", 2),
        55 => ("parametric_tetra_region", 3),
        56 => ("parametric_hex_region", 3),
        60 => ("higher_order_edge", 1),
        61 => ("higher_order_triangle", 2),
        62 => ("higher_order_quad", 2),
        63 => ("higher_order_polygon", 2),
        64 => ("higher_order_tetrahedron", 3),
        65 => ("higher_order_wedge", 3),
        66 => ("higher_order_pyramid", 3),
        67 => ("higher_order_hexahedron", 3),
        68 => ("lagrange_curve", 1),
        69 => ("lagrange_triangle", 2),
        70 => ("lagrange_quadrilateral", 2),
        71 => ("lagrange_tetrahedron", 3),
        72 => ("lagrange_hexahedron", 3),
        73 => ("lagrange_wedge", 3),
        74 => ("lagrange_pyramid", 3),
        75 => ("bezier_curve", 1),
        76 => ("bezier_triangle", 2),
        77 => ("bezier_quadrilateral", 2),
        78 => ("bezier_tetrahedron", 3),
        79 => ("bezier_hexahedron", 3),
        80 => ("bezier_wedge", 3),
        81 => ("bezier_pyramid", 3),
        _ => return None,
    })
}

/// Voxel (VTK 11) nodes in hexahedron order: a voxel numbers its corners x fastest, then y,
/// then z, while a hexahedron goes round the bottom face.
const VOXEL_TO_HEX: [usize; 8] = [0, 1, 3, 2, 4, 5, 7, 6];

struct Reader<'a> {
    text: &'a str,
    file: &'a Path,
    doc: Document<'a>,
    /// The bytes after the `_` of `<AppendedData>`.
    appended: Option<&'a [u8]>,
}

struct Encoding {
    little: bool,
    header_bytes: usize,
    compressor: Option<Compressor>,
}

impl<'a> Reader<'a> {
    fn err_at(&self, pos: usize, msg: impl Into<String>) -> Error {
        Diagnostic::new(msg).in_file(self.file).at_line(line_of(self.text, pos)).into()
    }

    /// An error about array `a`, located at its start tag unless `pos` is given.
    fn array_err(&self, a: &RawArray<'_>, pos: Option<usize>, msg: impl std::fmt::Display) -> Error {
        let label = if a.name.is_empty() {
            match a.section {
                Section::Points => "<Points> <DataArray>".to_string(),
                _ => "<DataArray> without a Name".to_string(),
            }
        } else {
            format!("<DataArray Name={}>", show(&a.name))
        };
        self.err_at(pos.unwrap_or(a.tag.start), format!("{label}: {msg}"))
    }

    fn offset_of(&self, sub: &str) -> usize {
        (sub.as_ptr() as usize).saturating_sub(self.text.as_ptr() as usize)
    }

    fn encoding(&self) -> Result<Encoding> {
        let root = &self.doc.root;
        let little = match root.attr("byte_order") {
            None | Some("LittleEndian") => true,
            Some("BigEndian") => false,
            Some(other) => {
                return Err(self.err_at(
                    root.start,
                    format!("<VTKFile byte_order={}> is not LittleEndian or BigEndian", show(other)),
                ))
            }
        };
        let header_bytes = match root.attr("header_type") {
            None | Some("UInt32") => 4,
            Some("UInt64") => 8,
            Some(other) => {
                return Err(
                    self.err_at(root.start, format!("<VTKFile header_type={}> is not UInt32 or UInt64", show(other)))
                )
            }
        };
        let compressor = match root.attr("compressor").map(str::trim) {
            None | Some("") => None,
            Some("vtkZLibDataCompressor") => Some(Compressor::Zlib),
            Some("vtkLZ4DataCompressor") => Some(Compressor::Lz4),
            Some("vtkLZMADataCompressor") => Some(Compressor::Lzma),
            Some(other) => {
                return Err(self.err_at(
                    root.start,
                    format!(
                        "<VTKFile compressor={}> is not supported: expected vtkZLibDataCompressor, \
                         vtkLZ4DataCompressor or vtkLZMADataCompressor",
                        show(other)
                    ),
                ))
            }
        };
        Ok(Encoding { little, header_bytes, compressor })
    }

    fn components(&self, a: &RawArray<'_>) -> Result<usize> {
        match a.tag.attr("NumberOfComponents").map(str::trim) {
            None | Some("") => Ok(1),
            Some(s) => match s.parse::<usize>() {
                Ok(n) if n >= 1 => Ok(n),
                _ => Err(self.array_err(a, None, format!("NumberOfComponents={} is not a positive integer", show(s)))),
            },
        }
    }

    fn decode(&self, a: &RawArray<'_>, enc: &Encoding) -> Result<Values> {
        let ty_name = a.tag.attr("type").unwrap_or("");
        let ty = Scalar::parse(ty_name)
            .ok_or_else(|| self.array_err(a, None, format!("unsupported type={}", show(ty_name))))?;
        match a.tag.attr("format").unwrap_or("ascii") {
            "ascii" => self.decode_ascii(a, ty),
            "binary" => {
                let bytes = base64_decode(a.content.as_bytes()).map_err(|e| self.array_err(a, None, e))?;
                let data = unpack(&bytes, enc.little, enc.header_bytes, enc.compressor)
                    .map_err(|e| self.array_err(a, None, e))?;
                self.decode_bytes(a, ty, enc, &data)
            }
            "appended" => {
                let data = self.appended_bytes(a, enc)?;
                self.decode_bytes(a, ty, enc, &data)
            }
            other => Err(self.array_err(a, None, format!("unknown format={}", show(other)))),
        }
    }

    /// The data of an array stored in `<AppendedData>` at its `offset`.
    fn appended_bytes(&self, a: &RawArray<'_>, enc: &Encoding) -> Result<Vec<u8>> {
        let (Some(tag), Some(data)) = (&self.doc.appended, self.appended) else {
            return Err(self.array_err(a, None, "format='appended', but the file has no <AppendedData>"));
        };
        let offset_of = |a: &RawArray<'_>| a.tag.attr("offset").and_then(|s| s.trim().parse::<usize>().ok());
        let offset = offset_of(a).ok_or_else(|| {
            self.array_err(
                a,
                None,
                format!("format='appended' needs an offset, found {}", show(a.tag.attr("offset").unwrap_or("(none)"))),
            )
        })?;
        let encoding = tag.attr("encoding").unwrap_or("");
        let fail = |e: String| self.array_err(a, None, format!("appended data at offset {offset}: {e}"));
        match encoding {
            "raw" => {
                let bytes = data.get(offset..).ok_or_else(|| fail(format!("only {} bytes of data", data.len())))?;
                unpack(bytes, enc.little, enc.header_bytes, enc.compressor).map_err(fail)
            }
            "base64" => {
                // The array's text runs to the next array's offset (or to the end tag).
                let end = data.iter().position(|&b| b == b'<').unwrap_or(data.len());
                let next = self
                    .doc
                    .arrays
                    .iter()
                    .filter(|b| b.tag.attr("format") == Some("appended"))
                    .filter_map(offset_of)
                    .filter(|&o| o > offset)
                    .min()
                    .unwrap_or(end)
                    .min(end);
                let text = data.get(offset..next).ok_or_else(|| fail(format!("only {end} characters of data")))?;
                let bytes = base64_decode(text).map_err(fail)?;
                unpack(&bytes, enc.little, enc.header_bytes, enc.compressor).map_err(fail)
            }
            other => Err(self.err_at(
                tag.start,
                format!("<AppendedData encoding={}> is not supported: expected 'raw' or 'base64'", show(other)),
            )),
        }
    }

    fn decode_ascii(&self, a: &RawArray<'_>, ty: Scalar) -> Result<Values> {
        let cap = (a.content.len() / 2 + 1).min(MAX_PREALLOC);
        let words = a.content.split_ascii_whitespace();
        if ty.is_float() {
            let mut v = Vec::with_capacity(cap);
            for (i, w) in words.enumerate() {
                match w.parse::<f64>() {
                    Ok(x) => v.push(x),
                    Err(_) => {
                        return Err(self.array_err(
                            a,
                            Some(self.offset_of(w)),
                            format!("value {i} = {} is not a number", show(w)),
                        ))
                    }
                }
            }
            Ok(Values::Float(v))
        } else {
            let (lo, hi) = ty.int_range();
            let mut v = Vec::with_capacity(cap);
            for (i, w) in words.enumerate() {
                match w.parse::<i64>() {
                    Ok(x) if (lo..=hi).contains(&x) => v.push(x),
                    _ => {
                        return Err(self.array_err(
                            a,
                            Some(self.offset_of(w)),
                            format!("value {i} = {} is not an integer in the range of its type", show(w)),
                        ))
                    }
                }
            }
            Ok(Values::Int(v))
        }
    }

    /// Values from decoded (and decompressed) binary data.
    fn decode_bytes(&self, a: &RawArray<'_>, ty: Scalar, enc: &Encoding, data: &[u8]) -> Result<Values> {
        let size = ty.size();
        if data.len() % size != 0 {
            return Err(self.array_err(a, None, format!("{} data bytes are not a multiple of {size}", data.len())));
        }
        let words = data.chunks_exact(size).map(|c| uint_from(c, enc.little));
        Ok(match ty {
            Scalar::F32 => Values::Float(words.map(|u| f32::from_bits(u as u32) as f64).collect()),
            Scalar::F64 => Values::Float(words.map(f64::from_bits).collect()),
            _ if ty.signed() => {
                let shift = 64 - 8 * size as u32;
                Values::Int(words.map(|u| ((u << shift) as i64) >> shift).collect())
            }
            _ => {
                let mut v = Vec::with_capacity(data.len() / size);
                for (i, u) in words.enumerate() {
                    let x = i64::try_from(u)
                        .map_err(|_| self.array_err(a, None, format!("value {i} = {u} is too large")))?;
                    v.push(x);
                }
                Values::Int(v)
            }
        })
    }

    /// Decode an array that must hold integers (integral floats are accepted).
    fn ints(&self, a: &RawArray<'_>, enc: &Encoding) -> Result<Vec<i64>> {
        match self.decode(a, enc)? {
            Values::Int(v) => Ok(v),
            Values::Float(v) => v
                .iter()
                .enumerate()
                .map(|(i, &x)| {
                    if x.is_finite() && x.fract() == 0.0 && x.abs() < 9.0e18 {
                        Ok(x as i64)
                    } else {
                        Err(self.array_err(a, None, format!("value {i} = {x} is not an integer")))
                    }
                })
                .collect(),
        }
    }

    fn floats(&self, a: &RawArray<'_>, enc: &Encoding) -> Result<Vec<f64>> {
        Ok(match self.decode(a, enc)? {
            Values::Float(v) => v,
            Values::Int(v) => v.into_iter().map(|x| x as f64).collect(),
        })
    }

    fn array(&self, section: Section, name: &str) -> Option<&RawArray<'a>> {
        self.doc.arrays.iter().find(|a| a.section == section && a.name == name)
    }

    fn piece_count(&self, attr: &str) -> Result<usize> {
        let piece = &self.doc.piece;
        let v = piece.attr(attr).map(str::trim);
        match v.map(str::parse::<usize>) {
            Some(Ok(n)) => Ok(n),
            _ => Err(self.err_at(
                piece.start,
                format!("<Piece {attr}={}> is not a non-negative integer", show(v.unwrap_or("(missing)"))),
            )),
        }
    }

    fn check_len(&self, a: &RawArray<'_>, len: usize, want: usize, what: &str) -> Result<()> {
        if len != want {
            return Err(self.array_err(a, None, format!("has {len} values, expected {want} ({what})")));
        }
        Ok(())
    }

    fn build(self) -> Result<Mesh> {
        let enc = self.encoding()?;
        let np = self.piece_count("NumberOfPoints")?;
        let nc = self.piece_count("NumberOfCells")?;

        // Points.
        let mut nodes = Vec::new();
        match self.doc.arrays.iter().find(|a| a.section == Section::Points) {
            Some(a) => {
                let ncomp = self.components(a)?;
                if ncomp != 3 {
                    return Err(self.array_err(a, None, format!("points need NumberOfComponents=3, found {ncomp}")));
                }
                let v = self.floats(a, &enc)?;
                let want = np.saturating_mul(3);
                self.check_len(a, v.len(), want, &format!("3 per point, NumberOfPoints={np}"))?;
                nodes.reserve(np.min(MAX_PREALLOC));
                for (i, c) in v.chunks_exact(3).enumerate() {
                    if let Some(bad) = c.iter().find(|x| !x.is_finite()) {
                        return Err(self.array_err(a, None, format!("point {i} has a non-finite coordinate {bad}")));
                    }
                    nodes.push([c[0], c[1], c[2]]);
                }
            }
            None if np == 0 => {}
            None => {
                return Err(self
                    .err_at(self.doc.piece.start, format!("<Piece NumberOfPoints={np}> has no <Points> data array")))
            }
        }

        // Cells.
        let get = |name: &str| -> Result<Option<(&RawArray<'a>, Vec<i64>)>> {
            match self.array(Section::Cells, name) {
                Some(a) => Ok(Some((a, self.ints(a, &enc)?))),
                None if nc == 0 => Ok(None),
                None => Err(self.err_at(
                    self.doc.piece.start,
                    format!("<Cells> has no <DataArray Name='{name}'> but NumberOfCells={nc}"),
                )),
            }
        };
        let conn = get("connectivity")?;
        let offsets = get("offsets")?;
        let types = get("types")?;
        // Per kept cell: (kind, index of the cell in the file).
        let mut builders: Vec<(CellKind, Vec<usize>, Vec<usize>)> = Vec::new();
        if let (Some((ca, conn)), Some((oa, mut offsets)), Some((ta, types))) = (conn, offsets, types) {
            // VTK >= 9 keeps a leading 0 in memory; tolerate files that carry it.
            if offsets.len() == nc + 1 && offsets.first() == Some(&0) {
                offsets.remove(0);
            }
            self.check_len(oa, offsets.len(), nc, &format!("one per cell, NumberOfCells={nc}"))?;
            self.check_len(ta, types.len(), nc, &format!("one per cell, NumberOfCells={nc}"))?;
            let mut start = 0usize;
            for (i, (&end, &ty)) in offsets.iter().zip(&types).enumerate() {
                let end = usize::try_from(end).ok().filter(|&e| e >= start && e <= conn.len()).ok_or_else(|| {
                    self.array_err(
                        oa,
                        None,
                        format!(
                            "offset of cell {i} = {end} is invalid (previous offset {start}, connectivity has {} entries)",
                            conn.len()
                        ),
                    )
                })?;
                let nodes_of_cell = conn.get(start..end).unwrap_or(&[]);
                start = end;
                let Some((tname, dim)) = vtk_cell(ty) else {
                    return Err(self.array_err(ta, None, format!("cell {i} has unknown VTK cell type {ty}")));
                };
                let (kind, order): (CellKind, &[usize]) = match ty {
                    12 => (CellKind::Hex8, &[0, 1, 2, 3, 4, 5, 6, 7]),
                    11 => (CellKind::Hex8, &VOXEL_TO_HEX),
                    10 => (CellKind::Tet4, &[0, 1, 2, 3]),
                    _ if dim == 3 => {
                        return Err(self.array_err(
                            ta,
                            None,
                            format!(
                                "cell {i} has unsupported 3D cell type {ty} ({tname}); only 12 (hexahedron), \
                                 11 (voxel) and 10 (tetra) are supported"
                            ),
                        ))
                    }
                    _ => continue, // 2D, 1D and vertex cells carry no volume: ignored
                };
                if nodes_of_cell.len() != order.len() {
                    return Err(self.array_err(
                        oa,
                        None,
                        format!(
                            "cell {i} of type {ty} ({tname}) has {} nodes, expected {}",
                            nodes_of_cell.len(),
                            order.len()
                        ),
                    ));
                }
                let bi = match builders.iter().position(|b| b.0 == kind) {
                    Some(bi) => bi,
                    None => {
                        builders.push((kind, Vec::new(), Vec::new()));
                        builders.len() - 1
                    }
                };
                for &k in order {
                    let v = nodes_of_cell.get(k).copied().unwrap_or(-1);
                    let idx = usize::try_from(v).ok().filter(|&v| v < nodes.len()).ok_or_else(|| {
                        self.array_err(
                            ca,
                            None,
                            format!("cell {i} refers to point {v}, but there are {} points", nodes.len()),
                        )
                    })?;
                    builders[bi].1.push(idx);
                }
                builders[bi].2.push(i);
            }
        }
        if builders.is_empty() {
            return Err(Diagnostic::new("no volume cells (VTK type 12 hexahedron or 10 tetra) in the file")
                .in_file(self.file)
                .into());
        }

        // Tags: the first preferred cell-data array that exists.
        let tag_values = match TAG_ARRAYS.iter().find_map(|n| self.array(Section::CellData, n)) {
            Some(a) => {
                let ncomp = self.components(a)?;
                if ncomp != 1 {
                    return Err(self.array_err(a, None, format!("cell tags need 1 component, found {ncomp}")));
                }
                let v = self.ints(a, &enc)?;
                self.check_len(a, v.len(), nc, &format!("one per cell, NumberOfCells={nc}"))?;
                let mut t = Vec::with_capacity(v.len());
                for (i, &x) in v.iter().enumerate() {
                    t.push(
                        i32::try_from(x)
                            .map_err(|_| self.array_err(a, None, format!("tag of cell {i} = {x} is out of range")))?,
                    );
                }
                Some(t)
            }
            None => None,
        };
        // A cell's id is its index in the file. Where the blocks hold the cells in file order
        // (one kind, or the kinds one after the other), that is its position in the blocks too,
        // and no ids are kept.
        let in_order = builders.iter().flat_map(|b| b.2.iter()).enumerate().all(|(k, &c)| k == c);
        let blocks = builders
            .into_iter()
            .map(|(kind, conn, cells)| {
                let tags = match &tag_values {
                    Some(t) => cells.iter().map(|&c| t.get(c).copied().unwrap_or(0)).collect(),
                    None => vec![0; cells.len()],
                };
                let ids = if in_order { Vec::new() } else { cells.iter().map(|&c| c as u64).collect() };
                CellBlock { kind, conn, tags, ids }
            })
            .collect();

        // Node sets from `set_<name>` point data.
        let mut node_sets = BTreeMap::new();
        for a in self.doc.arrays.iter().filter(|a| a.section == Section::PointData) {
            let Some(set) = a.name.strip_prefix("set_").filter(|s| !s.is_empty()) else { continue };
            if node_sets.contains_key(set) {
                continue; // a repeated name: the first array wins
            }
            let ncomp = self.components(a)?;
            if ncomp != 1 {
                return Err(self.array_err(a, None, format!("node set arrays need 1 component, found {ncomp}")));
            }
            let members: Vec<usize> = match self.decode(a, &enc)? {
                Values::Int(v) => {
                    self.check_len(a, v.len(), np, &format!("one per point, NumberOfPoints={np}"))?;
                    (0..v.len()).filter(|&i| v[i] != 0).collect()
                }
                Values::Float(v) => {
                    self.check_len(a, v.len(), np, &format!("one per point, NumberOfPoints={np}"))?;
                    (0..v.len()).filter(|&i| v[i] != 0.0).collect()
                }
            };
            node_sets.insert(set.to_string(), members);
        }

        Ok(Mesh { nodes, blocks, node_sets, tag_names: BTreeMap::new(), node_ids: Vec::new() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::{box_hex8, hex_to_tet};
    use std::path::PathBuf;

    fn p() -> &'static Path {
        Path::new("test.vtu")
    }

    /// A fresh scratch directory for one test.
    fn scratch(test: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tled-vtu-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn parse(text: &str) -> Result<Mesh> {
        parse_vtu(text.as_bytes(), p())
    }

    fn err(text: &str) -> Error {
        match parse(text) {
            Ok(m) => panic!("expected an error, got {m:?} for:\n{text}"),
            Err(e) => e,
        }
    }

    fn sample_mesh() -> Mesh {
        let mut m = box_hex8([0.0, -1.0, 0.5], [1.0, 2.0, 3.0], [2, 3, 4]);
        // Values that only survive an exact round trip.
        m.nodes[1][0] = 0.1 + 0.2;
        m.nodes[2][1] = 1.0 / 3.0;
        m.nodes[3][2] = -1.0e-300;
        m.nodes[4][0] = 6.02e23;
        m.nodes[5][1] = f64::MIN_POSITIVE;
        m.nodes[6][2] = -0.0;
        let bottom: Vec<usize> = (0..m.nodes.len()).filter(|&i| m.nodes[i][2] == 0.5).collect();
        m.node_sets.insert("bottom".into(), bottom);
        m.node_sets.insert("empty".into(), vec![]);
        m.node_sets.insert("a \"quoted\" & <odd> name".into(), vec![0, 7]);
        for (i, t) in m.blocks[0].tags.iter_mut().enumerate() {
            *t = i as i32 - 5;
        }
        m
    }

    const FORMATS: [VtuFormat; 3] = [VtuFormat::Ascii, VtuFormat::Binary, VtuFormat::Zlib];

    #[test]
    fn round_trip_box_hex8() {
        let dir = scratch("round_trip");
        let m = sample_mesh();
        let path = dir.join("box.vtu");
        for format in FORMATS {
            write_vtu_as(&path, &m, &[], &[], format).unwrap();
            let back = read_vtu(&path).unwrap();
            assert_eq!(back, m, "{format:?}");
        }
        if let Some(out) = std::env::var_os("TLED_VTU_OUT") {
            // For checking the writer with external tools (meshio, ParaView).
            let u: Vec<[f64; 3]> = m.nodes.iter().map(|x| [x[0], 2.0 * x[1], -x[2]]).collect();
            let s: Vec<f64> = (0..m.num_nodes()).map(|i| i as f64 * 0.5).collect();
            let c: Vec<i32> = (0..m.num_cells() as i32).collect();
            let pd = [("u", Field::Vector(&u)), ("s", Field::Scalar(&s))];
            write_vtu(Path::new(&out), &m, &pd, &[("cell id", Field::Int(&c))]).unwrap();
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn round_trip_mixed_blocks_and_fields() {
        let dir = scratch("mixed");
        let hex = box_hex8([0.0; 3], [1.0; 3], [1, 1, 1]);
        let tet = hex_to_tet(&box_hex8([1.0, 0.0, 0.0], [1.0; 3], [1, 1, 1]));
        // Two disjoint pieces: a hex block and a tet block with their own nodes.
        let mut m = hex.clone();
        let off = m.nodes.len();
        m.nodes.extend(&tet.nodes);
        let mut tb = tet.blocks[0].clone();
        tb.conn.iter_mut().for_each(|i| *i += off);
        tb.tags.iter_mut().enumerate().for_each(|(i, t)| *t = 100 + i as i32);
        m.blocks.push(tb);
        m.blocks[0].tags = vec![7];
        let path = dir.join("mixed.vtu");
        let u: Vec<[f64; 3]> = m.nodes.iter().map(|x| [x[0], x[1] * 2.0, f64::NAN]).collect();
        let flag: Vec<u8> = (0..m.num_nodes()).map(|i| (i % 3 == 0) as u8).collect();
        let quality: Vec<f64> = (0..m.num_cells()).map(|i| i as f64 / 7.0).collect();
        for format in FORMATS {
            write_vtu_as(
                &path,
                &m,
                &[("displacement", Field::Vector(&u)), ("set_flagged", Field::Byte(&flag))],
                &[("quality", Field::Scalar(&quality))],
                format,
            )
            .unwrap();
            let back = read_vtu(&path).unwrap();
            assert_eq!(back.nodes, m.nodes);
            assert_eq!(back.blocks, m.blocks);
            // The explicit set_flagged field is read back as a node set.
            assert_eq!(back.node_sets["flagged"], (0..m.num_nodes()).filter(|i| i % 3 == 0).collect::<Vec<_>>());
        }
        // The last write above was binary; check the text of an ASCII one.
        write_vtu_as(
            &path,
            &m,
            &[("displacement", Field::Vector(&u)), ("set_flagged", Field::Byte(&flag))],
            &[("quality", Field::Scalar(&quality))],
            VtuFormat::Ascii,
        )
        .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("Name=\"displacement\" NumberOfComponents=\"3\""));
        assert!(text.contains("NaN"));
        // An explicit "tag" cell field replaces the implicit one.
        let t: Vec<i32> = vec![1; m.num_cells()];
        write_vtu(&path, &m, &[], &[("tag", Field::Int(&t))]).unwrap();
        let back = read_vtu(&path).unwrap();
        assert!(back.blocks.iter().all(|b| b.tags.iter().all(|&x| x == 1)));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn writer_rejects_bad_fields() {
        let dir = scratch("bad_fields");
        let m = box_hex8([0.0; 3], [1.0; 3], [1, 1, 1]);
        let path = dir.join("bad.vtu");
        let short = [0.0; 3];
        let e = write_vtu(&path, &m, &[("s", Field::Scalar(&short))], &[]).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidInput);
        assert!(e.to_string().contains("'s' has 3 values, expected 8"), "{e}");
        let c = [1i32];
        let e = write_vtu(&path, &m, &[], &[("c", Field::Int(&c)), ("c", Field::Int(&c))]).unwrap_err();
        assert!(e.to_string().contains("given twice"), "{e}");
        let mut broken = m.clone();
        broken.blocks[0].conn[3] = 99;
        let e = write_vtu(&path, &broken, &[], &[]).unwrap_err();
        assert!(e.to_string().contains("node index 99"), "{e}");
        assert!(!path.exists(), "nothing is written on error");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A hand-written ASCII file exercising the tolerant scanner: single quotes, attributes in
    /// any order, comments, a DOCTYPE, self-closing elements, CRLF, voxel and ignored
    /// triangle/line cells, float-valued CellEntityIds tags and set arrays.
    const ASCII: &str = "<?xml version='1.0' encoding='utf-8'?>\r\n\
<!DOCTYPE whatever>\r\n\
<!-- a comment with <tags> inside -->\r\n\
<VTKFile byte_order = 'LittleEndian' type='UnstructuredGrid' version=\"0.1\">\r\n\
  <UnstructuredGrid>\r\n\
    <FieldData><DataArray type='Int32' Name='TIME' NumberOfTuples='1' format='ascii'>3</DataArray></FieldData>\r\n\
    <Piece NumberOfCells='4' NumberOfPoints='9' >\r\n\
      <PointData Scalars='set_top'>\r\n\
        <DataArray Name='set_top' format='ascii' type='Float32'>0 0 0 0 1 1 1 1 0.5</DataArray>\r\n\
        <DataArray Name='unused' format='ascii' type='Int8' />\r\n\
        <DataArray Name='other' type='Float64' NumberOfComponents='2' format='ascii'>1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18</DataArray>\r\n\
      </PointData>\r\n\
      <CellData>\r\n\
        <DataArray type='Float64' Name='CellEntityIds' format='ascii'> 4 5 6 7 </DataArray>\r\n\
      </CellData>\r\n\
      <Points>\r\n\
        <DataArray type='Float32' NumberOfComponents='3' format='ascii'>\r\n\
          0 0 0  1 0 0  1 1 0  0 1 0\r\n\
          0 0 1  1 0 1  1 1 1  0 1 1\r\n\
          0.5 0.5 2\r\n\
        </DataArray>\r\n\
      </Points>\r\n\
      <Cells>\r\n\
        <DataArray type='Int32' Name='connectivity' format='ascii'>\r\n\
          0 1 3 2 4 5 7 6   4 5 6 8   4 5 6   0 1\r\n\
        </DataArray>\r\n\
        <DataArray type='Int32' Name='offsets' format='ascii'>8 12 15 17</DataArray>\r\n\
        <DataArray type='UInt8' Name='types' format='ascii'>11 10 5 3</DataArray>\r\n\
      </Cells>\r\n\
    </Piece>\r\n\
  </UnstructuredGrid>\r\n\
</VTKFile>\r\n";

    #[test]
    fn parses_tolerant_ascii() {
        let m = parse(ASCII).unwrap();
        assert_eq!(m.nodes.len(), 9);
        assert_eq!(m.nodes[8], [0.5, 0.5, 2.0]);
        assert_eq!(m.blocks.len(), 2);
        assert_eq!(m.blocks[0].kind, CellKind::Hex8);
        assert_eq!(m.blocks[0].conn, (0..8).collect::<Vec<_>>(), "voxel reordered to hexahedron order");
        assert_eq!(m.blocks[0].tags, vec![4]);
        assert_eq!(m.blocks[1].kind, CellKind::Tet4);
        assert_eq!(m.blocks[1].conn, vec![4, 5, 6, 8]);
        assert_eq!(m.blocks[1].tags, vec![5]);
        assert_eq!(m.node_sets.len(), 1, "{:?}", m.node_sets);
        assert_eq!(m.node_sets["top"], vec![4, 5, 6, 7, 8]);
    }

    #[test]
    fn tag_array_preference() {
        let text = ASCII.replace(
            "<CellData>\r\n",
            "<CellData>\r\n<DataArray type='Int32' Name='gmsh:physical' format='ascii'>9 9 9 9</DataArray>\r\n",
        );
        assert_eq!(parse(&text).unwrap().blocks[0].tags, vec![9], "gmsh:physical before CellEntityIds");
        let text = text.replace("Name='gmsh:physical'", "Name='block'");
        assert_eq!(parse(&text).unwrap().blocks[0].tags, vec![9], "block before CellEntityIds");
        let text = ASCII.replace("Name='CellEntityIds'", "Name='something'");
        assert_eq!(parse(&text).unwrap().blocks[0].tags, vec![0], "no tag array: 0");
    }

    /// Minimal base64 encoder for building binary test files.
    fn b64(bytes: &[u8]) -> String {
        const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut s = String::new();
        for c in bytes.chunks(3) {
            let n = (c[0] as u32) << 16 | (*c.get(1).unwrap_or(&0) as u32) << 8 | *c.get(2).unwrap_or(&0) as u32;
            for k in 0..4 {
                if k <= c.len() {
                    s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
                } else {
                    s.push('=');
                }
            }
        }
        s
    }

    /// A one-tet file with binary arrays: `header64` picks the size-header type, `big` the
    /// byte order, `split` encodes header and data as two separately padded base64 chunks.
    fn binary_file(header64: bool, big: bool, split: bool) -> String {
        let enc = |data: Vec<u8>| -> String {
            let n = data.len() as u64;
            let header = match (header64, big) {
                (true, false) => n.to_le_bytes().to_vec(),
                (true, true) => n.to_be_bytes().to_vec(),
                (false, false) => (n as u32).to_le_bytes().to_vec(),
                (false, true) => (n as u32).to_be_bytes().to_vec(),
            };
            if split {
                format!("{}{}", b64(&header), b64(&data))
            } else {
                b64(&[header, data].concat())
            }
        };
        let f64s =
            |v: &[f64]| enc(v.iter().flat_map(|x| if big { x.to_be_bytes() } else { x.to_le_bytes() }).collect());
        let i32s =
            |v: &[i32]| enc(v.iter().flat_map(|x| if big { x.to_be_bytes() } else { x.to_le_bytes() }).collect());
        let u16s =
            |v: &[u16]| enc(v.iter().flat_map(|x| if big { x.to_be_bytes() } else { x.to_le_bytes() }).collect());
        format!(
            r#"<VTKFile type="UnstructuredGrid" version="1.0" byte_order="{}" header_type="{}">
<UnstructuredGrid><Piece NumberOfPoints="4" NumberOfCells="1">
<PointData><DataArray type="UInt16" Name="set_tip" format="binary">{}</DataArray></PointData>
<CellData><DataArray type="Int32" Name="tag" format="binary">{}</DataArray></CellData>
<Points><DataArray type="Float64" NumberOfComponents="3" format="binary">{}</DataArray></Points>
<Cells>
<DataArray type="Int32" Name="connectivity" format="binary">{}</DataArray>
<DataArray type="Int32" Name="offsets" format="binary">{}</DataArray>
<DataArray type="UInt8" Name="types" format="ascii">10</DataArray>
</Cells></Piece></UnstructuredGrid></VTKFile>
"#,
            if big { "BigEndian" } else { "LittleEndian" },
            if header64 { "UInt64" } else { "UInt32" },
            u16s(&[0, 0, 0, 300]),
            i32s(&[-42]),
            f64s(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.1, 0.2, 1.0 / 3.0]),
            i32s(&[0, 1, 2, 3]),
            i32s(&[4]),
        )
    }

    #[test]
    fn parses_binary() {
        for header64 in [false, true] {
            for big in [false, true] {
                for split in [false, true] {
                    let m = parse(&binary_file(header64, big, split))
                        .unwrap_or_else(|e| panic!("{header64} {big} {split}: {e}"));
                    assert_eq!(m.nodes[3], [0.1, 0.2, 1.0 / 3.0]);
                    assert_eq!(m.blocks[0].conn, vec![0, 1, 2, 3]);
                    assert_eq!(m.blocks[0].tags, vec![-42]);
                    assert_eq!(m.node_sets["tip"], vec![3]);
                }
            }
        }
    }

    #[test]
    fn base64() {
        for n in 0..20u8 {
            let data: Vec<u8> = (0..n).map(|i| i.wrapping_mul(37).wrapping_add(n)).collect();
            assert_eq!(base64_decode(b64(&data).as_bytes()).unwrap(), data);
            let unpadded = b64(&data).trim_end_matches('=').to_string();
            assert_eq!(base64_decode(unpadded.as_bytes()).unwrap(), data);
            // Two separately padded streams, as VTK writes a size header and its data.
            let two = format!("{}{}", b64(&data), b64(b"xy"));
            assert_eq!(base64_decode(two.as_bytes()).unwrap(), [data.as_slice(), b"xy"].concat());
        }
        assert!(base64_decode(b"QUJD\n RA==").unwrap() == b"ABCD");
        assert!(base64_decode(b"QU=JD").is_err());
        assert!(base64_decode(b"Q").is_err());
        assert!(base64_decode(b"QUJ*").unwrap_err().contains("'*'"));
    }

    #[test]
    fn meshio_fixture() {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data");
        let v = read_vtu(&dir.join("box_tet_meshio.vtu")).unwrap();
        let m = crate::mesh::msh::read_msh(&dir.join("box_tet.msh")).unwrap();
        assert_eq!(v.nodes, m.nodes);
        // the same cells and tags; the ids differ (Gmsh element tags against VTU cell indices)
        let strip = |b: &[CellBlock]| b.iter().map(|b| (b.kind, b.conn.clone(), b.tags.clone())).collect::<Vec<_>>();
        assert_eq!(strip(&v.blocks), strip(&m.blocks), "tets and their gmsh:physical tags; triangles are ignored");
        assert_eq!(v.node_sets["fixed"], m.node_sets["fixed"]);
        // And our own writer's output reads back the same.
        let scratch = scratch("meshio_fixture");
        let path = scratch.join("again.vtu");
        write_vtu(&path, &v, &[], &[]).unwrap();
        // (without the triangles before them, the tets are in file order: no ids are kept)
        let mut no_ids = v.clone();
        no_ids.blocks.iter_mut().for_each(|b| b.ids.clear());
        assert_eq!(read_vtu(&path).unwrap(), no_ids);
        let _ = std::fs::remove_dir_all(&scratch);
    }

    /// ASCII with its points moved to raw appended data (followed by bytes that are not text).
    fn appended_file() -> String {
        let xml = ASCII
            .replace("format='ascii'>\r\n0 0 0", "format='appended' offset='0'/>\r\n0 0 0")
            .replace("0.5 0.5 2\r\n</DataArray>", "0.5 0.5 2\r\n")
            .replace("</VTKFile>\r\n", "<AppendedData encoding='raw'>\r\n_");
        let raw: &[u8] = &[0, 1, b'<', 0xff, b'>', 0x80];
        String::from_utf8_lossy(&[xml.as_bytes(), raw].concat()).into_owned()
    }

    #[test]
    fn rejections_name_location_and_value() {
        let cases: Vec<(String, Vec<&str>)> = vec![
            (ASCII.replace("type='UnstructuredGrid'", "type='PolyData'"), vec!["line 4", "'PolyData'"]),
            (ASCII.replace("11 10 5 3", "11 24 5 3"), vec!["line 28", "type 24 (quadratic_tetra)", "cell 1"]),
            (ASCII.replace("11 10 5 3", "25 10 5 3"), vec!["type 25 (quadratic_hexahedron)"]),
            (ASCII.replace("11 10 5 3", "13 10 5 3"), vec!["type 13 (wedge)"]),
            (ASCII.replace("11 10 5 3", "14 10 5 3"), vec!["type 14 (pyramid)"]),
            (ASCII.replace("11 10 5 3", "11 10 5 200"), vec!["unknown VTK cell type 200"]),
            (ASCII.replace("11 10 5 3", "11 12 5 3"), vec!["cell 1 of type 12 (hexahedron) has 4 nodes, expected 8"]),
            (ASCII.replace("8 12 15 17", "8 12 15 18"), vec!["line 27", "offsets", "= 18"]),
            (ASCII.replace("8 12 15 17", "8 7 15 17"), vec!["offset of cell 1 = 7"]),
            (ASCII.replace("8 12 15 17", "8 12 15"), vec!["'offsets'", "has 3 values, expected 4"]),
            (ASCII.replace("4 5 6 8 ", "4 5 6 9 "), vec!["connectivity", "point 9", "9 points"]),
            (ASCII.replace("0.5 0.5 2\r\n", "0.5 zero 2\r\n"), vec!["line 20", "'zero'", "value 25"]),
            (ASCII.replace("0.5 0.5 2\r\n", "0.5 inf 2\r\n"), vec!["point 8", "non-finite", "inf"]),
            (ASCII.replace("0.5 0.5 2\r\n", ""), vec!["has 24 values, expected 27"]),
            (ASCII.replace("NumberOfCells='4'", "NumberOfCells='four'"), vec!["line 7", "NumberOfCells='four'"]),
            (ASCII.replace("type='UInt8' Name='types'", "type='UInt8' Name='typez'"), vec!["Name='types'"]),
            (ASCII.replace("'Int32' Name='offsets'", "'Int33' Name='offsets'"), vec!["'Int33'", "line 27"]),
            (ASCII.replace("11 10 5 3", "11 10 5 300"), vec!["'300'", "range"]),
            (
                ASCII.replace("format='ascii'>8 12", "format='appended' offset='0'>8 12"),
                vec!["no <AppendedData>", "line 27"],
            ),
            (ASCII.replace("format='ascii'>8 12", "format='zip'>8 12"), vec!["'zip'"]),
            (ASCII.replace(" 4 5 6 7 </", " 4 5.5 6 7 </"), vec!["CellEntityIds", "5.5"]),
            (ASCII.replace("</Cells>", "</Cell>"), vec!["line 29", "</Cell>", "expected </Cells>"]),
            (ASCII.replace("</VTKFile>", ""), vec!["<VTKFile> is not closed"]),
            (ASCII.replace("NumberOfComponents='3'", "NumberOfComponents='2'"), vec!["NumberOfComponents=3, found 2"]),
            (
                ASCII.replace("</Piece>", "</Piece><Piece NumberOfPoints='0' NumberOfCells='0'></Piece>"),
                vec!["more than one <Piece>"],
            ),
            (ASCII.replace("11 10 5 3", "9 5 5 3").replace("8 12 15 17", "4 7 10 12"), vec!["no volume cells"]),
            (ASCII.replace("<Piece ", "<Piece x=1 "), vec!["line 7", "malformed tag <Piece>"]),
            (ASCII.replace("Name='set_top'", "Name='set_top' NumberOfComponents='x'"), vec!["NumberOfComponents='x'"]),
            ("<PolyData/>".to_string(), vec!["line 1", "root element <PolyData>"]),
            (appended_file(), vec!["line 17", "appended", "Points"]),
            ("just text".to_string(), vec!["no <VTKFile>"]),
            (String::new(), vec!["no <VTKFile>"]),
            ("<VTKFile type='UnstructuredGrid'/>".to_string(), vec!["no <UnstructuredGrid>"]),
        ];
        for (text, needles) in &cases {
            let e = err(text);
            for n in needles {
                assert!(e.mentions(n) && e.mentions("test.vtu"), "'{n}' not in: {e}");
            }
        }
        // Binary: data that is not compressed read as compressed, truncated data, UInt64
        // header not matching the data, an unknown compressor.
        let bin = binary_file(false, false, false);
        let e =
            err(&bin.replace("header_type=\"UInt32\"", "header_type=\"UInt32\" compressor=\"vtkZLibDataCompressor\""));
        assert!(e.mentions("block") && e.mentions("line 5") && e.mentions("Points"), "{e}");
        let e = err(&bin.replace("header_type=\"UInt32\"", "header_type=\"UInt32\" compressor=\"vtkBZip\""));
        assert!(e.mentions("'vtkBZip'") && e.mentions("line 1"), "{e}");
        let e = err(&bin.replace("header_type=\"UInt32\"", "header_type=\"UInt64\""));
        assert!(e.mentions("size header says"), "{e}");
        let e = err(&bin.replace("header_type=\"UInt32\"", "header_type=\"UInt16\""));
        assert!(e.mentions("'UInt16'") && e.mentions("line 1"), "{e}");
        let e = err(&bin.replace("byte_order=\"LittleEndian\"", "byte_order=\"Middle\""));
        assert!(e.mentions("'Middle'"), "{e}");
        let e = err(&bin.replace("Name=\"tag\" format=\"binary\">", "Name=\"tag\" format=\"binary\">*"));
        assert!(e.mentions("base64") && e.mentions("'*'") && e.mentions("line 4"), "{e}");
        let e = read_vtu(Path::new("/nonexistent/x.vtu")).unwrap_err();
        assert!(e.mentions("x.vtu") && e.mentions("cannot read"), "{e}");
        let e = err("<VTKFile type='UnstructuredGrid'><AppendedData encoding='raw'>_\u{1}<<\u{0}");
        assert!(e.mentions("no <UnstructuredGrid>"), "{e}");
    }

    /// Every prefix and a few thousand byte-flipped variants: errors are fine, panics are not.
    #[test]
    fn mutated_inputs_never_panic() {
        let bin = binary_file(true, false, true);
        for text in [ASCII, bin.as_str()] {
            let bytes = text.as_bytes();
            for n in 0..bytes.len() {
                let _ = parse_vtu(&bytes[..n], p());
            }
            let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
            let mut lcg = || {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (state >> 33) as usize
            };
            const NASTY: &[u8] = b"<>/='\"0123456789- \n&;=A+";
            for _ in 0..3000 {
                let mut b = bytes.to_vec();
                for _ in 0..1 + lcg() % 4 {
                    let i = lcg() % b.len();
                    b[i] = if lcg() % 2 == 0 { NASTY[lcg() % NASTY.len()] } else { lcg() as u8 };
                }
                let _ = parse_vtu(&b, p());
            }
        }
    }

    /// Byte flips in a real file (from Gmsh / meshio): errors are fine, panics are not.
    #[test]
    fn mutated_fixture_never_panics() {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/box_tet_meshio.vtu");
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
            let _ = parse_vtu(&b, p());
        }
    }

    const FIXTURE_MUTATIONS: usize = 300;
}
