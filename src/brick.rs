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
use crate::io::layout::RawLayout;
use crate::params::{Backend, Params};
use crate::volume::{Geometry, LightVolume, Samples, ScalarType, Volume, MAX_VOXELS};

/// An inclusive voxel range per axis.
pub type Bounds = [[usize; 2]; 3];

/// Where a sub-volume sits in the whole grid, and which of its voxels a brick computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Placement {
    /// The whole grid's index of the sub-volume's voxel (0, 0, 0).
    pub offset: [usize; 3],
    /// The whole grid's size.
    pub whole: [usize; 3],
    /// The voxels whose light is wanted: inclusive ranges in the sub-volume's own indices. The
    /// rest of the sub-volume is halo.
    pub core: Bounds,
}

impl Placement {
    /// The placement of a whole grid: no offset, every voxel computed.
    pub fn whole(dims: [usize; 3]) -> Placement {
        Placement {
            offset: [0; 3],
            whole: dims,
            core: dims.map(|n| [0, n.saturating_sub(1)]),
        }
    }

    /// Refuses a placement that does not fit a sub-volume of `dims`: the sub-volume must lie
    /// inside the whole grid and the core inside the sub-volume, each range non-empty.
    pub fn validate(&self, dims: [usize; 3]) -> Result<()> {
        for a in 0..3 {
            let [lo, hi] = self.core[a];
            let fits = self.offset[a]
                .checked_add(dims[a])
                .is_some_and(|end| end <= self.whole[a]);
            if !fits || lo > hi || hi >= dims[a] {
                return Err(Error::InvalidParameter(format!(
                    "brick placement: a sub-volume of {dims:?} at offset {:?} in a grid of {:?} \
                     with core {:?} does not fit (axis {a})",
                    self.offset, self.whole, self.core
                )));
            }
        }
        Ok(())
    }

    /// Voxels of the core.
    pub fn core_voxels(&self) -> usize {
        self.core.iter().map(|[lo, hi]| hi + 1 - lo).product()
    }

    /// Whether sub-volume voxel `q` is in the core.
    pub fn in_core(&self, q: [usize; 3]) -> bool {
        (0..3).all(|a| self.core[a][0] <= q[a] && q[a] <= self.core[a][1])
    }
}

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

/// One brick of a plan: its core and the core grown by the halo, both in the whole grid's
/// indices, inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Brick {
    pub core: Bounds,
    pub grown: Bounds,
}

impl Brick {
    /// Cuts a grid of `whole` into bricks of at most `size` voxels per axis (the last ones
    /// smaller), each grown by `halo` and clipped to the grid; x fastest.
    pub fn plan(whole: [usize; 3], size: [usize; 3], halo: [usize; 3]) -> Result<Vec<Brick>> {
        if size.contains(&0) || whole.contains(&0) {
            return Err(Error::InvalidParameter(format!(
                "brick size {size:?} on a grid of {whole:?}: every size must be at least 1"
            )));
        }
        let cuts = |a: usize| -> Vec<[usize; 2]> {
            (0..whole[a])
                .step_by(size[a])
                .map(|lo| [lo, (lo + size[a]).min(whole[a]) - 1])
                .collect()
        };
        let [xs, ys, zs] = [cuts(0), cuts(1), cuts(2)];
        let mut bricks = Vec::with_capacity(xs.len() * ys.len() * zs.len());
        for &z in &zs {
            for &y in &ys {
                for &x in &xs {
                    let core = [x, y, z];
                    let grown = std::array::from_fn(|a| {
                        let [lo, hi] = core[a];
                        [
                            lo.saturating_sub(halo[a]),
                            hi.saturating_add(halo[a]).min(whole[a] - 1),
                        ]
                    });
                    bricks.push(Brick { core, grown });
                }
            }
        }
        Ok(bricks)
    }

    /// The sub-volume's size.
    pub fn dims(&self) -> [usize; 3] {
        self.grown.map(|[lo, hi]| hi + 1 - lo)
    }

    /// Where the grown brick sits in a grid of `whole`, and its core in its own indices.
    pub fn placement(&self, whole: [usize; 3]) -> Placement {
        Placement {
            offset: self.grown.map(|[lo, _]| lo),
            whole,
            core: std::array::from_fn(|a| {
                let lo = self.grown[a][0];
                [self.core[a][0] - lo, self.core[a][1] - lo]
            }),
        }
    }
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
    let bricks = Brick::plan(whole, size, halo(params, source.geometry().spacing)?)?;
    let largest = bricks
        .iter()
        .map(|b| b.dims())
        .max_by_key(|d| d.iter().map(|&n| n as u64).product::<u64>())
        .unwrap_or([0; 3]);
    let voxels = largest.iter().map(|&n| n as u64).product::<u64>();
    if voxels > MAX_VOXELS as u64 {
        let [x, y, z] = largest;
        return Err(Error::InvalidParameter(format!(
            "a brick grown by its halo is {x}×{y}×{z} voxels, over the limit of {MAX_VOXELS} \
             for one brick: choose smaller bricks"
        )));
    }
    crate::engine::check_memory(
        brick_memory(voxels, source.sample_type(), params, engine.backend()),
        crate::engine::available_memory(),
    )?;
    let count = bricks.len();
    for (i, brick) in bricks.iter().enumerate() {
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
fn brick_memory(voxels: u64, ty: ScalarType, params: &Params, backend: Backend) -> u64 {
    voxels * (ty.size() as u64 + 8) + memory_needed_for(voxels, ty, params, backend)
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
    Ok(source.held_bytes() + brick_memory(voxels, source.sample_type(), params, backend))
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
        let needed = source.held_bytes() + brick_memory(grown, ty, params, backend);
        if needed <= limit && grown <= MAX_VOXELS as u64 {
            return Ok(size);
        }
        let longest = (0..3)
            .max_by_key(|&a| (size[a], 3 - a))
            .expect("three axes");
        if size[longest] == 1 {
            return Err(Error::InvalidParameter(format!(
                "a memory limit of {} is too small: {} is held throughout, and the smallest \
                 bricks (halo {halo:?}) need {}",
                human(limit),
                human(source.held_bytes()),
                human(needed)
            )));
        }
        size[longest] = size[longest].div_ceil(2);
    }
}

/// Bytes as a short figure with a binary unit.
pub fn human(bytes: u64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < units.len() {
        value /= 1024.0;
        unit += 1;
    }
    format!("{value:.1} {}", units[unit])
}

/// The voxels of `volume` inside `bounds` (inclusive, in its indices) as a volume of their own,
/// with the same spacing and axes and its origin moved to the box's first voxel.
pub fn sub_volume(volume: &Volume, bounds: Bounds) -> Result<Volume> {
    let dims = volume.dims();
    if (0..3).any(|a| bounds[a][0] > bounds[a][1] || bounds[a][1] >= dims[a]) {
        return Err(Error::InvalidParameter(format!(
            "box {bounds:?} is not inside a grid of {dims:?}"
        )));
    }
    let samples = match volume.samples() {
        Samples::U8(v) => Samples::U8(copy_box(v, dims, bounds)),
        Samples::I8(v) => Samples::I8(copy_box(v, dims, bounds)),
        Samples::U16(v) => Samples::U16(copy_box(v, dims, bounds)),
        Samples::I16(v) => Samples::I16(copy_box(v, dims, bounds)),
        Samples::U32(v) => Samples::U32(copy_box(v, dims, bounds)),
        Samples::I32(v) => Samples::I32(copy_box(v, dims, bounds)),
        Samples::F32(v) => Samples::F32(copy_box(v, dims, bounds)),
        Samples::F64(v) => Samples::F64(copy_box(v, dims, bounds)),
    };
    let geometry = shifted(&volume.geometry, bounds.map(|[lo, _]| lo));
    Volume::new(bounds.map(|[lo, hi]| hi + 1 - lo), samples, geometry)
}

/// `geometry` with its origin moved to voxel `first` of its grid: the geometry of a box that
/// starts there.
pub fn shifted(geometry: &Geometry, first: [usize; 3]) -> Geometry {
    let mut out = geometry.clone();
    for (a, &lo) in first.iter().enumerate() {
        let shift = lo as f64 * out.spacing[a];
        for c in 0..3 {
            out.origin[c] += shift * out.axes[a][c];
        }
    }
    out
}

/// The values of `values` (a grid of `dims`, x fastest) inside `bounds`, x fastest.
pub fn copy_box<T: Copy>(values: &[T], dims: [usize; 3], bounds: Bounds) -> Vec<T> {
    let [[x0, x1], [y0, y1], [z0, z1]] = bounds;
    let mut out = Vec::with_capacity((x1 + 1 - x0) * (y1 + 1 - y0) * (z1 + 1 - z0));
    for z in z0..=z1 {
        for y in y0..=y1 {
            let row = (z * dims[1] + y) * dims[0];
            out.extend_from_slice(&values[row + x0..=row + x1]);
        }
    }
    out
}

/// Writes `values` (a box of the size of `bounds`, x fastest) into `into` (a grid of `dims`)
/// at `bounds`.
pub fn paste_box<T: Copy>(values: &[T], into: &mut [T], dims: [usize; 3], bounds: Bounds) {
    let [[x0, x1], [y0, y1], [z0, z1]] = bounds;
    let width = x1 + 1 - x0;
    let mut rows = values.chunks_exact(width);
    for z in z0..=z1 {
        for y in y0..=y1 {
            let row = (z * dims[1] + y) * dims[0];
            into[row + x0..=row + x1].copy_from_slice(rows.next().expect("a row per box row"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plan_covers_every_voxel_once_and_grows_within_the_grid() {
        let whole = [10, 7, 5];
        let bricks = Brick::plan(whole, [4, 3, 5], [2, 1, 9]).unwrap();
        assert_eq!(bricks.len(), 3 * 3);
        let mut seen = vec![0u8; 10 * 7 * 5];
        for b in &bricks {
            for z in b.core[2][0]..=b.core[2][1] {
                for y in b.core[1][0]..=b.core[1][1] {
                    for x in b.core[0][0]..=b.core[0][1] {
                        seen[x + 10 * (y + 7 * z)] += 1;
                    }
                }
            }
            let p = b.placement(whole);
            p.validate(b.dims()).unwrap();
            for a in 0..3 {
                let [lo, hi] = b.grown[a];
                assert_eq!(lo, b.core[a][0].saturating_sub([2, 1, 9][a]));
                assert_eq!(hi, (b.core[a][1] + [2, 1, 9][a]).min(whole[a] - 1));
            }
        }
        assert!(seen.iter().all(|&c| c == 1));
    }

    #[test]
    fn boxes_copy_and_paste_back() {
        let dims = [5, 4, 3];
        let values: Vec<u32> = (0..60).collect();
        let bounds = [[1, 3], [2, 3], [0, 1]];
        let part = copy_box(&values, dims, bounds);
        assert_eq!(part, [11, 12, 13, 16, 17, 18, 31, 32, 33, 36, 37, 38]);
        let mut back = vec![0; 60];
        paste_box(&part, &mut back, dims, bounds);
        for (i, (&b, &v)) in back.iter().zip(&values).enumerate() {
            let q = [i % 5, (i / 5) % 4, i / 20];
            let inside = (0..3).all(|a| bounds[a][0] <= q[a] && q[a] <= bounds[a][1]);
            assert_eq!(b, if inside { v } else { 0 });
        }
    }

    #[test]
    fn bad_placements_are_refused() {
        let ok = Placement {
            offset: [2, 0, 0],
            whole: [8, 4, 4],
            core: [[1, 3], [0, 3], [0, 3]],
        };
        ok.validate([6, 4, 4]).unwrap();
        assert!(ok.validate([7, 4, 4]).is_err());
        let outside = Placement {
            core: [[1, 6], [0, 3], [0, 3]],
            ..ok
        };
        assert!(outside.validate([6, 4, 4]).is_err());
        assert!(Brick::plan([4, 4, 4], [0, 2, 2], [1; 3]).is_err());
    }
}
