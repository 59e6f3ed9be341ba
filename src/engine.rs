//! Volume in, light volume out: the [`Engine`] that owns the backend (and, for the GPU, the
//! device, queue and pipeline cache), runs the sweeps over all direction pairs and the final
//! ratio (Eq. 1), and renders with the same device.
//!
//! One open policy serves every caller (compute, render, report, bench): [`Backend::Cpu`] is the
//! CPU; [`Backend::Gpu`] is any adapter, lavapipe included, and an error without one;
//! [`Backend::Auto`] is a hardware GPU, or the CPU with a warning when no hardware adapter exists
//! (a software adapter is slower than the CPU path). Once an engine is open it never changes
//! backend: a GPU failure (validation, out of memory, a lost device) is an [`Error::Gpu`], never
//! a CPU result in its place.

use std::borrow::Cow;
use std::time::Instant;

use crate::cancel::Cancel;
use crate::directions::DirectionSet;
use crate::error::{Error, Result};
use crate::field::Field;
use crate::params::{Backend, Params, Resolved};
use crate::render::{Frame, Image, RenderOptions, Scene};
use crate::subset::{Needed, Subset};
use crate::volume::{LightVolume, Volume};

#[cfg(feature = "gpu")]
use std::sync::Arc;

/// What a run did and how long it took.
#[derive(Debug, Clone, PartialEq)]
pub struct RunStats {
    /// The backend that ran: `Cpu` or `Gpu`, never `Auto`.
    pub backend: Backend,
    /// GPU runs: the adapter and what the kernel did.
    pub gpu: Option<GpuStats>,
    pub dims: [usize; 3],
    pub directions: usize,
    pub sweeps: usize,
    /// r in physical units.
    pub radius: f64,
    /// r in voxel widths.
    pub radius_voxels: f64,
    /// Wall time of the computation (normals, ranks, sweeps, ratio), excluding file I/O.
    pub seconds: f64,
    /// What a user should hear about (e.g. `auto` running on the CPU for want of a GPU).
    pub warnings: Vec<String>,
    /// Runs limited to needed voxels ([`Needed::Values`]): what was computed.
    pub subset: Option<SubsetStats>,
}

/// What a GPU run reports besides its time.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GpuStats {
    /// "name (type, driver info)".
    pub adapter: String,
    /// Line walks whose on-chip ring overflowed and were redone from global memory.
    pub overflowed_lines: u64,
    /// Depth of the on-chip ring.
    pub ring_depth: u32,
}

/// What a run limited to needed voxels left out.
#[derive(Debug, Clone, PartialEq)]
pub struct SubsetStats {
    /// Voxels whose Ẽ was computed (every other voxel holds 1).
    pub computed: usize,
    pub skipped: usize,
    /// The box the sweeps walked (inclusive voxel ranges per axis; lo > hi when empty).
    pub bounds: [[usize; 2]; 3],
    /// Voxels in that box.
    pub box_voxels: usize,
    /// The lowest needed value: lower values were treated as empty.
    pub lowest: Option<f64>,
}

impl RunStats {
    /// Voxel-direction updates per second.
    pub fn voxel_directions_per_second(&self) -> f64 {
        let n = self.dims.iter().product::<usize>() as f64;
        n * self.directions as f64 / self.seconds
    }
}

/// How one run differs from the default: another direction set, a forced GPU ring depth, a
/// cancel switch.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions<'a> {
    /// Any symmetric direction set instead of the icosphere of `params.directions`.
    pub directions: Option<&'a DirectionSet>,
    /// Force the GPU's on-chip ring to this many entries (walks that need more are redone
    /// exactly from global memory): a speed option, never an accuracy one. The CPU ignores it.
    pub ring_depth: Option<u32>,
    /// Stops the run before its next sweep once set ([`Error::Cancelled`]; in a bricked run,
    /// before its next brick too).
    pub cancel: Option<&'a Cancel>,
}

/// A backend, opened: computes light volumes and renders images.
pub struct Engine {
    /// `Cpu` or `Gpu`.
    backend: Backend,
    #[cfg(feature = "gpu")]
    gpu: Option<Arc<crate::gpu::Gpu>>,
    warnings: Vec<String>,
}

/// The GPU settings of a run: its ring depth, and the sweep kernel `gpu` prefers.
#[cfg(feature = "gpu")]
fn gpu_options(gpu: &crate::gpu::Gpu, options: &RunOptions) -> crate::gpu::GpuOptions {
    crate::gpu::GpuOptions {
        ring_depth: options.ring_depth,
        kernel: crate::gpu::sweep::SweepKernel::preferred(gpu),
        ..Default::default()
    }
}

impl Engine {
    /// The CPU engine.
    pub fn cpu() -> Engine {
        Engine {
            backend: Backend::Cpu,
            #[cfg(feature = "gpu")]
            gpu: None,
            warnings: Vec::new(),
        }
    }

    /// Opens `choice` by the one policy of the module docs.
    pub fn new(choice: Backend) -> Result<Engine> {
        Engine::open(choice, false)
    }

    /// As [`Engine::new`]; with `software`, `Auto` also takes a software adapter (lavapipe) when
    /// there is no hardware GPU (tests and reports use it to exercise the GPU path everywhere).
    pub fn open(choice: Backend, software: bool) -> Result<Engine> {
        match choice {
            Backend::Cpu => Ok(Engine::cpu()),
            #[cfg(feature = "gpu")]
            Backend::Gpu => Ok(Engine::from_gpu(Arc::new(crate::gpu::Gpu::new(false)?))),
            #[cfg(feature = "gpu")]
            Backend::Auto => match crate::gpu::Gpu::new(!software) {
                Ok(gpu) => Ok(Engine::from_gpu(Arc::new(gpu))),
                Err(Error::BackendUnavailable(why)) => Ok(Engine {
                    warnings: vec![format!("{why}; computing on the CPU")],
                    ..Engine::cpu()
                }),
                Err(e) => Err(e),
            },
            #[cfg(not(feature = "gpu"))]
            Backend::Gpu => Err(Error::BackendUnavailable(
                "this build has no GPU backend (built without the `gpu` feature)".into(),
            )),
            #[cfg(not(feature = "gpu"))]
            Backend::Auto => {
                let _ = software;
                Ok(Engine {
                    warnings: vec![
                        "this build has no GPU backend; computing on the CPU".to_string()
                    ],
                    ..Engine::cpu()
                })
            }
        }
    }

    /// The engine for `choice` shared by the whole process (opening an adapter costs tens of
    /// milliseconds and a device per call would rebuild every pipeline): what [`compute`] and
    /// the command-line tool use.
    pub fn shared(choice: Backend) -> Result<&'static Engine> {
        use std::sync::OnceLock;
        type Slot = OnceLock<std::result::Result<Engine, Error>>;
        static SLOTS: [Slot; 3] = [OnceLock::new(), OnceLock::new(), OnceLock::new()];
        let slot = match choice {
            Backend::Auto => &SLOTS[0],
            Backend::Cpu => &SLOTS[1],
            Backend::Gpu => &SLOTS[2],
        };
        slot.get_or_init(|| Engine::new(choice))
            .as_ref()
            .map_err(|e| match e {
                Error::Gpu(g) => Error::Gpu(g.clone()),
                Error::BackendUnavailable(why) => Error::BackendUnavailable(why.clone()),
                // Opening returns no other kind of error; keep its words if it ever does.
                other => Error::BackendUnavailable(other.to_string()),
            })
    }

    /// An engine on a GPU the caller opened or shares.
    #[cfg(feature = "gpu")]
    pub fn from_gpu(gpu: Arc<crate::gpu::Gpu>) -> Engine {
        Engine {
            backend: Backend::Gpu,
            gpu: Some(gpu),
            warnings: Vec::new(),
        }
    }

    /// An engine on a renderer's own device and queue: light volumes computed there can stay
    /// there ([`Engine::compute_on_device`]).
    #[cfg(feature = "gpu")]
    pub fn from_device(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: wgpu::AdapterInfo,
    ) -> Engine {
        Engine::from_gpu(Arc::new(crate::gpu::Gpu::from_device(device, queue, info)))
    }

    /// `Cpu` or `Gpu`.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// What opening the engine had to say (`auto` without a GPU).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The GPU, for GPU engines.
    #[cfg(feature = "gpu")]
    pub fn gpu(&self) -> Option<&crate::gpu::Gpu> {
        self.gpu.as_deref()
    }

    /// The adapter's description, for GPU engines.
    pub fn adapter(&self) -> Option<String> {
        #[cfg(feature = "gpu")]
        return self.gpu.as_ref().map(|g| g.adapter_description());
        #[cfg(not(feature = "gpu"))]
        None
    }

    /// Everything [`Engine::run`] would refuse about its inputs (parameters, direction count,
    /// non-finite samples), checked without a device: a caller can refuse bad input before
    /// opening one.
    pub fn check(volume: &Volume, params: &Params) -> Result<()> {
        Engine::check_inputs(volume, params)?;
        check_memory(memory_needed(volume, params), available_memory())
    }

    /// [`Engine::check`] without the memory check (a bricked run checks its bricks').
    pub fn check_inputs(volume: &Volume, params: &Params) -> Result<()> {
        Engine::check_params(params, volume.spacing())?;
        volume.check_finite()
    }

    /// What [`Engine::check_inputs`] checks of the parameters alone, on a grid of `spacing`:
    /// the direction count and the radius.
    pub fn check_params(params: &Params, spacing: [f64; 3]) -> Result<()> {
        DirectionSet::icosphere(params.directions)?;
        params.resolve(spacing).map(drop)
    }

    /// The light volume of `volume` (`params.backend` is not consulted: the engine is the
    /// backend).
    pub fn compute(&self, volume: &Volume, params: &Params) -> Result<LightVolume> {
        self.run(volume, params, RunOptions::default(), &mut |_, _| {})
            .map(|(light, _)| light)
    }

    /// As [`Engine::compute`], with `options`, calling `progress(done, total)` as sweeps finish,
    /// and returning run statistics.
    pub fn run(
        &self,
        volume: &Volume,
        params: &Params,
        options: RunOptions,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<(LightVolume, RunStats)> {
        let (values, stats) = self.run_values(volume, params, options, None, progress)?;
        let light = LightVolume {
            dims: volume.dims(),
            geometry: volume.geometry.clone(),
            values,
        };
        Ok((light, stats))
    }

    /// The light of a brick's core: `volume` is the brick grown by its halo
    /// ([`crate::brick::halo`]), `placement` says where it sits in the whole grid. The values
    /// (x fastest over the core) are exactly those of the whole run there (to f32 rounding on
    /// the GPU, as for a whole run). `stats.dims` is the grown brick's.
    pub fn run_brick(
        &self,
        volume: &Volume,
        placement: &crate::grid::Placement,
        params: &Params,
        options: RunOptions,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<(Vec<f32>, RunStats)> {
        placement.validate(volume.dims())?;
        let (values, stats) =
            self.run_values(volume, params, options, Some(placement), progress)?;
        let core = crate::grid::copy_box(&values, volume.dims(), placement.core);
        Ok((core, stats))
    }

    /// The two sums of every voxel (Σ L·c, Σ L_max·c; x fastest) over the directions of
    /// `options` (or the icosphere of `params.directions`), before the ratio: a direction shard.
    /// Sums of shards that split one direction set add up to the whole run's (f64 summation
    /// order aside: within 1e-12 relative on the CPU); [`crate::cpu::finalize::ratio`] then
    /// gives Ẽ. Voxels left out by `params.needed` hold (0, 0).
    pub fn run_sums(
        &self,
        volume: &Volume,
        params: &Params,
        options: RunOptions,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<(Vec<[f64; 2]>, RunStats)> {
        self.sums_placed(volume, params, options, None, progress)
    }

    /// As [`Engine::run_sums`] for the core of a brick (see [`Engine::run_brick`]): the core's
    /// sums, x fastest, equal to the whole run's there.
    pub fn run_brick_sums(
        &self,
        volume: &Volume,
        placement: &crate::grid::Placement,
        params: &Params,
        options: RunOptions,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<(Vec<[f64; 2]>, RunStats)> {
        placement.validate(volume.dims())?;
        let (sums, stats) = self.sums_placed(volume, params, options, Some(placement), progress)?;
        let core = crate::grid::copy_box(&sums, volume.dims(), placement.core);
        Ok((core, stats))
    }

    /// The sums of every voxel of `volume`, placed as a brick or not.
    fn sums_placed(
        &self,
        volume: &Volume,
        params: &Params,
        options: RunOptions,
        placement: Option<&crate::grid::Placement>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<(Vec<[f64; 2]>, RunStats)> {
        let Started {
            directions,
            prepared,
            start,
            mut stats,
        } = self.start(volume, params, &options, placement)?;
        let (field, resolved, directions) = (&prepared.field, &prepared.resolved, &*directions);
        let sums = match self.gpu_handle() {
            #[cfg(feature = "gpu")]
            Some(gpu) => {
                let gpu_options = gpu_options(gpu, &options);
                crate::gpu::compute_sums(
                    gpu,
                    field,
                    directions,
                    resolved,
                    gpu_options,
                    options.cancel,
                    progress,
                )?
            }
            _ => crate::cpu::sums_of(field, directions, resolved, options.cancel, progress)?,
        };
        stats.seconds = start.elapsed().as_secs_f64();
        Ok((sums, stats))
    }

    /// Ẽ of every voxel of `volume` (1 where not computed).
    fn run_values(
        &self,
        volume: &Volume,
        params: &Params,
        options: RunOptions,
        placement: Option<&crate::grid::Placement>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<(Vec<f32>, RunStats)> {
        let Started {
            directions,
            prepared,
            start,
            mut stats,
        } = self.start(volume, params, &options, placement)?;
        let (field, resolved, directions) = (&prepared.field, &prepared.resolved, &*directions);
        let values = match self.gpu_handle() {
            #[cfg(feature = "gpu")]
            Some(gpu) => {
                let gpu_options = gpu_options(gpu, &options);
                let light = crate::gpu::compute_light(
                    gpu,
                    field,
                    directions,
                    resolved,
                    gpu_options,
                    options.cancel,
                    progress,
                )?;
                stats.gpu = Some(GpuStats {
                    adapter: gpu.adapter_description(),
                    overflowed_lines: light.overflowed_walks,
                    ring_depth: light.ring_depth,
                });
                crate::gpu::read_light(gpu, &light)?
            }
            _ => crate::cpu::light(field, directions, resolved, options.cancel, progress)?,
        };
        stats.seconds = start.elapsed().as_secs_f64();
        Ok((values, stats))
    }

    /// What every run does first: the direction set, the memory check, the prepared field, and
    /// the statistics so far.
    fn start<'d>(
        &self,
        volume: &Volume,
        params: &Params,
        options: &RunOptions<'d>,
        placement: Option<&crate::grid::Placement>,
    ) -> Result<Started<'d>> {
        let directions = match options.directions {
            Some(d) => Cow::Borrowed(d),
            None => Cow::Owned(DirectionSet::icosphere(params.directions)?),
        };
        let start = Instant::now();
        check_memory(
            memory_needed_on(volume, params, self.backend),
            available_memory(),
        )?;
        let prepared = Prepared::new(volume, params, placement)?;
        let stats = RunStats {
            backend: self.backend,
            gpu: None,
            dims: volume.dims(),
            directions: directions.len(),
            sweeps: directions.pairs().len(),
            radius: prepared.resolved.radius,
            radius_voxels: prepared.resolved.radius_voxels(),
            seconds: 0.0,
            warnings: self.warnings.clone(),
            subset: prepared.subset.clone(),
        };
        Ok(Started {
            directions,
            prepared,
            start,
            stats,
        })
    }

    #[cfg(feature = "gpu")]
    fn gpu_handle(&self) -> Option<&crate::gpu::Gpu> {
        self.gpu.as_deref()
    }

    #[cfg(not(feature = "gpu"))]
    fn gpu_handle(&self) -> Option<std::convert::Infallible> {
        None
    }

    /// The library call for renderers: computes the light volume of `volume` on this engine's
    /// GPU (which may be the renderer's own device, see [`Engine::from_device`]), honouring every
    /// parameter (the needed subset included), and leaves it there as a buffer and a 3D texture
    /// with no round trip through host memory. A CPU engine cannot: that is an error.
    #[cfg(feature = "gpu")]
    pub fn compute_on_device(
        &self,
        volume: &Volume,
        params: &Params,
        format: crate::gpu::LightFormat,
    ) -> Result<crate::gpu::DeviceLight> {
        self.run_on_device(
            volume,
            params,
            RunOptions::default(),
            format,
            &mut |_, _| {},
        )
    }

    /// As [`Engine::compute_on_device`], with `options` (a direction set, a ring depth, a
    /// cancel switch) and `progress(done, total)` as sweeps finish.
    #[cfg(feature = "gpu")]
    pub fn run_on_device(
        &self,
        volume: &Volume,
        params: &Params,
        options: RunOptions,
        format: crate::gpu::LightFormat,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<crate::gpu::DeviceLight> {
        let gpu = self.gpu().ok_or_else(|| {
            Error::BackendUnavailable(
                "a light texture needs a GPU engine, and this engine runs on the CPU".into(),
            )
        })?;
        let directions = match options.directions {
            Some(d) => Cow::Borrowed(d),
            None => Cow::Owned(DirectionSet::icosphere(params.directions)?),
        };
        let prepared = Prepared::new(volume, params, None)?;
        let light = crate::gpu::compute_light(
            gpu,
            &prepared.field,
            &directions,
            &prepared.resolved,
            gpu_options(gpu, &options),
            options.cancel,
            progress,
        )?;
        let texture = crate::gpu::light_texture(gpu, &light, format)?;
        Ok(crate::gpu::DeviceLight { light, texture })
    }

    /// Renders one image of `scene` on this engine's backend (the GPU kernel or its CPU mirror).
    pub fn render(&self, scene: &Scene, options: &RenderOptions) -> Result<Image> {
        let frame = Frame::new(scene, options)?;
        match self.gpu_handle() {
            #[cfg(feature = "gpu")]
            Some(gpu) => crate::gpu::render::render(gpu, scene, &frame),
            _ => Ok(crate::cpu::render::render(scene, &frame)),
        }
    }
}

/// Bytes of host memory a run over `volume` needs at its peak, besides the volume itself: ranks
/// (1, 2 or 4 bytes), normals (12), the two f64 sums (16), Ẽ (4), the needed flags of a subset
/// run (1), one more copy of the samples while ranks are made, and 64 MiB for everything else;
/// on the CPU also the y-first copy of ranks and normals that sweeps along x walk
/// ([`crate::cpu::sums::YFirst`]). `params.backend` says which: `auto` counts the CPU's.
pub fn memory_needed(volume: &Volume, params: &Params) -> u64 {
    memory_needed_on(volume, params, params.backend)
}

/// As [`memory_needed`], for a run on `backend`.
pub fn memory_needed_on(volume: &Volume, params: &Params, backend: Backend) -> u64 {
    memory_needed_for(
        volume.len() as u64,
        volume.samples().scalar_type(),
        params,
        backend,
    )
}

/// As [`memory_needed_on`], for a run over `voxels` voxels of samples of type `ty` (a brick's
/// run, say).
pub fn memory_needed_for(
    voxels: u64,
    ty: crate::volume::ScalarType,
    params: &Params,
    backend: Backend,
) -> u64 {
    let sample = ty.size() as u64;
    let rank = sample.min(4);
    let subset = matches!(params.needed, Needed::Values(_)) as u64;
    let y_first = if backend == Backend::Gpu {
        0
    } else {
        rank + 12
    };
    voxels * (sample + rank + 12 + 16 + 4 + subset + y_first) + fixed_memory(backend)
}

/// What a run holds whatever its size, beyond the process as started. On the CPU a few MiB (the
/// thread pool's stacks and scratch; measured: a 32³ run peaks at 8.5 MB resident, the process
/// idle at 5 MB). On a GPU the driver's own: lavapipe's 32³ run peaks at 118 MB resident (a
/// hardware driver's host side is not measured here). `Auto` probes the GPU drivers, which loads
/// them (a 32³ `auto` run on the CPU peaks at 81 MB): it is counted as the GPU.
pub fn fixed_memory(backend: Backend) -> u64 {
    match backend {
        Backend::Gpu | Backend::Auto => 128 << 20,
        _ => 8 << 20,
    }
}

pub use crate::host::{address_space_headroom, available_memory, cgroup_headroom};

/// Refuses a run that needs more than is available (nothing is refused when that is unknown).
pub fn check_memory(needed: u64, available: Option<u64>) -> Result<()> {
    match available {
        Some(available) if needed > available => Err(Error::OutOfMemory { needed, available }),
        _ => Ok(()),
    }
}

/// A run under way ([`Engine::start`]).
struct Started<'d> {
    directions: Cow<'d, DirectionSet>,
    prepared: Prepared,
    start: Instant,
    stats: RunStats,
}

/// A volume made ready for the sweeps of any backend: parameters resolved, ranks and normals,
/// the needed subset applied.
struct Prepared {
    field: Field,
    resolved: Resolved,
    subset: Option<SubsetStats>,
}

impl Prepared {
    fn new(
        volume: &Volume,
        params: &Params,
        placement: Option<&crate::grid::Placement>,
    ) -> Result<Prepared> {
        let resolved = params.resolve(volume.spacing())?;
        let mut field = Field::new(volume)?;
        let subset = match &params.needed {
            Needed::All => None,
            Needed::Values(ranges) => {
                let subset = Subset::new(volume, ranges);
                let stats = SubsetStats {
                    computed: subset.computed,
                    skipped: volume.len() - subset.computed,
                    bounds: subset.bounds,
                    box_voxels: subset.box_voxels(),
                    lowest: subset.lowest,
                };
                field.restrict(subset)?;
                Some(stats)
            }
        };
        if let Some(&placement) = placement {
            field.place(placement)?;
        }
        Ok(Prepared {
            field,
            resolved,
            subset,
        })
    }
}

/// Computes the light volume of `volume` with the icosphere of `params.directions`, on the
/// process's shared engine for `params.backend`.
pub fn compute(volume: &Volume, params: &Params) -> Result<LightVolume> {
    compute_with_progress(volume, params, &mut |_, _| {}).map(|(light, _)| light)
}

/// As [`compute`], calling `progress(done, total)` as sweeps finish, and returning run statistics.
pub fn compute_with_progress(
    volume: &Volume,
    params: &Params,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(LightVolume, RunStats)> {
    Engine::shared(params.backend)?.run(volume, params, RunOptions::default(), progress)
}

/// As [`compute_with_progress`] with any symmetric direction set (`params.directions` is ignored).
pub fn compute_with_directions(
    volume: &Volume,
    directions: &DirectionSet,
    params: &Params,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(LightVolume, RunStats)> {
    let options = RunOptions {
        directions: Some(directions),
        ..Default::default()
    };
    Engine::shared(params.backend)?.run(volume, params, options, progress)
}
