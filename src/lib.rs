//! Vicinity shading (A. J. Stewart, "Vicinity Shading for Enhanced Perception of Volumetric
//! Data", IEEE Visualization 2003) for CT and MRI volumes.
//!
//! The light volume holds, for every voxel u, the fraction Ẽ(u) of uniform "cloudy day" light
//! that reaches it past the occluders in its vicinity, where a voxel is occluded by any voxel at
//! least as dense (§3.3). One light volume serves every isosurface at once. The semantics are
//! pinned down in the project's SPEC and summarised in the README.
//!
//! Backends: the exact CPU sweep (`cpu::sweep`, checked against the brute-force `cpu::oracle`)
//! and, with the default `gpu` feature, wgpu compute kernels (`gpu`, checked against the CPU
//! sweep), which can also hand a renderer its light volume as a 3D texture on its own device.
//!
//! ```no_run
//! use vicinity::{io, Params};
//! let volume = io::read(std::path::Path::new("data/headsq.nrrd"))?;
//! let light = vicinity::compute(&volume, &Params::default())?;
//! io::nrrd::write(std::path::Path::new("light.nrrd"), &light, true)?;
//! # Ok::<(), vicinity::Error>(())
//! ```

pub mod bench;
pub mod cpu;
pub mod directions;
pub mod engine;
pub mod error;
pub mod field;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod heuristic;
pub mod io;
pub mod lines;
pub mod params;
pub mod render;
pub mod report;
pub mod subset;
pub mod synthetic;
pub mod tf;
pub mod volume;

pub use directions::DirectionSet;
pub use engine::{compute, compute_with_directions, compute_with_progress, LightVolume, RunStats};
pub use error::{Error, Result};
pub use params::{Backend, Occlusion, Params, Radius, StepHeuristic};
pub use subset::Needed;
pub use volume::{Geometry, Samples, ScalarType, Volume};
