//! Result-file benchmark: write and read the result of a 205 379-element hex8 model (a 59³ box)
//! as ASCII, binary (raw appended) and zlib-compressed VTU: time and file size.
//!
//!     cargo run --release -p tled --example bench_io [-- --cells N --repeats R --out DIR]
//!
//! The fields are those of `tled run`'s `result.vtu` (displacement, internal force, J, von
//! Mises, block, node sets as `set_<name>`, cell tags), for a smooth displacement field given in
//! closed form (no solve: a 205 000-element TLED run is not what is timed). Each figure is the
//! fastest of `R` repeats (default 3). Writes `DIR/bench_io.json` and `DIR/bench_io.md`
//! (default: the repository's `reports/`), with the date and the machine.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::json;
use tled::mesh::vtu::{read_vtu, write_vtu_as, Field, VtuFormat};

fn case_text(n: usize) -> String {
    format!(
        r#"name = "bench_io"
[mesh]
type = "box"
origin = [0.0, 0.0, 0.0]
size = [1.0, 1.0, 1.0]
cells = [{n}, {n}, {n}]
[materials.tissue]
model = "neo_hookean"
youngs_modulus = 3000.0
poisson_ratio = 0.45
density = 1000.0
[[element_sets]]
name = "all"
material = "tissue"
formulation = "hex8_ui"
[node_sets.bottom]
plane = {{ axis = "z", value = 0.0 }}
[node_sets.top]
plane = {{ axis = "z", value = 1.0 }}
[boundary.fix]
type = "fixed"
set = "bottom"
[boundary.pull]
type = "displacement"
set = "top"
value = [0.0, 0.0, 0.1]
duration = 1.0
[solver]
type = "tled"
end_time = 1.0
"#
    )
}

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(|v| v.parse().unwrap_or_else(|_| panic!("{name}: cannot parse '{v}'")))
        .unwrap_or(default)
}

fn fastest(repeats: usize, mut f: impl FnMut()) -> f64 {
    (0..repeats)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = arg(&args, "--cells", 59);
    let repeats: usize = arg(&args, "--repeats", 3).max(1);
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let out: PathBuf = arg(&args, "--out", repo.join("reports"));

    let case =
        tled::case::load_str(&case_text(n), Path::new("bench_io/case.toml"), None).expect("the bench case loads");
    let model = &case.model;
    // A smooth, non-trivial displacement: stretch along z with a bend and a twist.
    let u: Vec<[f64; 3]> = model
        .nodes
        .iter()
        .map(|p| {
            let (x, y, z) = (p[0], p[1], p[2]);
            [0.02 * z * z + 0.01 * (3.0 * y).sin() * z, -0.015 * z * (x - 0.5), 0.1 * z + 0.005 * (x * y).cos() * z]
        })
        .collect();
    let mut f_int = vec![[0.0; 3]; model.num_nodes()];
    let mut ws = model.workspace();
    model.internal_forces_into(&u, &mut ws, &mut f_int);
    let (j, vm) = model.element_fields(&u);
    let mesh = case.model_mesh();
    let blocks: Vec<i32> = mesh.blocks.iter().flat_map(|b| b.tags.iter().copied()).collect();
    let point = [("displacement", Field::Vector(&u)), ("internal_force", Field::Vector(&f_int))];
    let cell = [("J", Field::Scalar(&j)), ("von_mises", Field::Scalar(&vm)), ("block", Field::Int(&blocks))];

    let dir = std::env::temp_dir().join(format!("tled-bench-io-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut rows = Vec::new();
    for (name, format) in [("ascii", VtuFormat::Ascii), ("binary", VtuFormat::Binary), ("zlib", VtuFormat::Zlib)] {
        let path = dir.join(format!("result_{name}.vtu"));
        let write = fastest(repeats, || write_vtu_as(&path, &mesh, &point, &cell, format).expect("write"));
        let bytes = std::fs::metadata(&path).unwrap().len();
        let mut back = None;
        let read = fastest(repeats, || back = Some(read_vtu(&path).expect("read")));
        let back = back.unwrap();
        assert_eq!((back.num_nodes(), back.num_cells()), (mesh.num_nodes(), mesh.num_cells()), "{name}: read back");
        assert_eq!(back.nodes, mesh.nodes, "{name}: coordinates read back exactly");
        eprintln!("{name:>6}: {bytes:>11} bytes, write {write:.3} s, read {read:.3} s");
        rows.push((name, bytes, write, read));
        std::fs::remove_file(&path).ok();
    }
    std::fs::remove_dir_all(&dir).ok();

    let (ascii_bytes, ascii_write, ascii_read) = (rows[0].1 as f64, rows[0].2, rows[0].3);
    let date = tled::run::timestamp();
    let machine = tled::run::machine();
    let note = "Shared machine: other builds and tests ran at the same time, so absolute times are noisy; \
                the ratios to ASCII, measured side by side in one process, are the figures to read.";
    let v = json!({
        "date": date,
        "machine": machine,
        "threads": 1,
        "command": format!("cargo run --release -p tled --example bench_io -- --cells {n} --repeats {repeats}"),
        "note": note,
        "model": {
            "cells": mesh.num_cells(), "nodes": mesh.num_nodes(), "kind": "hex8, a box of n³ cells", "n": n,
            "point_data": ["displacement", "internal_force", "set_bottom", "set_top"],
            "cell_data": ["J", "von_mises", "block", "tag"],
            "displacement": "closed form (no solve)",
        },
        "repeats": repeats,
        "timing": "fastest of the repeats; read = tled's reader (mesh, tags, node sets) from the page cache",
        "results": rows.iter().map(|(name, bytes, write, read)| json!({
            "format": name, "bytes": bytes, "write_seconds": write, "read_seconds": read,
            "size_vs_ascii": *bytes as f64 / ascii_bytes,
            "write_speedup_vs_ascii": ascii_write / write, "read_speedup_vs_ascii": ascii_read / read,
        })).collect::<Vec<_>>(),
    });
    std::fs::create_dir_all(&out).unwrap();
    tled::io::write_json(&out.join("bench_io.json"), &v).unwrap();

    let mut md = String::new();
    md.push_str("# Result files: ASCII vs binary vs zlib VTU\n\n");
    md.push_str(&format!(
        "Written by `{}` on {date}; machine: {} ({} logical CPUs, host {}).\n\n",
        v["command"].as_str().unwrap(),
        machine["cpu"].as_str().unwrap_or("?"),
        machine["logical_cpus"],
        machine["hostname"].as_str().unwrap_or("?"),
    ));
    md.push_str(&format!(
        "The result of a {}-element hex8 model ({} nodes; the fields of `result.vtu`, a closed-form \
         displacement), written with `tled::mesh::vtu::write_vtu_as` and read back with `read_vtu`; \
         fastest of {repeats} repeats, one thread. {note}\n\n",
        mesh.num_cells(),
        mesh.num_nodes()
    ));
    md.push_str("| format | size [MB] | size / ASCII | write [s] | write speed-up | read [s] | read speed-up |\n");
    md.push_str("|---|---:|---:|---:|---:|---:|---:|\n");
    for (name, bytes, write, read) in &rows {
        md.push_str(&format!(
            "| {name} | {:.1} | {:.2} | {write:.3} | {:.1}× | {read:.3} | {:.1}× |\n",
            *bytes as f64 / 1e6,
            *bytes as f64 / ascii_bytes,
            ascii_write / write,
            ascii_read / read
        ));
    }
    std::fs::write(out.join("bench_io.md"), md).unwrap();
    eprintln!("wrote {} and {}", out.join("bench_io.json").display(), out.join("bench_io.md").display());
}
