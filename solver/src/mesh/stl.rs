//! STL reader for triangulated surfaces, ASCII and binary.
//!
//! Own code rather than `stl_io`: that crate keeps vertices as `f32`, which would round the
//! coordinates of ASCII files, and its errors carry no line.
//!
//! Format detection: a file whose length is exactly `84 + 50 × n` bytes, `n` being the
//! little-endian `u32` at offset 80, is binary (even if its header starts with `solid`, as
//! some exporters write); otherwise a file starting with `solid` and free of NUL bytes is
//! ASCII; anything else is reported as a binary file with an inconsistent length.
//!
//! Vertices shared by several triangles are merged when their coordinates are bit-identical
//! (after mapping −0.0 to 0.0), which is how STL exporters repeat them. Facet normals are
//! ignored (orientation comes from the vertex order), and degenerate triangles are kept as
//! they are: the reader reports the file, callers decide what to reject.
//!
//! Like the other readers, the parser never panics on any input and never allocates more
//! than the input can justify.

use std::collections::HashMap;
use std::path::Path;

use crate::error::{Diagnostic, Error, Result};

/// A triangulated surface: vertices and triangles (0-based vertex indices, in file order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriSurface {
    pub vertices: Vec<[f64; 3]>,
    pub triangles: Vec<[usize; 3]>,
}

/// Read an STL file (ASCII or binary), merging duplicate vertices.
pub fn read_stl(path: &Path) -> Result<TriSurface> {
    let bytes =
        std::fs::read(path).map_err(|e| Diagnostic::new(format!("cannot read surface file: {e}")).in_file(path))?;
    parse_stl(&bytes, path)
}

/// Parse the bytes of an STL file; `file` is only used in error messages.
pub fn parse_stl(bytes: &[u8], file: &Path) -> Result<TriSurface> {
    let binary_count = bytes.get(80..84).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as u64);
    let binary_len = binary_count.map(|n| 84 + 50 * n);
    if binary_len == Some(bytes.len() as u64) {
        return parse_binary(bytes, file);
    }
    let looks_ascii = {
        let start = bytes.iter().position(|b| !b.is_ascii_whitespace()).unwrap_or(bytes.len());
        bytes.get(start..start + 5).is_some_and(|w| w.eq_ignore_ascii_case(b"solid")) && !bytes.contains(&0)
    };
    if looks_ascii {
        return parse_ascii(bytes, file);
    }
    Err(match (binary_count, binary_len) {
        (Some(n), Some(len)) => Diagnostic::new(format!(
            "binary STL header says {n} triangles ({len} bytes), but the file has {} bytes (truncated or not an STL file)",
            bytes.len()
        ))
        .in_file(file)
        .at("bytes 80-83 (triangle count)")
        .into(),
        _ => Diagnostic::new(format!(
            "not an STL file: {} bytes is too short for binary STL and it does not start with 'solid'",
            bytes.len()
        ))
        .in_file(file)
        .into(),
    })
}

/// Collects triangles and merges bit-identical vertices.
#[derive(Default)]
struct Builder {
    surface: TriSurface,
    index: HashMap<[u64; 3], usize>,
}

impl Builder {
    fn vertex(&mut self, x: [f64; 3]) -> usize {
        // Adding 0.0 maps -0.0 to 0.0, so that both signs of zero merge.
        let key = x.map(|v| (v + 0.0).to_bits());
        let next = self.surface.vertices.len();
        *self.index.entry(key).or_insert_with(|| {
            self.surface.vertices.push(x);
            next
        })
    }

    fn triangle(&mut self, t: [[f64; 3]; 3]) {
        let tri = t.map(|x| self.vertex(x));
        self.surface.triangles.push(tri);
    }
}

fn parse_binary(bytes: &[u8], file: &Path) -> Result<TriSurface> {
    let records = bytes.get(84..).unwrap_or(&[]);
    let n = records.len() / 50;
    let mut b = Builder::default();
    b.surface.triangles.reserve(n.min(1 << 20));
    for (i, rec) in records.chunks_exact(50).enumerate() {
        // 12 bytes normal, 3 × 12 bytes vertices, 2 bytes attribute.
        let f = |k: usize| -> f64 {
            let o = 12 + 4 * k;
            rec.get(o..o + 4).map_or(f64::NAN, |c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
        };
        let t = [[f(0), f(1), f(2)], [f(3), f(4), f(5)], [f(6), f(7), f(8)]];
        if let Some(bad) = t.iter().flatten().find(|v| !v.is_finite()) {
            return Err(Diagnostic::new(format!("binary STL: vertex coordinate {bad} is not finite"))
                .in_file(file)
                .at(format!("triangle {i}"))
                .into());
        }
        b.triangle(t);
    }
    Ok(b.surface)
}

/// Whitespace tokenizer over the bytes of an ASCII STL, tracking line numbers.
struct Lexer<'a> {
    bytes: &'a [u8],
    pos: usize,
    line: usize,
    file: &'a Path,
}

impl<'a> Lexer<'a> {
    fn err(&self, line: usize, msg: impl Into<String>) -> Error {
        Diagnostic::new(msg).in_file(self.file).at_line(line).into()
    }

    fn skip_ws(&mut self) {
        while let Some(&c) = self.bytes.get(self.pos) {
            if !c.is_ascii_whitespace() {
                break;
            }
            if c == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
    }

    fn next(&mut self) -> Option<(&'a [u8], usize)> {
        self.skip_ws();
        let start = self.pos;
        while self.bytes.get(self.pos).is_some_and(|c| !c.is_ascii_whitespace()) {
            self.pos += 1;
        }
        (self.pos > start).then(|| (self.bytes.get(start..self.pos).unwrap_or(&[]), self.line))
    }

    /// Skip the rest of the current line (a solid's name).
    fn skip_line(&mut self) {
        while let Some(&c) = self.bytes.get(self.pos) {
            if c == b'\n' {
                break;
            }
            self.pos += 1;
        }
    }

    fn keyword(&mut self, want: &str) -> Result<usize> {
        match self.next() {
            Some((t, line)) if t.eq_ignore_ascii_case(want.as_bytes()) => Ok(line),
            Some((t, line)) => Err(self.err(line, format!("expected '{want}', found {}", show(t)))),
            None => Err(self.err(self.line, format!("unexpected end of file, expected '{want}'"))),
        }
    }

    fn number(&mut self, what: &str) -> Result<f64> {
        match self.next() {
            Some((t, line)) => match std::str::from_utf8(t).ok().and_then(|s| s.parse::<f64>().ok()) {
                Some(v) if v.is_finite() => Ok(v),
                Some(_) => Err(self.err(line, format!("{what} {} is not finite", show(t)))),
                None => Err(self.err(line, format!("expected {what} (a number), found {}", show(t)))),
            },
            None => Err(self.err(self.line, format!("unexpected end of file, expected {what}"))),
        }
    }
}

/// Quote a token for an error message, shortened, with non-UTF-8 bytes replaced.
fn show(t: &[u8]) -> String {
    let s = String::from_utf8_lossy(t);
    if s.chars().count() <= 40 {
        format!("'{s}'")
    } else {
        format!("'{}...'", s.chars().take(40).collect::<String>())
    }
}

fn parse_ascii(bytes: &[u8], file: &Path) -> Result<TriSurface> {
    let mut lx = Lexer { bytes, pos: 0, line: 1, file };
    let mut b = Builder::default();
    // Several solids may follow each other; their triangles are concatenated.
    while let Some((t, line)) = lx.next() {
        if !t.eq_ignore_ascii_case(b"solid") {
            return Err(lx.err(line, format!("expected 'solid', found {}", show(t))));
        }
        lx.skip_line();
        loop {
            let Some((t, line)) = lx.next() else {
                return Err(lx.err(lx.line, "unexpected end of file, expected 'facet' or 'endsolid'"));
            };
            if t.eq_ignore_ascii_case(b"endsolid") {
                lx.skip_line();
                break;
            }
            if !t.eq_ignore_ascii_case(b"facet") {
                return Err(lx.err(line, format!("expected 'facet' or 'endsolid', found {}", show(t))));
            }
            lx.keyword("normal")?;
            for c in ["normal x", "normal y", "normal z"] {
                lx.number(c)?;
            }
            lx.keyword("outer")?;
            lx.keyword("loop")?;
            let mut t = [[0.0; 3]; 3];
            let mut count = 0usize;
            loop {
                let Some((w, wl)) = lx.next() else {
                    return Err(lx.err(lx.line, "unexpected end of file, expected 'vertex' or 'endloop'"));
                };
                if w.eq_ignore_ascii_case(b"endloop") {
                    break;
                }
                if !w.eq_ignore_ascii_case(b"vertex") {
                    return Err(lx.err(wl, format!("expected 'vertex' or 'endloop', found {}", show(w))));
                }
                let x = [lx.number("vertex x")?, lx.number("vertex y")?, lx.number("vertex z")?];
                if count >= 3 {
                    return Err(lx.err(wl, "facet has more than 3 vertices: only triangles are supported"));
                }
                t[count] = x;
                count += 1;
            }
            if count != 3 {
                return Err(lx.err(line, format!("facet has {count} vertices, expected 3")));
            }
            lx.keyword("endfacet")?;
            b.triangle(t);
        }
    }
    Ok(b.surface)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("test.stl")
    }

    /// The unit cube's 12 outward triangles.
    fn cube() -> Vec<[[f64; 3]; 3]> {
        let c = |i: usize| [(i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64];
        let faces = [
            [0, 2, 3, 1], // z = 0, normal -z
            [4, 5, 7, 6], // z = 1
            [0, 1, 5, 4], // y = 0
            [2, 6, 7, 3], // y = 1
            [0, 4, 6, 2], // x = 0
            [1, 3, 7, 5], // x = 1
        ];
        faces.iter().flat_map(|f| [[c(f[0]), c(f[1]), c(f[2])], [c(f[0]), c(f[2]), c(f[3])]]).collect()
    }

    fn ascii(tris: &[[[f64; 3]; 3]]) -> String {
        let mut s = String::from("solid cube made by hand\n");
        for t in tris {
            s.push_str("  facet normal 0 0 0\n    outer loop\n");
            for v in t {
                s.push_str(&format!("      vertex {:e} {:e} {:e}\n", v[0], v[1], v[2]));
            }
            s.push_str("    endloop\n  endfacet\n");
        }
        s.push_str("endsolid cube made by hand\n");
        s
    }

    fn binary(tris: &[[[f64; 3]; 3]], header: &[u8]) -> Vec<u8> {
        let mut b = vec![0u8; 80];
        b[..header.len()].copy_from_slice(header);
        b.extend((tris.len() as u32).to_le_bytes());
        for t in tris {
            b.extend([0u8; 12]);
            for v in t {
                for x in v {
                    b.extend((*x as f32).to_le_bytes());
                }
            }
            b.extend([0u8; 2]);
        }
        b
    }

    fn check_cube(s: &TriSurface) {
        assert_eq!(s.triangles.len(), 12);
        assert_eq!(s.vertices.len(), 8, "shared vertices are merged");
        let tris = cube();
        for (t, want) in s.triangles.iter().zip(&tris) {
            for k in 0..3 {
                assert_eq!(s.vertices[t[k]], want[k]);
            }
        }
    }

    #[test]
    fn ascii_cube() {
        check_cube(&parse_stl(ascii(&cube()).as_bytes(), p()).unwrap());
        // Upper case, CRLF, tabs, -0.0 merged with 0.0, two solids concatenated.
        let text = ascii(&cube()).to_uppercase().replace('\n', "\r\n").replace("VERTEX 0E0", "vertex\t-0.0");
        let text = format!("{text}solid empty\nendsolid\n");
        check_cube(&parse_stl(text.as_bytes(), p()).unwrap());
        let empty = parse_stl(b"solid\nendsolid\n", p()).unwrap();
        assert!(empty.triangles.is_empty() && empty.vertices.is_empty());
    }

    #[test]
    fn binary_cube() {
        check_cube(&parse_stl(&binary(&cube(), b"made by hand"), p()).unwrap());
        // A binary file whose header starts with "solid" is still read as binary.
        check_cube(&parse_stl(&binary(&cube(), b"solid cube"), p()).unwrap());
    }

    #[test]
    fn read_file() {
        let dir = std::env::temp_dir().join(format!("tled-stl-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cube.stl");
        std::fs::write(&path, binary(&cube(), b"")).unwrap();
        check_cube(&read_stl(&path).unwrap());
        let _ = std::fs::remove_dir_all(&dir);
        let e = read_stl(&dir.join("missing.stl")).unwrap_err();
        assert!(e.mentions("missing.stl") && e.mentions("cannot read"), "{e}");
    }

    fn err(bytes: &[u8]) -> Error {
        match parse_stl(bytes, p()) {
            Ok(s) => panic!("expected an error, got {s:?}"),
            Err(e) => e,
        }
    }

    #[test]
    fn rejections_name_location_and_value() {
        let b = binary(&cube(), b"");
        let e = err(&b[..b.len() - 1]);
        assert!(e.mentions("12 triangles") && e.mentions("684 bytes") && e.mentions("683 bytes"), "{e}");
        assert!(e.mentions("test.stl"), "{e}");
        let mut huge = b.clone();
        huge[80..84].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(err(&huge).mentions("4294967295 triangles"));
        let mut nan = b.clone();
        nan[84 + 50 * 3 + 12 + 4..84 + 50 * 3 + 12 + 8].copy_from_slice(&f32::NAN.to_le_bytes());
        let e = err(&nan);
        assert!(e.mentions("triangle 3") && e.mentions("NaN"), "{e}");
        let e = err(b"hello");
        assert!(e.mentions("not an STL file") && e.mentions("5 bytes"), "{e}");
        let e = err(b"");
        assert!(e.mentions("not an STL file"), "{e}");

        let text = ascii(&cube());
        // Line 4 is the first facet's first vertex, line 7 its endloop.
        let e = err(text.replacen("vertex 0e0 0e0 0e0", "vertex 0 zero 0", 1).as_bytes());
        assert!(e.mentions("line 4") && e.mentions("'zero'") && e.mentions("vertex y"), "{e}");
        let e = err(text.replacen("vertex 0e0 0e0 0e0", "vertex 0 inf 0", 1).as_bytes());
        assert!(e.mentions("line 4") && e.mentions("not finite"), "{e}");
        let e = err(text.replacen("    endloop\n", "      vertex 1 1 1\n    endloop\n", 1).as_bytes());
        assert!(e.mentions("line 7") && e.mentions("more than 3 vertices"), "{e}");
        let e = err(text.replacen("      vertex 0e0 1e0 0e0\n", "", 1).as_bytes());
        assert!(e.mentions("line 2") && e.mentions("2 vertices"), "{e}");
        let e = err(text.replacen("endfacet", "endfacte", 1).as_bytes());
        assert!(e.mentions("line 8") && e.mentions("'endfacte'"), "{e}");
        let e = err(text.replacen("outer loop", "outer lop", 1).as_bytes());
        assert!(e.mentions("line 3") && e.mentions("'lop'"), "{e}");
        let e = err(text.replace("endsolid cube made by hand\n", "").as_bytes());
        assert!(e.mentions("end of file") && e.mentions("endsolid"), "{e}");
        let e = err(format!("{text}garbage").as_bytes());
        assert!(e.mentions("'garbage'") && e.mentions("expected 'solid'"), "{e}");
    }

    /// Every prefix and a few thousand byte-flipped variants: errors are fine, panics are not.
    #[test]
    fn mutated_inputs_never_panic() {
        let tris = &cube()[..4];
        for bytes in [ascii(tris).into_bytes(), binary(tris, b"solid x")] {
            for n in 0..bytes.len() {
                let _ = parse_stl(&bytes[..n], p());
            }
            let mut state: u64 = 0x0123_4567_89ab_cdef;
            let mut lcg = || {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (state >> 33) as usize
            };
            const NASTY: &[u8] = b"0123456789-.e \nsolid";
            for _ in 0..3000 {
                let mut b = bytes.clone();
                for _ in 0..1 + lcg() % 4 {
                    let i = lcg() % b.len();
                    b[i] = if lcg() % 2 == 0 { NASTY[lcg() % NASTY.len()] } else { lcg() as u8 };
                }
                let _ = parse_stl(&b, p());
            }
        }
    }
}
