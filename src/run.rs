//! One run, planned in the library: "compute this input into this output under this memory
//! limit" (issue 31).
//!
//! A [`Plan`] takes an [`Input`] (a volume in memory, or a file), the [`Params`], the backend and
//! the [`Limits`] (a memory limit, a brick size), and decides once, before any device is opened:
//!
//! - whether the run is **whole** or **bricked** ([`Shape`]): bricked when a brick size is given,
//!   or when the whole run would not fit the memory limit ([`crate::brick::brick_size_within`]);
//! - for a bricked run of a file whose samples lie uncompressed, that its bricks are **read from
//!   the file** one at a time ([`crate::io::layout`]), so the input is never held whole;
//! - that the input is good (finite samples, valid parameters, memory to run it), that the output
//!   can be written (its format, its folder) and that it is none of the files the input was read
//!   from.
//!
//! [`Plan::run`] then computes on an [`Engine`] and publishes the output whole: a whole run's
//! light volume through [`crate::io::write`], a bricked run's brick by brick through
//! [`crate::io::bricked::BrickedOutput`]. `vicinity compute` is this plan with its flags mapped
//! onto it and its outcome printed. Errors carry the input's path where they concern its
//! samples.
//!
//! ```no_run
//! use vicinity::run::{Input, Limits, Output, Plan};
//! use vicinity::{Backend, Engine, Params};
//! let input = Input::file("scan.nrrd");
//! let limits = Limits { memory_limit: Some(8 << 30), brick: None };
//! let output = Output { path: "light.nrrd".into(), gzip: false };
//! let plan = Plan::new(input, &Params::default(), Backend::Auto, limits, output)?;
//! let outcome = plan.run(&Engine::new(Backend::Auto)?, &mut |_, _| {})?;
//! println!("{} bricks in {:.1} s", plan.bricks(), outcome.seconds);
//! # Ok::<(), vicinity::Error>(())
//! ```

use std::path::{Path, PathBuf};

use crate::brick::{self, BrickSource};
use crate::engine::{Engine, RunStats};
use crate::error::{Error, Result};
use crate::io::layout::RawLayout;
use crate::io::raw::RawSpec;
use crate::io::{self, ReadOptions};
use crate::params::{Backend, Params};
use crate::volume::Volume;

/// What a run reads.
pub enum Input {
    /// A volume already in memory, named `name` in reports; `sources` are the files it was read
    /// from (none for a volume made in memory), which no output may replace.
    Volume {
        volume: Volume,
        name: String,
        sources: Vec<PathBuf>,
    },
    /// A volume file or DICOM folder, read with `options`, or a headerless file laid out as
    /// `raw` says.
    File {
        path: PathBuf,
        options: ReadOptions,
        raw: Option<RawSpec>,
    },
}

impl Input {
    /// A file read with the default options.
    pub fn file(path: impl Into<PathBuf>) -> Input {
        Input::File {
            path: path.into(),
            options: ReadOptions::default(),
            raw: None,
        }
    }
}

/// How a run may use memory.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Limits {
    /// Bytes the run may hold: when the whole run would not fit, it runs in bricks that do.
    pub memory_limit: Option<u64>,
    /// Run in bricks of at most this many voxels per axis (whether or not it would fit).
    pub brick: Option<[usize; 3]>,
}

/// Where the light volume goes: a file in the format its name gives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Output {
    pub path: PathBuf,
    /// Compress its data (NRRD, MetaImage; a NIfTI is compressed by its `.nii.gz` name).
    pub gzip: bool,
}

/// The shape a plan gave its run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// The whole grid in one run.
    Whole,
    /// Bricks of at most `size`, each grown by `halo`.
    Bricked {
        size: [usize; 3],
        halo: [usize; 3],
        bricks: usize,
        /// Each brick read from the file (else cut from the volume in memory).
        read_by_brick: bool,
        /// The bricked run's peak host memory, estimated ([`brick::bricked_memory`]).
        memory_estimate: u64,
    },
}

/// What a run's input is held as.
enum Source {
    Memory(Volume),
    Layout(RawLayout),
}

impl Source {
    fn as_brick_source(&self) -> &dyn BrickSource {
        match self {
            Source::Memory(volume) => volume,
            Source::Layout(layout) => layout,
        }
    }
}

/// A run, checked and planned; [`Plan::run`] computes it.
pub struct Plan {
    source: Source,
    name: String,
    origin: Option<PathBuf>,
    params: Params,
    shape: Shape,
    output: Output,
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Wall time of the computation: the engine's (excluding file I/O) for a whole run, the
    /// bricks' with their reads and writes for a bricked one.
    pub seconds: f64,
    /// A whole run's statistics ([`Engine::run`]); None for a bricked run.
    pub stats: Option<RunStats>,
    /// What a user should hear about (e.g. `auto` running on the CPU for want of a GPU).
    pub warnings: Vec<String>,
}

impl Plan {
    /// Checks the output's name, reads the input (or, for a bricked run of an uncompressed
    /// file, only its layout), plans the run within `limits` for `backend`, and checks what can
    /// be checked before a device is opened. Nothing is written.
    pub fn new(
        input: Input,
        params: &Params,
        backend: Backend,
        limits: Limits,
        output: Output,
    ) -> Result<Plan> {
        // Refuse an unknown output name before reading anything.
        io::Format::for_output_gzip(&output.path, output.gzip)?;
        let origin = match &input {
            Input::File { path, .. } => Some(path.clone()),
            Input::Volume { .. } => None,
        };
        let with_origin = |e: Error| match &origin {
            Some(p) => e.with_origin(p),
            None => e,
        };
        let size_for = |source: &dyn BrickSource| -> Result<[usize; 3]> {
            match (limits.brick, limits.memory_limit) {
                (Some(size), _) => Ok(size),
                (None, Some(limit)) => brick::brick_size_within(source, params, backend, limit),
                (None, None) => Ok(source.dims()),
            }
        };
        let bricked = limits.brick.is_some() || limits.memory_limit.is_some();
        // A bricked run of a file whose samples lie uncompressed reads it a brick at a time.
        if let (true, Input::File { path, options, raw }) = (bricked, &input) {
            let layout = match raw {
                None => io::layout::open(path, options)?,
                Some(spec) => Some(io::raw::layout(path, spec)?),
            };
            if let Some(layout) = layout {
                let size = size_for(&layout).map_err(with_origin)?;
                if size != layout.dims {
                    let name = layout.path.display().to_string();
                    let sources = layout.sources();
                    let shape =
                        bricked_shape(&layout, params, backend, size, true).map_err(with_origin)?;
                    let source = Source::Layout(layout);
                    io::check_not_input(&io::output_files(&output.path, output.gzip), &sources)?;
                    io::probe_output(&output.path)?;
                    return Ok(Plan {
                        source,
                        name,
                        origin,
                        params: params.clone(),
                        shape,
                        output,
                    });
                }
            }
        }
        let (volume, name, sources) = match input {
            Input::Volume {
                volume,
                name,
                sources,
            } => (volume, name, sources),
            Input::File { path, options, raw } => {
                let (volume, sources) = match raw {
                    None => io::read_with_sources(&path, &options)?,
                    Some(spec) => io::read_raw_with_sources(&path, &spec)?,
                };
                (volume, path.display().to_string(), sources)
            }
        };
        // No output file may be one of the files just read (the header, a data file, a slice).
        io::check_not_input(&io::output_files(&output.path, output.gzip), &sources)?;
        io::check_output(&output.path, volume.dims(), &volume.geometry, output.gzip)?;
        let size = size_for(&volume).map_err(with_origin)?;
        let shape = if size != volume.dims() || limits.brick.is_some() {
            volume.check_finite().map_err(with_origin)?;
            bricked_shape(&volume, params, backend, size, false).map_err(with_origin)?
        } else {
            // Bad input is refused before a device is opened (drivers may print on opening).
            Engine::check(&volume, params).map_err(with_origin)?;
            Shape::Whole
        };
        let source = Source::Memory(volume);
        Ok(Plan {
            source,
            name,
            origin,
            params: params.clone(),
            shape,
            output,
        })
    }

    /// Computes the planned run on `engine` (whose backend should be the one planned for) and
    /// publishes the output; `progress` hears (done, total) as sweeps finish.
    pub fn run(&self, engine: &Engine, progress: &mut dyn FnMut(usize, usize)) -> Result<Outcome> {
        let with_origin = |e: Error| match &self.origin {
            Some(p) => e.with_origin(p),
            None => e,
        };
        match (&self.shape, &self.source) {
            (Shape::Whole, Source::Memory(volume)) => {
                let (light, stats) = engine
                    .run(volume, &self.params, Default::default(), progress)
                    .map_err(with_origin)?;
                io::write(&self.output.path, &light.into_volume()?, self.output.gzip)?;
                Ok(Outcome {
                    seconds: stats.seconds,
                    warnings: stats.warnings.clone(),
                    stats: Some(stats),
                })
            }
            (Shape::Whole, Source::Layout(_)) => {
                unreachable!("a whole run holds its volume in memory")
            }
            (Shape::Bricked { size, .. }, source) => {
                let source = source.as_brick_source();
                let mut out = io::bricked::BrickedOutput::create(
                    &self.output.path,
                    source.dims(),
                    source.geometry(),
                    self.output.gzip,
                )?;
                let start = std::time::Instant::now();
                brick::compute_bricks(
                    engine,
                    source,
                    &self.params,
                    Default::default(),
                    *size,
                    progress,
                    &mut |core, b| out.write_box(core, b),
                )
                .map_err(with_origin)?;
                out.finish()?;
                Ok(Outcome {
                    seconds: start.elapsed().as_secs_f64(),
                    stats: None,
                    warnings: engine.warnings().to_vec(),
                })
            }
        }
    }

    /// Whole or bricked, and how.
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// The number of runs: 1 for a whole run, else the bricks.
    pub fn bricks(&self) -> usize {
        match self.shape {
            Shape::Whole => 1,
            Shape::Bricked { bricks, .. } => bricks,
        }
    }

    /// The input as reports name it.
    pub fn input_name(&self) -> &str {
        &self.name
    }

    /// The grid's size.
    pub fn dims(&self) -> [usize; 3] {
        self.source.as_brick_source().dims()
    }

    /// The grid's spacing.
    pub fn spacing(&self) -> [f64; 3] {
        self.source.as_brick_source().geometry().spacing
    }

    /// The grid's voxels.
    pub fn voxels(&self) -> u64 {
        self.dims().iter().map(|&n| n as u64).product()
    }

    /// The parameters the plan runs with.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The output.
    pub fn output(&self) -> &Path {
        &self.output.path
    }
}

/// The bricked shape of a run of `source` in bricks of `size`, its parameters checked.
fn bricked_shape(
    source: &dyn BrickSource,
    params: &Params,
    backend: Backend,
    size: [usize; 3],
    read_by_brick: bool,
) -> Result<Shape> {
    let spacing = source.geometry().spacing;
    // Bad input is refused before a device is opened (the samples are checked brick by brick).
    Engine::check_params(params, spacing)?;
    let halo = brick::halo(params, spacing)?;
    let bricks = crate::grid::Brick::plan(source.dims(), size, halo)?.len();
    let memory_estimate = brick::bricked_memory(source, params, backend, size)?;
    Ok(Shape::Bricked {
        size,
        halo,
        bricks,
        read_by_brick,
        memory_estimate,
    })
}
