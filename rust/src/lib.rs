//! ppr_rs core: model, planning evaluation, flatness maps, controllers and RK4 simulation of the
//! PPR mobile robot with a flexible joint. Pure Rust; the Python bindings live in [`py`] behind
//! the `python` feature.

#![deny(missing_docs)]

pub mod batch;
pub mod control;
pub mod disturbance;
pub mod error;
pub mod flatness;
pub mod integrate;
pub mod metrics;
pub mod model;
pub mod noise;
pub mod params;
pub mod pool;
pub mod real;
pub mod sampled;
pub mod sim;
pub mod trajectory;
pub mod workers;

#[cfg(feature = "python")]
pub mod py;

/// The nalgebra whose types the API takes and returns (so that a dependent crate, and
/// the `forward_controller!` macro, name the same version).
pub use nalgebra;

pub use control::{Controller, Flatness, Passivity};
pub use error::{Error, Result};
pub use params::Params;
pub use trajectory::Trajectory;
