//! Interrupting a run (Ctrl-C, SIGTERM): the signal only raises a flag; the time-stepping loops
//! poll it once per step or iteration and stop with a diagnosis. Nothing is half-written: a
//! stopped run writes only `failure.json` (status "interrupted"), and every output file is
//! written to a temporary name and renamed, so a signal that arrives while results are being
//! written lets the write finish first.

use std::sync::atomic::{AtomicBool, Ordering};

use crate::error::Diagnostic;

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Ask the running solver to stop at its next step (what the signal handler does).
pub fn request() {
    REQUESTED.store(true, Ordering::Relaxed);
}

/// Withdraw a stop request (an in-process caller, the Python bindings, after the interrupted
/// run returned: the next run starts normally).
pub fn clear() {
    REQUESTED.store(false, Ordering::Relaxed);
}

/// Has a stop been asked for?
#[inline]
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// Install the handler for SIGINT and SIGTERM (once per process; the CLI calls it).
pub fn install() -> Result<(), String> {
    ctrlc::set_handler(request).map_err(|e| format!("cannot install the Ctrl-C handler: {e}"))
}

/// The diagnosis of an interrupted run, stopped at `when` (e.g. "step 120 (t = 1.2e-2 s)").
pub fn diagnostic(when: &str) -> Diagnostic {
    Diagnostic::new(format!("run interrupted by a signal (Ctrl-C or SIGTERM) at {when}: no result was written"))
        .hint("rerun the case to completion; the output directory holds only failure.json")
}
