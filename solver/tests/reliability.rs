//! Reliability of the command line: outputs that never destroy (only regular files and
//! directories are written, a failed rerun leaves the old results, one run per output directory,
//! exit status 4 for every output that cannot be written), what `tled check` refuses before any
//! work (the limits the run would stop on at step 0), and contact that refuses a bad start.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tled-reliability-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn tled(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tled")).args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A small TLED case: a 2×2×4 hex8 column, top pulled; `solver` replaces the solver table body.
fn box_case(solver: &str) -> String {
    format!(
        r#"name = "box"
[mesh]
type = "box"
origin = [0.0, 0.0, 0.0]
size = [0.1, 0.1, 0.4]
cells = [2, 2, 4]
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
plane = {{ axis = "z", value = 0.4 }}
[boundary.fix]
type = "fixed"
set = "bottom"
[boundary.pull]
type = "displacement"
set = "top"
value = [0.0, 0.0, 0.02]
curve = "smooth345"
duration = 0.5
[solver]
{solver}
"#
    )
}

const QUICK: &str = "type = \"tled\"\nend_time = 1.0\ndamping = 5.0";

fn write_case(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("case.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn run_into(case: &Path, out: &Path) -> Output {
    tled(&["run", case.to_str().unwrap(), "--out", out.to_str().unwrap(), "--threads", "1"])
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    files(dir).into_iter().map(|n| (n.clone(), std::fs::read(dir.join(&n)).unwrap())).collect()
}

#[cfg(unix)]
fn is_char_device(p: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    std::fs::symlink_metadata(p).map(|m| m.file_type().is_char_device()).unwrap_or(false)
}

#[cfg(unix)]
fn is_fifo(p: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    std::fs::symlink_metadata(p).map(|m| m.file_type().is_fifo()).unwrap_or(false)
}

/// A character device node (the null device's numbers, 1:3) in `dir`, made by mknod; None where
/// the test may not create device nodes (not root).
#[cfg(unix)]
fn make_char_device(dir: &Path) -> Option<PathBuf> {
    let p = dir.join("null_device");
    let ok = Command::new("mknod").arg(&p).args(["c", "1", "3"]).stderr(Stdio::null()).status().ok()?.success();
    (ok && is_char_device(&p)).then_some(p)
}

#[cfg(unix)]
fn make_fifo(dir: &Path) -> PathBuf {
    let p = dir.join("fifo");
    assert!(Command::new("mkfifo").arg(&p).status().unwrap().success());
    p
}

#[cfg(unix)]
#[test]
fn mesh_output_to_a_device_or_fifo_is_refused_and_left_alone() {
    let dir = temp_dir("mesh-device");
    let case = write_case(&dir, &box_case(QUICK));
    let mut targets = vec![(make_fifo(&dir), is_fifo as fn(&Path) -> bool)];
    if let Some(dev) = make_char_device(&dir) {
        targets.push((dev, is_char_device));
    } else {
        eprintln!("note: mknod not permitted here; only the FIFO is tested");
    }
    for (target, still) in targets {
        let o = tled(&["mesh", case.to_str().unwrap(), "--out", target.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(4), "{}: {}", target.display(), stderr(&o));
        assert!(stderr(&o).contains("not a regular file"), "{}", stderr(&o));
        assert!(still(&target), "{} was replaced", target.display());
    }
    // A run's output directory given as a device: exit 4, the device stays.
    if let Some(dev) = make_char_device(&temp_dir("run-device")) {
        let o = run_into(&case, &dev);
        assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
        assert!(is_char_device(&dev));
    }
}

#[test]
fn mesh_output_named_like_its_problem_json_is_refused() {
    let dir = temp_dir("mesh-clash");
    let case = write_case(&dir, &box_case(QUICK));
    let target = dir.join("problem.json");
    let o = tled(&["mesh", case.to_str().unwrap(), "--out", target.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    assert!(stderr(&o).contains("overwritten by the problem JSON"), "{}", stderr(&o));
    assert!(!target.exists());
}

#[test]
fn every_unwritable_output_is_exit_status_4() {
    let dir = temp_dir("unwritable");
    let case = write_case(&dir, &box_case(QUICK));
    let file = dir.join("a_file");
    std::fs::write(&file, "x").unwrap();
    for out in [file.clone(), file.join("below"), PathBuf::from("/proc/tled-cannot-write-here")] {
        let o = run_into(&case, &out);
        assert_eq!(o.status.code(), Some(4), "--out {}: {}", out.display(), stderr(&o));
        assert!(stderr(&o).contains("cannot write"), "{}", stderr(&o));
    }
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
    let o = tled(&["mesh", case.to_str().unwrap(), "--out", file.join("mesh.vtu").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
}

/// A rerun that cannot write its outputs (file-size limit: writes fail with EFBIG, as on a full
/// disk) leaves the previous results byte for byte, and no staging directory.
#[cfg(target_os = "linux")]
#[test]
fn a_rerun_that_cannot_write_leaves_the_old_results() {
    let dir = temp_dir("rerun");
    let case = write_case(&dir, &box_case(QUICK));
    let out = dir.join("out");
    let o = run_into(&case, &out);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let before = snapshot(&out);
    assert_eq!(
        before.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(),
        ["energy.csv", "result.vtu", "summary.json"]
    );
    // ulimit -f 1: files beyond 1 KiB cannot be written; SIGXFSZ ignored so write() fails.
    let script = format!(
        "ulimit -f 1; trap '' XFSZ; exec '{}' run '{}' --out '{}' --threads 1",
        env!("CARGO_BIN_EXE_tled"),
        case.display(),
        out.display()
    );
    let o = Command::new("bash").args(["-c", &script]).output().unwrap();
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    assert!(stderr(&o).contains("cannot write"), "{}", stderr(&o));
    assert_eq!(snapshot(&out), before, "the old results changed");
}

#[cfg(target_os = "linux")]
#[test]
fn a_second_run_into_a_busy_output_directory_is_refused() {
    let dir = temp_dir("lock");
    let long = write_case(&dir, &box_case("type = \"tled\"\nend_time = 100000.0\ndamping = 5.0"));
    let short_dir = temp_dir("lock-short");
    let short = write_case(&short_dir, &box_case(QUICK));
    let out = dir.join("out");
    let mut first = Command::new(env!("CARGO_BIN_EXE_tled"))
        .args(["run", long.to_str().unwrap(), "--out", out.to_str().unwrap(), "--threads", "1"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the first run holds the directory (its staging directory exists).
    let staging = out.join(format!(".staging-{}", first.id()));
    let t0 = Instant::now();
    while !staging.exists() {
        assert!(t0.elapsed() < Duration::from_secs(60), "the first run did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = run_into(&short, &out);
    assert!(Command::new("kill").args(["-TERM", &first.id().to_string()]).status().unwrap().success());
    let status = first.wait().unwrap();
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    assert!(stderr(&o).contains("another tled run is writing into this directory"), "{}", stderr(&o));
    assert_eq!(status.code(), Some(130));
    // Only the first run's outcome is there.
    assert_eq!(files(&out), ["failure.json"]);
    // Free again: a run now succeeds.
    let o = run_into(&short, &out);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

#[cfg(target_os = "linux")]
#[test]
fn a_killed_runs_temporaries_are_removed_by_the_next_run() {
    let dir = temp_dir("stale-tmp");
    let case = write_case(&dir, &box_case(QUICK));
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    // The PID of a process that has ended.
    let mut child = Command::new("true").spawn().unwrap();
    let dead = child.id();
    child.wait().unwrap();
    assert!(!Path::new(&format!("/proc/{dead}")).exists());
    std::fs::write(out.join(format!(".result.vtu.tmp-{dead}")), "half").unwrap();
    std::fs::create_dir_all(out.join(format!(".staging-{dead}"))).unwrap();
    std::fs::write(out.join(format!(".staging-{dead}/summary.json")), "{}").unwrap();
    // A live process's temporary is not touched (this test's own PID).
    let live = out.join(format!(".energy.csv.tmp-{}", std::process::id()));
    std::fs::write(&live, "busy").unwrap();
    let o = run_into(&case, &out);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let left = files(&out);
    assert_eq!(
        left,
        [
            format!(".energy.csv.tmp-{}", std::process::id()),
            "energy.csv".into(),
            "result.vtu".into(),
            "summary.json".into()
        ]
    );
}

// ============================================================== what check refuses

fn check_text(dir: &Path, text: &str) -> Output {
    let case = write_case(dir, text);
    tled(&["check", case.to_str().unwrap()])
}

#[test]
fn check_refuses_what_the_run_stops_on_at_step_zero() {
    let dir = temp_dir("check-limits");
    let cases: [(&str, String, &str); 6] = [
        ("dt above Δt_cr", box_case("type = \"tled\"\nend_time = 1.0\ndt = 0.5"), "solver.dt"),
        ("density 5e-324", box_case(QUICK).replace("density = 1000.0", "density = 5e-324"), "materials"),
        ("dt = 1e-300", box_case("type = \"tled\"\nend_time = 1.0\ndt = 1e-300"), "solver.dt"),
        ("E = 1e300", box_case(QUICK).replace("youngs_modulus = 3000.0", "youngs_modulus = 1e300"), "solver.end_time"),
        ("end_time = 1e300", box_case("type = \"tled\"\nend_time = 1e300"), "solver.end_time"),
        ("a0 above Am", box_case("type = \"dr\"\ntolerance = 1e-6\na0 = 1e30"), "solver.a0"),
    ];
    for (what, text, field) in cases {
        let o = check_text(&dir, &text);
        assert_eq!(o.status.code(), Some(2), "{what}: {}", stderr(&o));
        assert!(stderr(&o).contains(field), "{what}: the message does not name {field}: {}", stderr(&o));
    }
}

#[test]
fn check_refuses_coordinates_that_scaling_makes_infinite() {
    let dir = temp_dir("check-scale");
    // A mesh file of the repository, scaled to infinity.
    let mesh = repo().join("solver/tests/data");
    let vtu = std::fs::read_dir(&mesh)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.file_name().is_some_and(|e| e == "box_hex.msh"))
        .expect("box_hex.msh in solver/tests/data");
    let text = box_case(QUICK).replace(
        "type = \"box\"\norigin = [0.0, 0.0, 0.0]\nsize = [0.1, 0.1, 0.4]\ncells = [2, 2, 4]",
        &format!("type = \"file\"\npath = \"{}\"\nscale = 1e308", vtu.display()),
    );
    let o = check_text(&dir, &text);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("mesh.scale"), "{}", stderr(&o));
}

#[test]
fn check_reports_the_step_count_of_the_explicit_dt() {
    let dir = temp_dir("check-dt");
    let o = check_text(&dir, &box_case("type = \"tled\"\nend_time = 1.0\ndt = 1e-4"));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("10000 steps"), "{text}");
}

#[cfg(target_os = "linux")]
#[test]
fn check_reads_the_case_once_and_caps_its_size() {
    let dir = temp_dir("check-stdin");
    let case = write_case(&dir, &box_case(QUICK));
    let o = Command::new(env!("CARGO_BIN_EXE_tled"))
        .args(["check", "/dev/stdin"])
        .stdin(std::fs::File::open(&case).unwrap())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // A pipe, not a file: read once.
    let mut child = Command::new(env!("CARGO_BIN_EXE_tled"))
        .args(["check", "/dev/stdin"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::io::Write::write_all(&mut child.stdin.take().unwrap(), box_case(QUICK).as_bytes()).unwrap();
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let o = tled(&["check", "/dev/zero"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("larger than"), "{}", stderr(&o));
}

#[test]
fn absurd_thread_counts_are_refused() {
    let dir = temp_dir("threads");
    let case = write_case(&dir, &box_case(QUICK));
    let out = dir.join("out");
    let o = tled(&["run", case.to_str().unwrap(), "--out", out.to_str().unwrap(), "--threads", "100000"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("threads = 100000"), "{}", stderr(&o));
    assert!(!out.exists());
}

// ============================================================== contact start state

/// The skull case with a coarser skull and the given master semi-axes and side.
fn skull_case(semi_axes: &str, side: &str, extra: &str) -> String {
    let text = std::fs::read_to_string(repo().join("cases/skull_contact/case.toml")).unwrap();
    let old = "master = { type = \"ellipsoid\", center = [0.0, 0.0, 0.0], semi_axes = [0.080, 0.065, 0.065], divisions = 64 }";
    assert!(text.contains(old) && text.contains("side = \"inside\""), "the skull case changed: update this test");
    text.replace(
        old,
        &format!(
            "master = {{ type = \"ellipsoid\", center = [0.0, 0.0, 0.0], semi_axes = {semi_axes}, divisions = 16 }}{extra}"
        ),
    )
    .replace("side = \"inside\"", &format!("side = \"{side}\""))
    .replace("n_core = 10", "n_core = 4")
    .replace("n_shell = 2", "n_shell = 1")
}

/// Load the case and check its start state (as a run does before its first step).
fn load_skull(dir: &Path, text: &str) -> tled::error::Result<tled::case::Case> {
    let file = dir.join("case.toml");
    std::fs::write(&file, text).unwrap();
    let case = tled::case::load(&file, None)?;
    tled::case::limits::initial_contact(&case).map(|()| case)
}

#[test]
fn contact_refuses_slave_nodes_that_start_through_the_master() {
    let dir = temp_dir("contact-start");
    // The brain's semi-axis is 0.075 m in x: a skull of 0.073 m leaves its sides 2 mm outside.
    let e = load_skull(&dir, &skull_case("[0.073, 0.065, 0.065]", "inside", "")).err().expect("refused");
    let text = e.to_string();
    assert!(text.contains("contact.slave") && text.contains("slave set 'surface'"), "{text}");
    assert!(text.contains("start inside the master") && text.contains("side = \"inside\""), "{text}");
    // The deepest node is at the x pole, 2 mm out (the skull's chord error aside).
    let depth: f64 = text.split("by ").last().unwrap().split(' ').next().unwrap().parse().unwrap();
    assert!((depth - 0.002).abs() < 2e-4, "deepest penetration {depth} m: {text}");
    // The wrong side for a brain inside its skull: every slave node "penetrates".
    let e = load_skull(&dir, &skull_case("[0.080, 0.065, 0.065]", "outside", "")).err().expect("refused");
    assert!(e.to_string().contains("side = \"outside\""), "{e}");
    // The command line: `check` and `run` refuse it as invalid input, nothing written.
    let file = dir.join("case.toml");
    std::fs::write(&file, skull_case("[0.073, 0.065, 0.065]", "inside", "")).unwrap();
    let o = tled(&["check", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("start inside the master"), "{}", stderr(&o));
    let out = dir.join("out");
    let o = run_into(&file, &out);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!out.exists(), "a refused run wrote {}", out.display());
    // Asked for: accepted.
    load_skull(&dir, &skull_case("[0.073, 0.065, 0.065]", "inside", "\nresolve_initial_penetration = true")).unwrap();
    // The case as it is: accepted.
    load_skull(&dir, &skull_case("[0.080, 0.065, 0.065]", "inside", "")).unwrap();
}

#[test]
fn a_closed_master_of_zero_volume_is_refused() {
    // A tetrahedron flattened into the plane z = 0: closed and consistently oriented, no volume.
    let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.25, 0.25, 0.0]];
    let t = vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]];
    let e = tled::contact::MasterSurface::new(v, t, false).err().expect("refused");
    assert!(e.contains("encloses no volume"), "{e}");
    // The same tetrahedron with its apex lifted is fine.
    let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.25, 0.25, 0.5]];
    let t = vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]];
    tled::contact::MasterSurface::new(v, t, false).unwrap();
}

/// A DR run with a huge iteration limit that converges early must not reserve history for the
/// limit (1e9 / 10 samples would be gigabytes): run under a 1 GiB address-space limit.
#[cfg(target_os = "linux")]
#[test]
fn dr_history_is_grown_not_reserved_for_the_iteration_limit() {
    let dir = temp_dir("dr-history");
    let text = box_case("type = \"dr\"\ntolerance = 1e-6\nmax_iterations = 1000000000\nrefresh_every = 10");
    let case = write_case(&dir, &text);
    let out = dir.join("out");
    let script = format!(
        "ulimit -v 1048576; exec '{}' run '{}' --out '{}' --threads 1",
        env!("CARGO_BIN_EXE_tled"),
        case.display(),
        out.display()
    );
    let o = Command::new("bash").args(["-c", &script]).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(out.join("summary.json").is_file());
}

// ============================================================== time series and formats

/// The box case with an `[output]` table (`output` is its body).
fn with_output(solver: &str, output: &str) -> String {
    format!("{}\n[output]\n{output}\n", box_case(solver))
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// (timestep, file) of every `<DataSet>` in a `.pvd` collection.
fn pvd_entries(p: &Path) -> Vec<(f64, String)> {
    let text = std::fs::read_to_string(p).unwrap();
    let attr = |line: &str, key: &str| -> String {
        let start = line.find(&format!("{key}=\"")).unwrap() + key.len() + 2;
        line[start..].split('"').next().unwrap().to_string()
    };
    text.lines()
        .filter(|l| l.trim_start().starts_with("<DataSet"))
        .map(|l| (attr(l, "timestep").parse().unwrap(), attr(l, "file")))
        .collect()
}

/// The output directory's expected listing for a TLED run with `frames` series files.
fn tled_set(frames: usize) -> Vec<String> {
    let mut v: Vec<String> = (0..frames).map(|k| format!("result_{k:04}.vtu")).collect();
    v.extend(["energy.csv", "summary.json", "result.vtu"].map(String::from));
    if frames > 0 {
        v.push("result.pvd".into());
    }
    v.sort();
    v
}

#[test]
fn a_time_series_is_written_with_the_set_and_replaced_by_the_next() {
    let dir = temp_dir("series");
    let out = dir.join("out");
    let nodes = 3 * 3 * 5;
    let mut frames_before = 0;
    for every in [20, 50] {
        let case = write_case(&dir, &with_output(QUICK, &format!("every = {every}")));
        let o = run_into(&case, &out);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let s = summary(&out);
        let (steps, dt) = (s["steps"].as_u64().unwrap() as usize, s["dt"].as_f64().unwrap());
        let frames = steps / every;
        assert!(frames >= 2, "{steps} steps: the case is too short for this test");
        assert_ne!(frames, frames_before);
        frames_before = frames;
        // The previous run's extra frames are gone: exactly this run's set.
        assert_eq!(files(&out), tled_set(frames));
        let entries = pvd_entries(&out.join("result.pvd"));
        assert_eq!(entries.len(), frames);
        for (k, (t, name)) in entries.iter().enumerate() {
            assert_eq!(name, &format!("result_{k:04}.vtu"));
            let expected = ((k + 1) * every) as f64 * dt;
            assert!((t - expected).abs() <= 1e-12 * expected, "frame {k}: t = {t}, expected {expected}");
            let mesh = tled::mesh::vtu::read_vtu(&out.join(name)).unwrap();
            assert_eq!(mesh.num_nodes(), nodes);
        }
    }
    // Without output.every: no series, none left over.
    let case = write_case(&dir, &box_case(QUICK));
    let o = run_into(&case, &out);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(files(&out), tled_set(0));
}

/// A run that stops after it has written frames commits none of them: only `failure.json`,
/// and the previous run's series is removed with the rest of its set.
#[test]
fn a_stopped_run_leaves_no_time_series() {
    let dir = temp_dir("series-stop");
    let out = dir.join("out");
    let case = write_case(&dir, &with_output(QUICK, "every = 20"));
    let o = run_into(&case, &out);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(files(&out).contains(&"result.pvd".to_string()));
    // Δt about twice Δt_cr, accepted: the run blows up after some steps, a frame every step.
    let unstable = "type = \"tled\"\nend_time = 20.0\ndt = 0.02\nallow_unstable_dt = true\ncheck_every = 1";
    let case = write_case(&dir, &with_output(unstable, "every = 1"));
    let o = run_into(&case, &out);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let err = stderr(&o);
    let step: usize = err.split("run stopped at step ").nth(1).and_then(|r| r.split(' ').next()?.parse().ok()).unwrap();
    assert!(step > 2, "stopped at step {step}: no frames were staged before the stop");
    assert_eq!(files(&out), ["failure.json"]);
}

#[test]
fn output_format_sets_the_encoding_of_every_vtu() {
    let dir = temp_dir("format");
    for (format, marker) in
        [("ascii", "format=\"ascii\""), ("binary", "format=\"appended\""), ("zlib", "vtkZLibDataCompressor")]
    {
        let out = dir.join(format);
        let case = write_case(&dir, &with_output(QUICK, &format!("format = \"{format}\"\nevery = 50")));
        let o = run_into(&case, &out);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        for name in ["result.vtu", "result_0000.vtu"] {
            let bytes = std::fs::read(out.join(name)).unwrap();
            let text = String::from_utf8_lossy(&bytes);
            assert!(text.contains(marker), "{format}: {name} lacks {marker}");
            assert_eq!(text.contains("<AppendedData"), format != "ascii", "{format}: {name}");
            let mesh = tled::mesh::vtu::read_vtu(&out.join(name)).unwrap();
            assert_eq!((mesh.num_nodes(), mesh.num_cells()), (45, 16), "{format}: {name}");
        }
    }
}

/// One unit hex (node tags 101–108, element tag 42) as MSH 4.1 ASCII, with `extra` nodes (tag,
/// position) in a point entity that no element uses, as Gmsh writes geometry points; `mirror`
/// swaps the bottom and top faces (an inverted element).
fn unit_hex_msh(extra: &[(u64, [f64; 3])], mirror: bool) -> String {
    let x = [
        [0., 0., 0.],
        [1., 0., 0.],
        [1., 1., 0.],
        [0., 1., 0.],
        [0., 0., 1.],
        [1., 0., 1.],
        [1., 1., 1.],
        [0., 1., 1.],
    ];
    let tags: Vec<u64> = (101..109).collect();
    let max_tag = extra.iter().map(|e| e.0).chain([108]).max().unwrap();
    let mut s = String::from("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n");
    let blocks = 1 + usize::from(!extra.is_empty());
    s += &format!("{blocks} {} 101 {max_tag}\n3 1 0 8\n", 8 + extra.len());
    for t in &tags {
        s += &format!("{t}\n");
    }
    for p in x {
        s += &format!("{} {} {}\n", p[0], p[1], p[2]);
    }
    if !extra.is_empty() {
        s += &format!("0 1 0 {}\n", extra.len());
        for (t, _) in extra {
            s += &format!("{t}\n");
        }
        for (_, p) in extra {
            s += &format!("{} {} {}\n", p[0], p[1], p[2]);
        }
    }
    let order: Vec<u64> = if mirror { [4, 5, 6, 7, 0, 1, 2, 3].map(|a| tags[a]).to_vec() } else { tags.clone() };
    s += "$EndNodes\n$Elements\n1 1 42 42\n3 1 5 1\n42";
    for t in order {
        s += &format!(" {t}");
    }
    s += "\n$EndElements\n";
    s
}

fn unit_hex_case(mesh: &str) -> String {
    box_case(QUICK)
        .replace(
            "type = \"box\"\norigin = [0.0, 0.0, 0.0]\nsize = [0.1, 0.1, 0.4]\ncells = [2, 2, 4]",
            &format!("type = \"file\"\npath = \"{mesh}\""),
        )
        .replace("value = 0.4 }", "value = 1.0 }")
}

#[test]
fn file_meshes_are_named_by_their_own_node_and_element_tags() {
    let dir = temp_dir("file-tags");
    // A geometry point (tag 900) no element uses: named by its tag, not a 0-based index.
    std::fs::write(dir.join("m.msh"), unit_hex_msh(&[(900, [5.0, 5.0, 5.0])], false)).unwrap();
    let o = check_text(&dir, &unit_hex_case("m.msh"));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("node tag 900"), "the unused node is not named by its tag: {}", stderr(&o));
    // An inverted element: named by the file's element tag 42, with its nodes' tags.
    std::fs::write(dir.join("m.msh"), unit_hex_msh(&[], true)).unwrap();
    let o = check_text(&dir, &unit_hex_case("m.msh"));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("mesh-file element 42"),
        "the inverted element is not named by its tag: {}",
        stderr(&o)
    );
    assert!(
        stderr(&o).contains("nodes [105, 106, 107, 108, 101"),
        "its nodes are not named by their tags: {}",
        stderr(&o)
    );
    // The same mesh without either defect is accepted.
    std::fs::write(dir.join("m.msh"), unit_hex_msh(&[], false)).unwrap();
    let o = check_text(&dir, &unit_hex_case("m.msh"));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

#[test]
fn a_mesh_path_without_an_extension_is_named_as_such() {
    let dir = temp_dir("no-extension");
    std::fs::write(dir.join("m"), unit_hex_msh(&[], false)).unwrap();
    let o = check_text(&dir, &unit_hex_case("m"));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("mesh.path") && e.contains("no extension"), "{e}");
    assert!(!e.contains("'.'"), "the message quotes an empty extension: {e}");
}
