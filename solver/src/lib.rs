//! `tled`: Total Lagrangian explicit dynamics (TLED) and dynamic relaxation for soft tissue.
//!
//! Layers: [`mesh`] (geometry and readers), [`material`] (Ψ, S), [`element`] (precomputed
//! element blocks and their force kernels), [`model`] (a validated problem ready to solve),
//! [`integrator`] (the time-stepping loops), [`case`] (case files: parse, validate, build),
//! [`io`] and [`error`].

pub mod bench;
pub mod case;
pub mod contact;
pub mod element;
pub mod error;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod integrator;
pub mod interrupt;
pub mod io;
pub mod material;
pub mod math;
pub mod mesh;
pub mod model;
pub mod run;
