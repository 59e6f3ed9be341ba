//! Volume in, light volume out: the sweeps over all direction pairs and the final ratio (Eq. 1).

use std::time::Instant;

use glam::DVec3;

use crate::cpu::sweep::{sweep, Accum, SweepConsts};
use crate::directions::DirectionSet;
use crate::error::Result;
use crate::field::{Field, Ranks};
use crate::heuristic::StepTest;
use crate::params::{Backend, Occlusion, Params};
use crate::subset::{Needed, Subset};
use crate::volume::{Geometry, Samples, Volume};

/// Ẽ per voxel, in [0, 1], on the input's grid.
#[derive(Debug, Clone, PartialEq)]
pub struct LightVolume {
    pub dims: [usize; 3],
    pub geometry: Geometry,
    pub values: Vec<f32>,
}

impl LightVolume {
    /// The light volume as a float32 [`Volume`] with its input's geometry, ready for
    /// [`crate::io::write`].
    pub fn into_volume(self) -> Result<Volume> {
        Volume::new(self.dims, Samples::F32(self.values), self.geometry)
    }
}

/// What a run did and how long it took.
#[derive(Debug, Clone, PartialEq)]
pub struct RunStats {
    pub backend: &'static str,
    /// The GPU adapter, for GPU runs.
    pub adapter: Option<String>,
    pub dims: [usize; 3],
    pub directions: usize,
    pub sweeps: usize,
    /// r in physical units.
    pub radius: f64,
    /// r in voxel widths.
    pub radius_voxels: f64,
    /// Wall time of the computation (normals, ranks, sweeps, ratio), excluding file I/O.
    pub seconds: f64,
    /// GPU runs: line walks whose on-chip ring overflowed and were redone from global memory.
    pub overflowed_lines: Option<u64>,
    /// GPU runs: depth of the on-chip ring.
    pub ring_depth: Option<u32>,
    /// What a user should hear about (e.g. `auto` falling back to the CPU after a GPU failure).
    pub warnings: Vec<String>,
    /// Runs limited to needed voxels ([`Needed::Values`]): what was computed.
    pub subset: Option<SubsetStats>,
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

/// Computes the light volume of `volume` with the icosphere of `params.directions`.
pub fn compute(volume: &Volume, params: &Params) -> Result<LightVolume> {
    compute_with_progress(volume, params, &mut |_, _| {}).map(|(light, _)| light)
}

/// As [`compute`], calling `progress(done, total)` after each sweep, and returning run statistics.
pub fn compute_with_progress(
    volume: &Volume,
    params: &Params,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(LightVolume, RunStats)> {
    let directions = DirectionSet::icosphere(params.directions)?;
    compute_with_directions(volume, &directions, params, progress)
}

/// As [`compute_with_progress`] with any symmetric direction set (`params.directions` is ignored).
pub fn compute_with_directions(
    volume: &Volume,
    directions: &DirectionSet,
    params: &Params,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(LightVolume, RunStats)> {
    compute_with_ring(volume, directions, params, None, progress)
}

/// As [`compute_with_directions`], forcing the GPU's on-chip ring to `ring_depth` entries (walks
/// that need more are redone exactly from global memory): a speed option, never an accuracy one.
/// None sizes the ring from r; the CPU ignores it.
pub fn compute_with_ring(
    volume: &Volume,
    directions: &DirectionSet,
    params: &Params,
    ring_depth: Option<u32>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(LightVolume, RunStats)> {
    let w = volume
        .spacing()
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let radius = params.validate(w)?;
    #[cfg(not(feature = "gpu"))]
    let _ = ring_depth; // only the GPU has a ring
    let start = Instant::now();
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
            field.restrict(subset);
            Some(stats)
        }
    };
    let mut stats = RunStats {
        backend: "cpu",
        adapter: None,
        dims: volume.dims(),
        directions: directions.len(),
        sweeps: directions.pairs().len(),
        radius,
        radius_voxels: radius / w,
        seconds: 0.0,
        overflowed_lines: None,
        ring_depth: None,
        warnings: Vec::new(),
        subset,
    };
    let values = match open_gpu(params.backend)? {
        #[cfg(feature = "gpu")]
        Some(gpu) => {
            let run = crate::gpu::compute_values(
                gpu,
                &field,
                directions,
                params,
                radius,
                crate::gpu::GpuOptions {
                    ring_depth,
                    ..Default::default()
                },
            );
            match run {
                Ok((values, light)) => {
                    progress(directions.pairs().len(), directions.pairs().len());
                    stats.backend = "gpu";
                    stats.adapter = Some(gpu.adapter_description());
                    stats.overflowed_lines = Some(light.overflowed_walks);
                    stats.ring_depth = Some(light.ring_depth);
                    values
                }
                Err(e) if params.backend == Backend::Auto => {
                    stats
                        .warnings
                        .push(format!("{e}; computing on the CPU instead"));
                    accumulate(&field, directions, params, radius, progress)
                }
                Err(e) => return Err(e),
            }
        }
        _ => accumulate(&field, directions, params, radius, progress),
    };
    stats.seconds = start.elapsed().as_secs_f64();
    Ok((
        LightVolume {
            dims: volume.dims(),
            geometry: volume.geometry.clone(),
            values,
        },
        stats,
    ))
}

#[cfg(feature = "gpu")]
type OpenGpu = Option<&'static crate::gpu::Gpu>;
#[cfg(not(feature = "gpu"))]
type OpenGpu = Option<std::convert::Infallible>;

/// The GPU for a backend choice: `Gpu` needs an adapter (lavapipe counts); `Auto` takes a
/// hardware GPU when there is one (on a software rasteriser the CPU path is faster). Opening an
/// adapter costs tens of milliseconds, so each kind is opened once per process and shared.
pub(crate) fn open_gpu(backend: Backend) -> Result<OpenGpu> {
    #[cfg(feature = "gpu")]
    {
        use std::sync::OnceLock;
        static ANY: OnceLock<std::result::Result<crate::gpu::Gpu, String>> = OnceLock::new();
        static HARDWARE: OnceLock<Option<crate::gpu::Gpu>> = OnceLock::new();
        match backend {
            Backend::Cpu => Ok(None),
            Backend::Gpu => ANY
                .get_or_init(|| crate::gpu::Gpu::new(false).map_err(|e| e.to_string()))
                .as_ref()
                .map(Some)
                .map_err(|e| crate::error::Error::BackendUnavailable(e.clone())),
            Backend::Auto => Ok(HARDWARE
                .get_or_init(|| crate::gpu::Gpu::new(true).ok())
                .as_ref()),
        }
    }
    #[cfg(not(feature = "gpu"))]
    match backend {
        Backend::Cpu | Backend::Auto => Ok(None),
        Backend::Gpu => Err(crate::error::Error::BackendUnavailable(
            "this build has no GPU backend (built without the `gpu` feature)".into(),
        )),
    }
}

/// All sweeps on the CPU, then Ẽ = Σ L·c / Σ L_max·c (1 where the denominator is 0).
pub fn accumulate(
    field: &Field,
    directions: &DirectionSet,
    params: &Params,
    radius: f64,
    progress: &mut dyn FnMut(usize, usize),
) -> Vec<f32> {
    let sweeper = Sweeper::new(field, params, radius);
    let mut accum = vec![[0.0f64; 2]; field.len()];
    let total = directions.pairs().len();
    for (i, &w) in directions.pairs().iter().enumerate() {
        sweeper.sweep(w, &mut accum);
        progress(i + 1, total);
    }
    accum.iter().map(|&a| ratio(a)).collect()
}

/// Runs single sweeps on the CPU (one direction pair each) over a prepared field.
pub struct Sweeper<'a> {
    field: &'a Field,
    occlusion: Occlusion,
    radius: f64,
    step_test: Option<StepTest>,
}

impl<'a> Sweeper<'a> {
    pub fn new(field: &'a Field, params: &Params, radius: f64) -> Self {
        Sweeper {
            field,
            occlusion: params.occlusion,
            radius,
            step_test: params
                .step_heuristic
                .map(|h| StepTest::new(h, field.spacing, field.voxel_width)),
        }
    }

    /// Adds the sweep of the pair ±w into `accum` (Σ L·c, Σ L_max·c per voxel).
    pub fn sweep(&self, w: DVec3, accum: &mut [Accum]) {
        let field = self.field;
        let lines = field.lines(w);
        let mut consts =
            SweepConsts::new(&lines, self.occlusion, self.radius, self.step_test.as_ref());
        consts.floor = field.floor;
        match &field.ranks {
            Ranks::U8(r) => sweep(&consts, r, field, accum),
            Ranks::U16(r) => sweep(&consts, r, field, accum),
            Ranks::U32(r) => sweep(&consts, r, field, accum),
        }
    }
}

/// Ẽ from the two sums: in [0, 1], never NaN.
pub fn ratio([num, den]: Accum) -> f32 {
    if den > 0.0 {
        (num / den).clamp(0.0, 1.0) as f32
    } else {
        1.0
    }
}
