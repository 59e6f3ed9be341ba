//! Leaving out what a scene does not need (exactly).
//!
//! A view of the values in closed ranges [lo, hi] (an isosurface at V is [V, V]; a transfer
//! function is the ranges where its opacity is positive) samples Ẽ by trilinear interpolation
//! inside cells whose eight corner values span a value in a range. Those corners are the
//! *needed* voxels; no other voxel's Ẽ can reach the image.
//!
//! A voxel v blocks u only if ρ(v) ≥ ρ(u), so voxels below the lowest needed value never block a
//! needed voxel, and every voxel that can lies in the bounding box of the voxels at or above that
//! value. Sweeps walk only that box (the lines are the full grid's lines, cut to the box, and
//! L_max still measures to the grid's boundary) and accumulate only into needed voxels: each
//! needed voxel gets exactly the full run's Ẽ. Voxels not computed hold Ẽ = 1.

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::volume::Volume;

/// Which voxels a run computes Ẽ for.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Needed {
    /// Every voxel.
    #[default]
    All,
    /// The voxels a view of these closed value ranges [lo, hi] can sample.
    Values(Vec<[f64; 2]>),
}

impl Needed {
    /// What views of the value `ranges`, of isosurfaces at `isos` and through a transfer
    /// function's visible ranges need together; [`Needed::All`] when none is given.
    pub fn of_views(ranges: &[[f64; 2]], isos: &[f64], tf: &[[f64; 2]]) -> Needed {
        let all: Vec<[f64; 2]> = ranges
            .iter()
            .copied()
            .chain(isos.iter().map(|&v| [v, v]))
            .chain(tf.iter().copied())
            .collect();
        if all.is_empty() {
            Needed::All
        } else {
            Needed::Values(all)
        }
    }

    /// Refuses empty, reversed or non-finite ranges.
    pub fn validate(&self) -> Result<()> {
        if let Needed::Values(ranges) = self {
            if ranges.is_empty() {
                return Err(Error::InvalidParameter(
                    "no value ranges given for the needed voxels".into(),
                ));
            }
            for &[lo, hi] in ranges {
                if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                    return Err(Error::InvalidParameter(format!(
                        "value range {lo}..{hi} is not a finite range with lo ≤ hi"
                    )));
                }
            }
        }
        Ok(())
    }
}

/// A value range written `LO..HI` with LO ≤ HI (e.g. `300..3000`).
pub fn parse_range(s: &str) -> Result<[f64; 2]> {
    let parsed = s
        .split_once("..")
        .and_then(|(lo, hi)| Some([lo.trim().parse().ok()?, hi.trim().parse().ok()?]));
    match parsed {
        Some([lo, hi]) if lo <= hi => Ok([lo, hi]),
        _ => Err(Error::InvalidParameter(format!(
            "value range {s:?}: expected LO..HI with LO ≤ HI (e.g. 300..3000)"
        ))),
    }
}

/// The voxels one run computes, and the box its sweeps walk.
#[derive(Debug, Clone, PartialEq)]
pub struct Subset {
    /// Per voxel (x fastest): does a view of the ranges sample its Ẽ?
    pub needed: Vec<bool>,
    /// How many voxels are needed.
    pub computed: usize,
    /// The lowest needed value; None when nothing is needed.
    pub lowest: Option<f64>,
    /// Inclusive voxel ranges per axis of the voxels at or above `lowest` (lo > hi when nothing
    /// is needed): the only voxels that can be needed or block a needed one.
    pub bounds: [[usize; 2]; 3],
}

impl Subset {
    /// The needed voxels of `volume` for a view of `ranges`.
    pub fn new(volume: &Volume, ranges: &[[f64; 2]]) -> Subset {
        let [nx, ny, nz] = volume.dims();
        let values = volume.samples().to_f64();
        let spans = |lo: f64, hi: f64| ranges.iter().any(|&[a, b]| lo <= b && a <= hi);
        // Cells: the eight corners (fewer on an axis of size 1) from (i, j, k).
        let cells = [nx.max(2) - 1, ny.max(2) - 1, nz.max(2) - 1];
        let corner = |c: usize, n: usize| [c, (c + 1).min(n - 1)];
        let cell_hit: Vec<bool> = (0..cells[2])
            .into_par_iter()
            .flat_map_iter(|k| {
                let values = &values;
                (0..cells[1]).flat_map(move |j| {
                    (0..cells[0]).map(move |i| {
                        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
                        for z in corner(k, nz) {
                            for y in corner(j, ny) {
                                for x in corner(i, nx) {
                                    let v = values[x + nx * (y + ny * z)];
                                    lo = lo.min(v);
                                    hi = hi.max(v);
                                }
                            }
                        }
                        spans(lo, hi)
                    })
                })
            })
            .collect();
        // A voxel is needed when any cell it is a corner of is.
        let adjacent = |c: usize, cells: usize| [c.saturating_sub(1), c.min(cells - 1)];
        let needed: Vec<bool> = (0..nz)
            .into_par_iter()
            .flat_map_iter(|k| {
                let cell_hit = &cell_hit;
                (0..ny).flat_map(move |j| {
                    (0..nx).map(move |i| {
                        adjacent(k, cells[2]).iter().any(|&ck| {
                            adjacent(j, cells[1]).iter().any(|&cj| {
                                adjacent(i, cells[0])
                                    .iter()
                                    .any(|&ci| cell_hit[ci + cells[0] * (cj + cells[1] * ck)])
                            })
                        })
                    })
                })
            })
            .collect();
        let computed = needed.iter().filter(|&&n| n).count();
        let lowest = values
            .iter()
            .zip(&needed)
            .filter(|(_, &n)| n)
            .map(|(&v, _)| v)
            .reduce(f64::min);
        let mut bounds = [[usize::MAX, 0]; 3];
        if let Some(lowest) = lowest {
            for (idx, &v) in values.iter().enumerate() {
                if v >= lowest {
                    let q = [idx % nx, (idx / nx) % ny, idx / (nx * ny)];
                    for a in 0..3 {
                        bounds[a][0] = bounds[a][0].min(q[a]);
                        bounds[a][1] = bounds[a][1].max(q[a]);
                    }
                }
            }
        } else {
            bounds = [[1, 0]; 3];
        }
        Subset {
            needed,
            computed,
            lowest,
            bounds,
        }
    }

    /// Voxels of the crop box.
    pub fn box_voxels(&self) -> usize {
        self.bounds
            .iter()
            .map(|[lo, hi]| (hi + 1).saturating_sub(*lo))
            .product()
    }
}
