//! `tled bench` input checks: bad sizes are refused before any allocation (exit 2, naming the
//! flag and the value), and an output path that is not a regular file is never replaced (exit 4).

use std::process::Command;

fn tled(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tled")).args(args).output().expect("run tled");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn bench_refuses_zero_and_huge_sizes_naming_the_flag() {
    for (flag, value) in [
        ("--cells", "0"),
        ("--steps", "0"),
        ("--repeats", "0"),
        ("--cells", "100000"),
        ("--threads", "0"),
        ("--cells", "4,0"),
    ] {
        let mut args = vec!["bench", "--cells", "2", "--steps", "1", "--repeats", "1", "--threads", "1"];
        let at = args.iter().position(|a| *a == flag).unwrap();
        args[at + 1] = value;
        let (code, err) = tled(&args);
        assert_eq!(code, 2, "{flag} {value}: {err}");
        let shown = value.split(',').find(|v| *v == "0").unwrap_or(value);
        assert!(err.contains(&format!("{flag} {shown}")), "{flag} {value}: {err}");
    }
    let (code, err) = tled(&["bench", "--formulation", "hex27", "--cells", "2"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--formulation hex27"), "{err}");
}

#[test]
fn bench_json_never_replaces_a_fifo() {
    let dir = std::env::temp_dir().join(format!("tled_bench_cli_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fifo = dir.join("fifo");
    let _ = std::fs::remove_file(&fifo);
    let made = Command::new("mkfifo").arg(&fifo).status().map(|s| s.success()).unwrap_or(false);
    assert!(made, "mkfifo is needed for this test");
    let link = dir.join("link.json");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&fifo, &link).unwrap();
    for target in [&fifo, &link] {
        for flag in ["--json", "--markdown"] {
            let t = target.to_str().unwrap();
            let (code, err) =
                tled(&["bench", "--cells", "1", "--steps", "1", "--repeats", "1", "--threads", "1", flag, t]);
            assert_eq!(code, 4, "{flag} {t}: {err}");
            assert!(err.contains("not a regular file"), "{err}");
            use std::os::unix::fs::FileTypeExt;
            assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo(), "the FIFO was replaced");
        }
    }
    // A regular file target is written (and a fresh one created).
    let out = dir.join("bench.json");
    let (code, err) = tled(&[
        "bench",
        "--cells",
        "1",
        "--steps",
        "1",
        "--repeats",
        "1",
        "--threads",
        "1",
        "--json",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["rows"][0]["elements"], 1);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--tet-cells` sizes the tet formulations' blocks apart from the hexes' (`--cells`), and is
/// validated like `--cells`.
#[test]
fn tet_cells_size_the_tet_blocks() {
    let dir = std::env::temp_dir().join(format!("tled-bench-tets-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("bench.json");
    let (code, err) = tled(&[
        "bench",
        "--formulation",
        "hex8_ui,tet4",
        "--cells",
        "2",
        "--tet-cells",
        "1",
        "--steps",
        "1",
        "--repeats",
        "1",
        "--threads",
        "1",
        "--json",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let rows = v["rows"].as_array().unwrap();
    let elements: Vec<(String, u64)> = rows
        .iter()
        .map(|r| (r["formulation"].as_str().unwrap().to_string(), r["elements"].as_u64().unwrap()))
        .collect();
    assert_eq!(elements, [("hex8_ui".to_string(), 8), ("tet4".to_string(), 6)]);
    let (code, err) =
        tled(&["bench", "--cells", "2", "--tet-cells", "0", "--steps", "1", "--repeats", "1", "--threads", "1"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--tet-cells 0"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
