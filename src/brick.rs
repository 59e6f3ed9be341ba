//! Computing part of a volume exactly as the whole run does there: bricks with halos.
//!
//! A voxel is blocked only by voxels within r of it, and its normal needs only its neighbours,
//! so a brick grown by a halo of ⌈r / s_axis⌉ voxels per axis (at least 1), clipped to the grid,
//! holds everything its voxels' light depends on. Three things make the brick's run the whole
//! run there, bit for bit:
//! - **its lines are the whole grid's** ([`crate::lines::LineSet::rebase`]): keyed by global
//!   coordinates, so each voxel has the same line neighbours, and L_max = min(r, d_e) measures
//!   to where a line leaves the *whole* grid ([`Placement::whole`]);
//! - **ranks are only an order**, and the order of values inside a brick is the order in the
//!   volume: the brick's own ranks give the same blockers;
//! - **only the core is computed**: halo voxels block but get no light of their own (their
//!   normals, cut at the brick's edge, are never used).

use crate::engine::{memory_needed_for, Engine, RunOptions};
use crate::error::{Error, Result};
pub use crate::grid::{
    copy_box, paste_box, shifted, sub_volume, Bounds, Brick, BrickPlan, Placement,
};
pub use crate::host::human;
use crate::io::layout::RawLayout;
use crate::params::{Backend, Params};
use crate::volume::{Geometry, LightVolume, ScalarType, Volume, MAX_VOXELS};

/// The halo a brick needs on each axis for `params` on a grid of `spacing`: ⌈r / s_axis⌉ voxels,
/// at least 1 (for the normals). A blocker R steps along a line is at most ⌈R·|m_b|⌉ ≤
/// ⌈r / s_b⌉ voxels away along each other axis b (R·λ ≤ r), and R ≤ r / s_a along the line's own.
pub fn halo(params: &Params, spacing: [f64; 3]) -> Result<[usize; 3]> {
    let resolved = params.resolve(spacing)?;
    Ok(spacing.map(|s| {
        let steps = (resolved.radius / s).ceil();
        // A radius of more voxels than any grid has: the halo is the whole grid, which
        // `Brick::plan` clips to.
        (if steps < (1u64 << 40) as f64 {
            steps as usize
        } else {
            1 << 40
        })
        .max(1)
    }))
}

/// Where a bricked run reads its bricks: a volume in memory, or a file read a box at a time
/// ([`RawLayout`]).
pub trait BrickSource {
    /// The whole grid's size.
    fn dims(&self) -> [usize; 3];
    fn geometry(&self) -> &Geometry;
    /// The type of the samples a box is read as.
    fn sample_type(&self) -> ScalarType;
    /// The voxels inside `bounds` as a volume of their own ([`sub_volume`]).
    fn read_box(&self, bounds: Bounds) -> Result<Volume>;
    /// Bytes the source holds throughout a run (a volume in memory: its samples; a file: none).
    fn held_bytes(&self) -> u64;
}

impl BrickSource for Volume {
    fn dims(&self) -> [usize; 3] {
        Volume::dims(self)
    }
    fn geometry(&self) -> &Geometry {
        &self.geometry
    }
    fn sample_type(&self) -> ScalarType {
        self.samples().scalar_type()
    }
    fn read_box(&self, bounds: Bounds) -> Result<Volume> {
        sub_volume(self, bounds)
    }
    fn held_bytes(&self) -> u64 {
        (self.len() * self.samples().scalar_type().size()) as u64
    }
}

impl BrickSource for RawLayout {
    fn dims(&self) -> [usize; 3] {
        self.dims
    }
    fn geometry(&self) -> &Geometry {
        &self.geometry
    }
    fn sample_type(&self) -> ScalarType {
        RawLayout::sample_type(self)
    }
    fn read_box(&self, bounds: Bounds) -> Result<Volume> {
        RawLayout::read_box(self, bounds)
    }
    fn held_bytes(&self) -> u64 {
        0
    }
}

/// The light volume of `volume` computed brick by brick on `engine`: bricks of at most `size`
/// voxels per axis, each grown by its [`halo`], so that at most one grown brick's working state
/// is held at a time besides the input and the output. Equal to the whole run at every voxel.
/// `progress(done, total)` counts sweeps over all bricks.
pub fn compute_bricked(
    engine: &Engine,
    volume: &Volume,
    params: &Params,
    options: RunOptions,
    size: [usize; 3],
    progress: &mut dyn FnMut(usize, usize),
) -> Result<LightVolume> {
    let whole = volume.dims();
    let mut values = vec![1f32; volume.len()];
    compute_bricks(
        engine,
        volume,
        params,
        options,
        size,
        progress,
        &mut |core, bounds| {
            paste_box(core, &mut values, whole, bounds);
            Ok(())
        },
    )?;
    Ok(LightVolume {
        dims: whole,
        geometry: volume.geometry.clone(),
        values,
    })
}

/// The light of every voxel of `source`, brick by brick, as [`compute_bricked`]: each brick's
/// core values (x fastest) go to `sink` with the core's bounds in the whole grid, so only one
/// grown brick is ever held (with a [`RawLayout`] source and a [`crate::io::bricked::BrickedOutput`]
/// sink, neither the input nor the output is). Every brick's samples are checked to be finite
/// (the halos overlap, so every voxel is). Returns the number of bricks.
pub fn compute_bricks(
    engine: &Engine,
    source: &dyn BrickSource,
    params: &Params,
    options: RunOptions,
    size: [usize; 3],
    progress: &mut dyn FnMut(usize, usize),
    sink: &mut dyn FnMut(&[f32], Bounds) -> Result<()>,
) -> Result<usize> {
    let whole = source.dims();
    let bricks = BrickPlan::new(whole, size, halo(params, source.geometry().spacing)?)?;
    let largest = bricks.largest();
    let voxels = largest.iter().map(|&n| n as u64).product::<u64>();
    if voxels > MAX_VOXELS as u64 {
        let [x, y, z] = largest;
        return Err(Error::InvalidParameter(format!(
            "a brick grown by its halo is {x}×{y}×{z} voxels, over the limit of {MAX_VOXELS} \
             for one brick: choose smaller bricks"
        )));
    }
    crate::engine::check_memory(
        brick_memory(
            voxels,
            whole,
            source.sample_type(),
            params,
            engine.backend(),
        ),
        crate::host::available_memory(),
    )?;
    let count = bricks.len();
    for (i, brick) in bricks.iter().enumerate() {
        crate::cancel::check(options.cancel)?;
        let sub = source.read_box(brick.grown)?;
        sub.check_finite()?;
        let placement = brick.placement(whole);
        let mut inner = |done: usize, total: usize| progress(i * total + done, count * total);
        let (core, _) = engine.run_brick(&sub, &placement, params, options, &mut inner)?;
        sink(&core, brick.core)?;
    }
    Ok(count)
}

/// Peak memory of one grown brick of `voxels` samples of type `ty`: the sub-volume, the run's
/// working state ([`memory_needed_for`]) and the core's values twice (returned, and as bytes
/// on their way to a file).
fn brick_memory(
    voxels: u64,
    whole: [usize; 3],
    ty: ScalarType,
    params: &Params,
    backend: Backend,
) -> u64 {
    voxels * (ty.size() as u64 + 8)
        + memory_needed_for(voxels, ty, params, backend)
        + line_tables_memory(whole)
}

/// A bound on what a brick's line tables hold: they are the whole grid's lines cut to the
/// brick ([`crate::field::Field::lines`]), so they span the whole grid's axes however small the
/// brick: 16 bytes per step of the dominant axis and 32 per key of the other two (whose keys
/// span their extents plus the line's drift), the table and its cut copy. Negligible on a
/// cube; most of a brick's memory on a 16 × 16 × 2²⁴ grid.
fn line_tables_memory(whole: [usize; 3]) -> u64 {
    let sum: u64 = whole.iter().map(|&n| n as u64).sum();
    2 * (16 + 2 * 32) * sum
}

/// Peak host memory of a bricked run of `source` with bricks of `size` whose output is written
/// brick by brick ([`crate::io::bricked::BrickedOutput`]): what the source holds throughout plus
/// the largest grown brick's ([`brick_memory`]).
pub fn bricked_memory(
    source: &dyn BrickSource,
    params: &Params,
    backend: Backend,
    size: [usize; 3],
) -> Result<u64> {
    let halo = halo(params, source.geometry().spacing)?;
    let voxels = grown_voxels(source.dims(), size, halo);
    let ty = source.sample_type();
    Ok(source.held_bytes() + brick_memory(voxels, source.dims(), ty, params, backend))
}

/// Voxels of the largest brick of `size` on a grid of `dims` grown by `halo` (clipped to the
/// grid).
fn grown_voxels(dims: [usize; 3], size: [usize; 3], halo: [usize; 3]) -> u64 {
    (0..3)
        .map(|a| {
            size[a]
                .min(dims[a])
                .saturating_add(halo[a].saturating_mul(2))
                .min(dims[a]) as u64
        })
        .product()
}

/// The brick size for a run of `source` within `limit` bytes ([`bricked_memory`]): the whole
/// grid when the whole run fits (and the grid is one [`Volume`] may hold), else the largest
/// bricks found by halving the longest brick axis until a bricked run fits. An error when even
/// one-voxel bricks would not (what is held alone may not).
pub fn brick_size_within(
    source: &dyn BrickSource,
    params: &Params,
    backend: Backend,
    limit: u64,
) -> Result<[usize; 3]> {
    let dims = source.dims();
    let voxels = dims.iter().map(|&n| n as u64).product::<u64>();
    let ty = source.sample_type();
    let whole = memory_needed_for(voxels, ty, params, backend) + voxels * ty.size() as u64;
    if voxels <= MAX_VOXELS as u64 && whole <= limit {
        return Ok(dims);
    }
    let halo = halo(params, source.geometry().spacing)?;
    let mut size = dims;
    loop {
        let grown = grown_voxels(dims, size, halo);
        let needed = source.held_bytes() + brick_memory(grown, dims, ty, params, backend);
        if needed <= limit && grown <= MAX_VOXELS as u64 {
            return Ok(size);
        }
        let longest = (0..3)
            .max_by_key(|&a| (size[a], 3 - a))
            .expect("three axes");
        if size[longest] == 1 {
            let driver = match backend {
                Backend::Cpu => String::new(),
                _ => format!(
                    ", {} of it a GPU driver's (`--backend cpu` holds {})",
                    human(crate::engine::fixed_memory(backend)),
                    human(crate::engine::fixed_memory(Backend::Cpu))
                ),
            };
            return Err(Error::InvalidParameter(format!(
                "a memory limit of {} is too small: {} is held throughout, and the smallest \
                 bricks (halo {halo:?}) need {}{driver}",
                human(limit),
                human(source.held_bytes()),
                human(needed)
            )));
        }
        size[longest] = size[longest].div_ceil(2);
    }
}
