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
//! let output = Output::Light { path: "light.nrrd".into(), gzip: false };
//! let plan = Plan::new(input, &Params::default(), Backend::Auto, limits, output)?;
//! let outcome = plan.run(&Engine::new(Backend::Auto)?, &mut |_, _| {})?;
//! println!("{} bricks in {:.1} s", plan.bricks(), outcome.seconds);
//! # Ok::<(), vicinity::Error>(())
//! ```

mod merge;

pub use merge::Merge;

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use crate::brick::{self, BrickSource};
use crate::cancel::Cancel;
use crate::directions::DirectionSet;
use crate::engine::{Engine, RunOptions, RunStats};
use crate::error::{Error, Result, Setting};
use crate::grid::{Brick, BrickPlan, Placement};
use crate::io::layout::RawLayout;
use crate::io::raw::RawSpec;
use crate::io::{self, ReadOptions};
use crate::params::{Backend, Params};
use crate::volume::{Geometry, LightVolume, Volume};

/// What a run reads.
pub enum Input<'a> {
    /// A volume already in memory, named `name` in reports; `sources` are the files it was read
    /// from (none for a volume made in memory), which no output may replace.
    Volume {
        volume: Volume,
        name: String,
        sources: Vec<PathBuf>,
    },
    /// As [`Input::Volume`], borrowed: the caller keeps the volume (a renderer that computes
    /// the light of the volume it shows). A bricked run cuts its bricks from it.
    Borrowed {
        volume: &'a Volume,
        name: String,
        sources: Vec<PathBuf>,
    },
    /// A brick the caller cut (a Dask chunk grown by its halo, [`crate::grid::Brick::around`]),
    /// at `placement` in the whole grid: the run computes the light of the placement's core,
    /// equal to the whole run's there, and returns or writes that core alone.
    Placed {
        volume: Volume,
        placement: Placement,
        name: String,
    },
    /// A volume file or DICOM folder, read with `options`, or a headerless file laid out as
    /// `raw` says.
    File {
        path: PathBuf,
        options: ReadOptions,
        raw: Option<RawSpec>,
    },
}

impl Input<'_> {
    /// A file read with the default options.
    pub fn file(path: impl Into<PathBuf>) -> Input<'static> {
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

/// Where a run's result goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Output {
    /// The light volume, a file in the format its name gives; `gzip` compresses its data (NRRD,
    /// MetaImage; a NIfTI is compressed by its `.nii.gz` name).
    Light { path: PathBuf, gzip: bool },
    /// The light volume, returned in [`Outcome::light`] (a library caller's, Python's).
    Memory,
    /// The partial sums of direction shard `shard` = [i, n] ([`crate::DirectionSet::shard`]) in
    /// a sums file ([`crate::io::sums`]) for a later merge: of the whole grid, or of one brick
    /// (`part`, read by itself from the file where its samples lie uncompressed).
    Sums {
        path: PathBuf,
        shard: [usize; 2],
        part: Option<Part>,
    },
    /// The light volume left on the engine's GPU as a buffer and a 3D texture of `format`
    /// ([`Engine::compute_on_device`]), in [`Outcome::device`]: a renderer's. A whole run only.
    #[cfg(feature = "gpu")]
    Device { format: crate::gpu::LightFormat },
    /// As [`Output::Sums`], returned in [`Outcome::sums`] instead of written (a Dask task's,
    /// to be added to the other shards' before the ratio, [`crate::cpu::finalize::ratio`]).
    MemorySums {
        shard: [usize; 2],
        part: Option<Part>,
    },
}

impl Output {
    /// The file the run writes (none for [`Output::Memory`]).
    pub fn path(&self) -> Option<&Path> {
        match self {
            Output::Light { path, .. } | Output::Sums { path, .. } => Some(path),
            Output::Memory | Output::MemorySums { .. } => None,
            #[cfg(feature = "gpu")]
            Output::Device { .. } => None,
        }
    }
}

/// One brick of the plan that bricks of `size` cut the grid into: brick `index` of `count`
/// ([`crate::grid::Brick::plan`]'s order, from 0). `count` is checked against the plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Part {
    pub index: usize,
    pub count: usize,
    pub size: [usize; 3],
}

/// The shape a plan gave its run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// The whole grid in one run.
    Whole,
    /// A brick the caller cut ([`Input::Placed`]), its core computed.
    Placed(Placement),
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
    /// One brick of a bricked plan, for its partial sums: its core and its box grown by the
    /// halo, in the whole grid.
    Part {
        part: Part,
        brick: Brick,
        /// The grown brick was read by itself from the file (else cut from the whole volume).
        read_by_brick: bool,
    },
}

/// What a run's input is held as.
enum Source<'a> {
    Memory(Cow<'a, Volume>),
    Layout(RawLayout),
}

impl Source<'_> {
    fn as_brick_source(&self) -> &dyn BrickSource {
        match self {
            Source::Memory(volume) => volume.as_ref(),
            Source::Layout(layout) => layout,
        }
    }
}

/// A run, checked and planned; [`Plan::run`] computes it.
pub struct Plan<'a> {
    /// The samples the run reads: the whole volume, a file's layout, or one grown brick.
    source: Source<'a>,
    /// The whole grid's size and geometry.
    dims: [usize; 3],
    geometry: Geometry,
    name: String,
    origin: Option<PathBuf>,
    params: Params,
    shape: Shape,
    output: Output,
    /// Stops the run before its next sweep or brick ([`Plan::with_cancel`]).
    cancel: Option<Cancel>,
}

/// What a run did.
#[derive(Default)]
pub struct Outcome {
    /// Wall time of the computation: the engine's (excluding file I/O) for a whole run or a
    /// shard, the bricks' with their reads and writes for a bricked one.
    pub seconds: f64,
    /// The engine's statistics ([`Engine::run`]) of a whole run or a shard; None for a bricked
    /// run.
    pub stats: Option<RunStats>,
    /// What a user should hear about (e.g. `auto` running on the CPU for want of a GPU).
    pub warnings: Vec<String>,
    /// The light volume, for [`Output::Memory`] (of a placed brick, its core's).
    pub light: Option<LightVolume>,
    /// The two sums (Σ L·c, Σ L_max·c) of every voxel, for [`Output::MemorySums`].
    pub sums: Option<Vec<[f64; 2]>>,
    /// The light volume on the device, for [`Output::Device`].
    #[cfg(feature = "gpu")]
    pub device: Option<crate::gpu::DeviceLight>,
}

impl Outcome {
    /// The outcome of one engine run: its time, warnings and statistics, and the light.
    fn of(stats: RunStats, light: Option<LightVolume>) -> Outcome {
        Outcome {
            seconds: stats.seconds,
            warnings: stats.warnings.clone(),
            stats: Some(stats),
            light,
            ..Default::default()
        }
    }
}

/// The input once read: the volume, its name and every file it was read from.
type Read<'a> = (Cow<'a, Volume>, String, Vec<PathBuf>);

fn read(input: Input<'_>) -> Result<Read<'_>> {
    Ok(match input {
        Input::Volume {
            volume,
            name,
            sources,
        } => (Cow::Owned(volume), name, sources),
        Input::Borrowed {
            volume,
            name,
            sources,
        } => (Cow::Borrowed(volume), name, sources),
        Input::Placed { volume, name, .. } => (Cow::Owned(volume), name, Vec::new()),
        Input::File { path, options, raw } => {
            let (volume, sources) = match raw {
                None => io::read_with_sources(&path, &options)?,
                Some(spec) => io::read_raw_with_sources(&path, &spec)?,
            };
            (Cow::Owned(volume), path.display().to_string(), sources)
        }
    })
}

/// The layout of a file input whose samples lie uncompressed, for reading it by brick.
fn layout(input: &Input) -> Result<Option<RawLayout>> {
    match input {
        Input::File { path, options, raw } => match raw {
            None => io::layout::open(path, options),
            Some(spec) => io::raw::layout(path, spec).map(Some),
        },
        Input::Volume { .. } | Input::Borrowed { .. } | Input::Placed { .. } => Ok(None),
    }
}

impl<'a> Plan<'a> {
    /// Checks the output's name, reads the input (or, for a bricked run of an uncompressed
    /// file, only its layout; for a brick's sums, only that brick grown by its halo), plans the
    /// run within `limits` for `backend`, and checks what can be checked before a device is
    /// opened. Nothing is written.
    pub fn new(
        input: Input<'a>,
        params: &Params,
        backend: Backend,
        limits: Limits,
        output: Output,
    ) -> Result<Plan<'a>> {
        let origin = match &input {
            Input::File { path, .. } => Some(path.clone()),
            Input::Volume { .. } | Input::Borrowed { .. } | Input::Placed { .. } => None,
        };
        let plan = match &output {
            _ if matches!(input, Input::Placed { .. }) => {
                Plan::placed(input, params, limits, &output)?
            }
            Output::Light { path, gzip } => {
                // Refuse an unknown output name before reading anything.
                io::Format::for_output_gzip(path, *gzip)?;
                Plan::light(input, params, backend, limits, Some((path, *gzip)), &origin)?
            }
            Output::Memory => Plan::light(input, params, backend, limits, None, &origin)?,
            #[cfg(feature = "gpu")]
            Output::Device { .. } => {
                let planned = Plan::light(input, params, backend, limits, None, &origin)?;
                if planned.4 != Shape::Whole {
                    return Err(Error::InvalidParameter(
                        "a light volume left on the device is computed whole: give no brick \
                         size, and a memory limit it fits"
                            .into(),
                    ));
                }
                planned
            }
            Output::Sums { .. } | Output::MemorySums { .. } => {
                if limits != Limits::default() {
                    return Err(Error::InvalidParameter(
                        "partial sums are of one brick at a time: give a Part, not Limits".into(),
                    ));
                }
                Plan::sums(input, params, &output, &origin)?
            }
        };
        let (source, dims, geometry, name, shape) = plan;
        Ok(Plan {
            source,
            dims,
            geometry,
            name,
            origin,
            params: params.clone(),
            shape,
            output,
            cancel: None,
        })
    }

    /// The plan with a cancel switch: once it is set, from any thread, [`Plan::run`] stops
    /// before its next sweep (or brick) with [`Error::Cancelled`] and publishes nothing.
    pub fn with_cancel(mut self, cancel: Cancel) -> Plan<'a> {
        self.cancel = Some(cancel);
        self
    }

    fn options(&self) -> RunOptions<'_> {
        RunOptions {
            cancel: self.cancel.as_ref(),
            ..Default::default()
        }
    }

    /// A placed brick's plan: its core's light, to memory or to a file.
    fn placed(
        input: Input<'a>,
        params: &Params,
        limits: Limits,
        output: &Output,
    ) -> Result<Planned<'a>> {
        let Input::Placed {
            volume,
            placement,
            name,
        } = input
        else {
            unreachable!("a placed plan's input is placed")
        };
        if limits != Limits::default() {
            return Err(Error::InvalidParameter(
                "a placed brick runs whole: give no Limits".into(),
            ));
        }
        placement.validate(volume.dims())?;
        let first = placement.core.map(|[lo, _]| lo);
        match output {
            Output::Light { path, gzip } => {
                io::Format::for_output_gzip(path, *gzip)?;
                let dims = placement.core.map(|[lo, hi]| hi + 1 - lo);
                let geometry = crate::grid::shifted(&volume.geometry, first);
                io::check_output(path, dims, &geometry, *gzip)?;
            }
            Output::Memory => {}
            Output::Sums { .. } | Output::MemorySums { .. } => {
                return Err(Error::InvalidParameter(
                    "a placed brick gives its core's light; for sums give a Part".into(),
                ))
            }
            #[cfg(feature = "gpu")]
            Output::Device { .. } => {
                return Err(Error::InvalidParameter(
                    "a placed brick's light comes back to memory or a file, not a device".into(),
                ))
            }
        }
        Engine::check(&volume, params)?;
        let geometry = volume.geometry.clone();
        let shape = Shape::Placed(placement);
        let source = Source::Memory(Cow::Owned(volume));
        Ok((source, placement.whole, geometry, name, shape))
    }

    /// A light volume's plan: whole, bricked in memory, or bricked from the file.
    fn light(
        input: Input<'a>,
        params: &Params,
        backend: Backend,
        limits: Limits,
        file: Option<(&Path, bool)>,
        origin: &Option<PathBuf>,
    ) -> Result<Planned<'a>> {
        let with_origin = |e: Error| origin_of(e, origin);
        let size_for = |source: &dyn BrickSource| -> Result<[usize; 3]> {
            match (limits.brick, limits.memory_limit) {
                (Some(size), _) => Ok(size),
                (None, Some(limit)) => brick::brick_size_within(source, params, backend, limit),
                (None, None) => Ok(source.dims()),
            }
        };
        let outputs = file.map_or(Vec::new(), |(path, _)| io::output_files(path));
        // A bricked run of a file whose samples lie uncompressed, to a file, reads it a brick at
        // a time.
        if let (Some((path, _)), true) = (file, limits != Limits::default()) {
            if let Some(layout) = layout(&input)? {
                let size = size_for(&layout).map_err(with_origin)?;
                if size != layout.dims {
                    let name = layout.path.display().to_string();
                    let shape =
                        bricked_shape(&layout, params, backend, size, true).map_err(with_origin)?;
                    io::check_not_input(&outputs, &layout.sources())?;
                    io::probe_output(path)?;
                    let (dims, geometry) = (layout.dims, layout.geometry.clone());
                    return Ok((Source::Layout(layout), dims, geometry, name, shape));
                }
            }
        }
        let (volume, name, sources) = read(input)?;
        // No output file may be one of the files just read (the header, a data file, a slice).
        io::check_not_input(&outputs, &sources)?;
        if let Some((path, gzip)) = file {
            io::check_output(path, volume.dims(), &volume.geometry, gzip)?;
        }
        let size = size_for(volume.as_ref()).map_err(with_origin)?;
        let shape = if size != volume.dims() || limits.brick.is_some() {
            volume.check_finite().map_err(with_origin)?;
            bricked_shape(volume.as_ref(), params, backend, size, false).map_err(with_origin)?
        } else {
            // Bad input is refused before a device is opened (drivers may print on opening).
            Engine::check(&volume, params).map_err(with_origin)?;
            Shape::Whole
        };
        let (dims, geometry) = (volume.dims(), volume.geometry.clone());
        Ok((Source::Memory(volume), dims, geometry, name, shape))
    }

    /// A shard's sums plan: of the whole grid, or of one brick read by itself where it can be.
    fn sums(
        input: Input<'a>,
        params: &Params,
        output: &Output,
        origin: &Option<PathBuf>,
    ) -> Result<Planned<'a>> {
        let (path, shard, part) = match output {
            Output::Sums { path, shard, part } => (Some(path.as_path()), *shard, *part),
            Output::MemorySums { shard, part } => (None, *shard, *part),
            _ => unreachable!("a sums plan writes sums"),
        };
        let with_origin = |e: Error| origin_of(e, origin);
        let layout = match part {
            Some(_) => layout(&input)?,
            None => None,
        };
        let (whole, name, sources) = match layout {
            Some(ref l) => (None, l.path.display().to_string(), l.sources()),
            None => {
                let (volume, name, sources) = read(input)?;
                (Some(volume), name, sources)
            }
        };
        if let Some(path) = path {
            io::check_not_input(&[path.to_path_buf()], &sources)?;
            io::probe_output(path)?;
        }
        let source: &dyn BrickSource = match (&layout, &whole) {
            (Some(l), _) => l,
            (None, Some(volume)) => volume.as_ref(),
            (None, None) => unreachable!("a volume is read whole without a layout"),
        };
        let (dims, geometry) = (source.dims(), source.geometry().clone());
        DirectionSet::icosphere(params.directions)?.shard(shard[0], shard[1])?;
        let Some(part) = part else {
            let volume = whole.expect("a whole-grid shard reads its volume whole");
            Engine::check(&volume, params).map_err(with_origin)?;
            return Ok((Source::Memory(volume), dims, geometry, name, Shape::Whole));
        };
        // The brick, grown by its halo, read and checked before a device is opened.
        Engine::check_params(params, geometry.spacing).map_err(with_origin)?;
        let plan = BrickPlan::new(dims, part.size, brick::halo(params, geometry.spacing)?)?;
        if part.count != plan.len() || part.index >= part.count {
            let n = plan.len();
            return Err(Error::InvalidParameter(format!(
                "{} {}/{}: {} {:?} cuts this grid into {n} bricks: give {} I/{n} with I from 0 \
                 to {}",
                Setting::Part.marker(),
                part.index,
                part.count,
                Setting::Brick.marker(),
                part.size,
                Setting::Part.marker(),
                n - 1
            )));
        }
        let b = plan.get(part.index);
        let grown = source.read_box(b.grown).map_err(with_origin)?;
        grown.check_finite().map_err(with_origin)?;
        let shape = Shape::Part {
            part,
            brick: b,
            read_by_brick: layout.is_some(),
        };
        Ok((
            Source::Memory(Cow::Owned(grown)),
            dims,
            geometry,
            name,
            shape,
        ))
    }

    /// Computes the planned run on `engine` (whose backend should be the one planned for) and
    /// publishes the output; `progress` hears (done, total) as sweeps finish.
    pub fn run(&self, engine: &Engine, progress: &mut dyn FnMut(usize, usize)) -> Result<Outcome> {
        let with_origin = |e: Error| origin_of(e, &self.origin);
        let file = match &self.output {
            Output::Light { path, gzip } => Some((path.as_path(), *gzip)),
            _ => None,
        };
        match (&self.shape, &self.source) {
            _ if matches!(self.output, Output::Sums { .. } | Output::MemorySums { .. }) => {
                let Source::Memory(volume) = &self.source else {
                    unreachable!("a shard's samples are in memory")
                };
                self.run_sums(engine, volume, progress).map_err(with_origin)
            }
            #[cfg(feature = "gpu")]
            (Shape::Whole, Source::Memory(volume))
                if matches!(self.output, Output::Device { .. }) =>
            {
                let Output::Device { format } = self.output else {
                    unreachable!("matched")
                };
                let start = std::time::Instant::now();
                let params = &self.params;
                let device = engine
                    .run_on_device(volume, params, self.options(), format, progress)
                    .map_err(with_origin)?;
                Ok(Outcome {
                    seconds: start.elapsed().as_secs_f64(),
                    warnings: engine.warnings().to_vec(),
                    device: Some(device),
                    ..Default::default()
                })
            }
            (Shape::Whole, Source::Memory(volume)) => {
                let (light, stats) = engine
                    .run(volume, &self.params, self.options(), progress)
                    .map_err(with_origin)?;
                Ok(Outcome::of(stats, publish(light, file)?))
            }
            (Shape::Placed(placement), Source::Memory(volume)) => {
                let (values, stats) =
                    engine.run_brick(volume, placement, &self.params, self.options(), progress)?;
                let first = placement.core.map(|[lo, _]| lo);
                let light = LightVolume {
                    dims: placement.core.map(|[lo, hi]| hi + 1 - lo),
                    geometry: crate::grid::shifted(&volume.geometry, first),
                    values,
                };
                Ok(Outcome::of(stats, publish(light, file)?))
            }
            (Shape::Bricked { size, .. }, source) => {
                let start = std::time::Instant::now();
                let light = self
                    .run_bricked(engine, source, *size, file, progress)
                    .map_err(with_origin)?;
                Ok(Outcome {
                    seconds: start.elapsed().as_secs_f64(),
                    warnings: engine.warnings().to_vec(),
                    light,
                    ..Default::default()
                })
            }
            _ => unreachable!("a light volume's plan is whole, placed or bricked"),
        }
    }

    /// A bricked run: to memory (its light returned) or to `file`, brick by brick.
    fn run_bricked(
        &self,
        engine: &Engine,
        source: &Source,
        size: [usize; 3],
        file: Option<(&Path, bool)>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Option<LightVolume>> {
        let (params, options) = (&self.params, self.options());
        let Some((path, gzip)) = file else {
            let Source::Memory(volume) = source else {
                unreachable!("a bricked run to memory holds its volume")
            };
            let light = brick::compute_bricked(engine, volume, params, options, size, progress)?;
            return Ok(Some(light));
        };
        let mut out = io::bricked::BrickedOutput::create(path, self.dims, &self.geometry, gzip)?;
        brick::compute_bricks(
            engine,
            source.as_brick_source(),
            params,
            options,
            size,
            progress,
            &mut |core, b| out.write_box(core, b),
        )?;
        out.finish()?;
        Ok(None)
    }

    /// Computes a shard's sums (of the whole grid, or of a brick) and writes or returns them.
    fn run_sums(
        &self,
        engine: &Engine,
        volume: &Volume,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Outcome> {
        use crate::io::sums::{self, ShardSums};
        let (path, shard) = match &self.output {
            Output::Sums { path, shard, .. } => (Some(path), *shard),
            Output::MemorySums { shard, .. } => (None, *shard),
            _ => unreachable!("a sums plan's output is sums"),
        };
        let set = DirectionSet::icosphere(self.params.directions)?;
        let subset = set.shard(shard[0], shard[1])?;
        let options = RunOptions {
            directions: Some(&subset),
            ..self.options()
        };
        let params = &self.params;
        let (values, stats) = match self.shape {
            Shape::Part { brick, .. } => {
                let placement = brick.placement(self.dims);
                engine.run_brick_sums(volume, &placement, params, options, progress)
            }
            _ => engine.run_sums(volume, params, options, progress),
        }?;
        let Some(path) = path else {
            return Ok(Outcome {
                sums: Some(values),
                ..Outcome::of(stats, None)
            });
        };
        let file = match self.shape {
            Shape::Part { part, .. } => {
                let halo = crate::brick::halo(params, self.geometry.spacing)?;
                let plan = crate::grid::BrickPlan::new(self.dims, part.size, halo)?;
                ShardSums::of_part(
                    volume,
                    &plan,
                    part.index,
                    &self.geometry,
                    params,
                    &set,
                    shard,
                    stats.backend,
                    values,
                )?
            }
            _ => ShardSums::of(volume, params, &set, shard, stats.backend, values)?,
        };
        sums::write(path, &file)?;
        Ok(Outcome::of(stats, None))
    }

    /// Whole, bricked or one brick, and how.
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// The number of runs: 1 for a whole run or one brick, else the bricks.
    pub fn bricks(&self) -> usize {
        match self.shape {
            Shape::Bricked { bricks, .. } => bricks,
            _ => 1,
        }
    }

    /// The input as reports name it.
    pub fn input_name(&self) -> &str {
        &self.name
    }

    /// The whole grid's size.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// The whole grid's spacing.
    pub fn spacing(&self) -> [f64; 3] {
        self.geometry.spacing
    }

    /// The whole grid's voxels.
    pub fn voxels(&self) -> u64 {
        self.dims.iter().map(|&n| n as u64).product()
    }

    /// The parameters the plan runs with.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The file the run writes (none for [`Output::Memory`]).
    pub fn output(&self) -> Option<&Path> {
        self.output.path()
    }
}

/// What planning found: the samples, the whole grid's size and geometry, the input's name and
/// the shape.
type Planned<'a> = (Source<'a>, [usize; 3], Geometry, String, Shape);

/// Writes `light` to `file` (None returned), or returns it.
fn publish(light: LightVolume, file: Option<(&Path, bool)>) -> Result<Option<LightVolume>> {
    match file {
        Some((path, gzip)) => {
            io::write(path, &light.into_volume()?, gzip)?;
            Ok(None)
        }
        None => Ok(Some(light)),
    }
}

fn origin_of(e: Error, origin: &Option<PathBuf>) -> Error {
    match origin {
        Some(p) => e.with_origin(p),
        None => e,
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
    let bricks = BrickPlan::new(source.dims(), size, halo)?.len();
    let memory_estimate = brick::bricked_memory(source, params, backend, size)?;
    Ok(Shape::Bricked {
        size,
        halo,
        bricks,
        read_by_brick,
        memory_estimate,
    })
}
