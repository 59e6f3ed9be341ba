//! Boxes of a voxel grid: inclusive index ranges, where a sub-volume sits in a whole grid
//! ([`Placement`]), the bricks a grid is cut into ([`Brick::plan`]), and copying a box's values
//! out of a grid and back. Pure index arithmetic on the ground floor, beside [`crate::volume`]:
//! fields, readers and the brick planner ([`crate::brick`]) all speak it.

use crate::error::{Error, Result};
use crate::volume::{Geometry, Samples, Volume};

/// An inclusive voxel range per axis.
pub type Bounds = [[usize; 2]; 3];

/// The box two boxes share, if any.
pub fn overlap(a: &Bounds, b: &Bounds) -> Option<Bounds> {
    let both: Bounds = std::array::from_fn(|i| [a[i][0].max(b[i][0]), a[i][1].min(b[i][1])]);
    both.iter().all(|[lo, hi]| lo <= hi).then_some(both)
}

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

    /// Refuses a placement that does not fit a sub-volume of `dims`: the whole grid must be one
    /// a bricked run accepts ([`crate::volume::MAX_BRICKED_VOXELS`], at most
    /// [`crate::volume::MAX_AXIS`] per axis: the line tables span its axes), the sub-volume must
    /// lie inside it and the core inside the sub-volume, each range non-empty.
    pub fn validate(&self, dims: [usize; 3]) -> Result<()> {
        crate::volume::checked_voxel_count_within(self.whole, crate::volume::MAX_BRICKED_VOXELS)
            .map_err(|e| {
                Error::InvalidParameter(format!("brick placement: the whole grid: {e}"))
            })?;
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

/// One brick of a plan: its core and the core grown by the halo, both in the whole grid's
/// indices, inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Brick {
    pub core: Bounds,
    pub grown: Bounds,
}

impl Brick {
    /// Cuts a grid of `whole` into bricks of at most `size` voxels per axis (the last ones
    /// smaller), each grown by `halo` and clipped to the grid; x fastest. Every brick, in one
    /// vector: [`BrickPlan`] gives them one at a time, holding none.
    pub fn plan(whole: [usize; 3], size: [usize; 3], halo: [usize; 3]) -> Result<Vec<Brick>> {
        Ok(BrickPlan::new(whole, size, halo)?.iter().collect())
    }

    /// The brick of `core` (inclusive bounds inside a grid of `whole`, not empty) grown by
    /// `halo` and clipped to the grid: what a task that cut the grid itself (a Dask chunk)
    /// reads to compute `core`.
    pub fn around(core: Bounds, whole: [usize; 3], halo: [usize; 3]) -> Brick {
        let grown = std::array::from_fn(|a| {
            let [lo, hi] = core[a];
            [
                lo.saturating_sub(halo[a]),
                hi.saturating_add(halo[a]).min(whole[a] - 1),
            ]
        });
        Brick { core, grown }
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

/// The bricks that cut a grid, each made when it is asked for: a plan of a billion bricks
/// holds no memory ([`Brick::plan`]'s order, x fastest).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BrickPlan {
    whole: [usize; 3],
    size: [usize; 3],
    halo: [usize; 3],
    /// Bricks along each axis.
    counts: [usize; 3],
    len: usize,
}

impl BrickPlan {
    /// The plan of bricks of at most `size` on a grid of `whole`, grown by `halo`; refused
    /// where a size is 0 or the bricks cannot be counted.
    pub fn new(whole: [usize; 3], size: [usize; 3], halo: [usize; 3]) -> Result<BrickPlan> {
        if size.contains(&0) || whole.contains(&0) {
            return Err(Error::InvalidParameter(format!(
                "brick size {size:?} on a grid of {whole:?}: every size must be at least 1"
            )));
        }
        let counts: [usize; 3] = std::array::from_fn(|a| whole[a].div_ceil(size[a]));
        let len = counts
            .iter()
            .try_fold(1usize, |n, &c| n.checked_mul(c))
            .ok_or_else(|| {
                Error::InvalidParameter(format!(
                    "bricks of {size:?} cut a grid of {whole:?} into more bricks than can be counted"
                ))
            })?;
        Ok(BrickPlan {
            whole,
            size,
            halo,
            counts,
            len,
        })
    }

    /// The whole grid's size.
    pub fn whole(&self) -> [usize; 3] {
        self.whole
    }

    /// The bricks' size (the last along an axis may be smaller).
    pub fn size(&self) -> [usize; 3] {
        self.size
    }

    /// The number of bricks.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Never: a grid has a voxel, so a plan has a brick.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Brick `i` (below [`BrickPlan::len`]).
    pub fn get(&self, i: usize) -> Brick {
        assert!(i < self.len, "brick {i} of a plan of {}", self.len);
        let [cx, cy, _] = self.counts;
        let at = [i % cx, i / cx % cy, i / (cx * cy)];
        let core = std::array::from_fn(|a| {
            let lo = at[a] * self.size[a];
            [lo, (lo + self.size[a]).min(self.whole[a]) - 1]
        });
        Brick::around(core, self.whole, self.halo)
    }

    /// The bricks beside brick `i` (below [`BrickPlan::len`]): one step away along one, two or
    /// three axes (faces, edges, corners: up to 26), in plan order.
    pub fn neighbours(&self, i: usize) -> Vec<usize> {
        let [cx, cy, _] = self.counts;
        let at = [i % cx, i / cx % cy, i / (cx * cy)];
        let mut out = Vec::new();
        for dz in -1..=1isize {
            for dy in -1..=1isize {
                for dx in -1..=1isize {
                    let step = [dx, dy, dz];
                    let n: Option<Vec<usize>> = (0..3)
                        .map(|a| {
                            at[a]
                                .checked_add_signed(step[a])
                                .filter(|&c| c < self.counts[a])
                        })
                        .collect();
                    match n {
                        Some(n) if step != [0; 3] => out.push(n[0] + cx * (n[1] + cy * n[2])),
                        _ => {}
                    }
                }
            }
        }
        out
    }

    /// Every brick, in order.
    pub fn iter(&self) -> impl Iterator<Item = Brick> + '_ {
        (0..self.len).map(|i| self.get(i))
    }

    /// The size of the largest grown brick: per axis, the longest grown cut (the axes' cuts
    /// combine freely, so some brick has all three). One pass over each axis's cuts.
    pub fn largest(&self) -> [usize; 3] {
        std::array::from_fn(|a| {
            let (w, size, halo) = (self.whole[a], self.size[a], self.halo[a]);
            (0..self.counts[a])
                .map(|k| {
                    let lo = k * size;
                    let hi = (lo + size).min(w) - 1;
                    hi.saturating_add(halo).min(w - 1) + 1 - lo.saturating_sub(halo)
                })
                .max()
                .unwrap_or(0)
        })
    }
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
    fn neighbours_are_the_bricks_one_step_away_and_overlaps_are_shared_boxes() {
        // 3 × 2 × 4 bricks: a brick's neighbours are those whose brick coordinates differ by at
        // most 1 on every axis (not all 0), counted here by brute force over the plan.
        let plan = BrickPlan::new([9, 4, 16], [3, 2, 4], [1, 1, 1]).unwrap();
        let at = |i: usize| [i % 3, i / 3 % 2, i / 6];
        for i in 0..plan.len() {
            let expected: Vec<usize> = (0..plan.len())
                .filter(|&j| j != i && (0..3).all(|a| at(i)[a].abs_diff(at(j)[a]) <= 1))
                .collect();
            assert_eq!(plan.neighbours(i), expected, "brick {i}");
        }
        assert_eq!(plan.neighbours(0).len(), 7);
        assert_eq!(plan.neighbours(1 + 6).len(), 17);
        let a = [[0, 4], [2, 3], [5, 9]];
        assert_eq!(
            overlap(&a, &[[4, 8], [0, 2], [9, 9]]),
            Some([[4, 4], [2, 2], [9, 9]])
        );
        assert_eq!(overlap(&a, &[[5, 8], [0, 9], [0, 9]]), None);
    }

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
