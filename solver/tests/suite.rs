//! The solver's integration tests, one file per subject (tests/README.md lists them), linked into
//! one test binary: a binary per file linked the whole crate with wgpu and faer nineteen times
//! (3.5 GB of test binaries; a CI run's linker died with SIGBUS writing them, as on a full disk). nextest still runs each
//! test in its own process: `cargo nextest run -p tled --test suite -E 'test(/^dr_guard::/)'`
//! selects one file's tests.

mod common;

mod anp_rest;
mod bench_cli;
mod case_files;
mod case_format;
mod contact;
mod dr;
mod dr_guard;
mod elements;
mod ellipsoid;
mod fuzz_case_parser;
mod gpu;
mod hex8_consistency;
mod hex8_ps;
mod interrupt;
mod kernels;
mod mirror;
mod newton;
mod reliability;
mod stability;
mod tled_dynamics;
