//! Interrupting a run (Ctrl-C / SIGINT, SIGTERM) stops it at the next step with a diagnosis,
//! exit status 130, and leaves only `failure.json` (status "interrupted") in the output
//! directory: no result file, no temporary file, and no stale result from an earlier run.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tled-interrupt-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The column case with its damped-TLED scene (`tled`) run to `end_time`.
fn column_case(end_time: &str) -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let text = std::fs::read_to_string(root.join("cases/column/case.toml")).unwrap();
    assert!(text.contains("end_time = 40.0"), "the column case changed: update this test");
    text.replace("end_time = 40.0", &format!("end_time = {end_time}"))
}

/// Start `tled run` on a long column run, send `signal` once it is stepping, and check what is left.
fn interrupt_cli(signal: &str) {
    let dir = temp_dir(signal);
    let file = dir.join("case.toml");
    // 4000 s of simulated time: ~10^6 steps, minutes of work; the signal comes within a second.
    std::fs::write(&file, column_case("4000.0")).unwrap();
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    // A stale result from an earlier run must not survive either.
    std::fs::write(out.join("summary.json"), "{\"stale\": true}").unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_tled"))
        .args(["run", file.to_str().unwrap(), "--scene", "tled", "--out", out.to_str().unwrap(), "--threads", "1"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The first stderr line is printed once the case is loaded, just before stepping starts.
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut first = String::new();
    stderr.read_line(&mut first).unwrap();
    assert!(first.contains("end time 4000"), "unexpected first line: {first}");
    std::thread::sleep(Duration::from_millis(300));
    let kill = Command::new("kill").args([&format!("-{signal}"), &child.id().to_string()]).status().unwrap();
    assert!(kill.success());
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("the run did not stop within 60 s of SIG{signal}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).unwrap();
    assert_eq!(status.code(), Some(130), "SIG{signal}: {rest}");
    assert!(rest.contains("run interrupted by a signal") && rest.contains("no result was written"), "{rest}");
    let left: Vec<String> =
        std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(left, vec!["failure.json".to_string()], "files left after SIG{signal}: {left:?}");
    let failure: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("failure.json")).unwrap()).unwrap();
    assert_eq!(failure["status"], "interrupted");
    assert!(failure["diagnosis"][0].as_str().unwrap().contains("at step"), "{failure}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_stops_the_run_and_leaves_only_failure_json() {
    interrupt_cli("INT");
}

#[test]
fn sigterm_stops_the_run_and_leaves_only_failure_json() {
    interrupt_cli("TERM");
}

/// In the library (what the Python bindings and other front ends call): a pending request stops
/// TLED before its first step, with the diagnosis naming the step.
#[test]
fn a_pending_request_stops_the_library_run() {
    let file = PathBuf::from("/virtual/case.toml");
    let case = tled::case::load_str(&column_case("40.0"), &file, Some("tled")).unwrap();
    tled::interrupt::request();
    let e = tled::integrator::tled::run(&case.model, &case.tled, None).unwrap_err();
    assert!(e.mentions("run interrupted by a signal") && e.mentions("at step 0"), "{e}");
}
