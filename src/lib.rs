//! Vicinity shading (A. J. Stewart, "Vicinity Shading for Enhanced Perception of Volumetric
//! Data", IEEE Visualization 2003) for CT and MRI volumes.
//!
//! The light volume holds, for every voxel u, the fraction Ẽ(u) of uniform "cloudy day" light
//! that reaches it past the occluders in its vicinity, where a voxel is occluded by any voxel at
//! least as dense (§3.3). One light volume serves every isosurface at once. The semantics are
//! pinned down in the project's SPEC and summarised in docs/exactness.md.
//!
//! An [`Engine`] owns the backend: the exact CPU sweep (`cpu::sweep`, checked against the
//! brute-force `cpu::oracle`) or, with the default `gpu` feature, wgpu compute kernels (`gpu`,
//! checked against the CPU sweep), which can also hand a renderer its light volume as a 3D
//! texture on the renderer's own device ([`Engine::from_device`]). Each GPU kernel has a CPU
//! mirror of the same name under `cpu`.
//!
//! ```no_run
//! use vicinity::{io, Backend, Engine, Params};
//! let volume = io::read(std::path::Path::new("data/headsq.nrrd"))?;
//! let engine = Engine::new(Backend::Auto)?;
//! let light = engine.compute(&volume, &Params::default())?;
//! io::nrrd::write(std::path::Path::new("light.nrrd"), &light, true)?;
//! // Or, on the process's shared engine for `params.backend`:
//! let light = vicinity::compute(&volume, &Params::default())?;
//! # Ok::<(), vicinity::Error>(())
//! ```

pub mod bench;
pub mod brick;
pub mod cancel;
pub mod cpu;
pub mod directions;
pub mod engine;
pub mod error;
pub mod field;
pub mod files;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod grid;
pub mod heuristic;
pub mod host;
pub mod io;
pub mod lines;
pub mod params;
pub mod render;
pub mod report;
pub mod run;
pub mod subset;
pub mod synthetic;
pub mod tf;
pub mod volume;

pub use brick::{Brick, Placement};
pub use cancel::Cancel;
pub use directions::DirectionSet;
pub use engine::{
    available_memory, check_memory, compute, compute_with_directions, compute_with_progress,
    memory_needed, memory_needed_for, memory_needed_on, Engine, GpuStats, RunOptions, RunStats,
    SubsetStats,
};
pub use error::{Error, GpuError, Result, Setting};
pub use params::{Backend, Occlusion, Params, Radius, Resolved, StepHeuristic};
pub use subset::Needed;
pub use volume::{Geometry, LightVolume, Samples, ScalarType, Volume};
