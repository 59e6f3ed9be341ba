//! What every backend reads per voxel: an order-preserving rank of ρ (only the order of values
//! matters to blocking, §3.3) and the unit normal N = −∇ρ/|∇ρ| (SPEC "Normals").

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::volume::{each_samples, Samples, Volume};

/// Ranks of the samples: a ≤ b in ρ exactly when rank(a) ≤ rank(b).
#[derive(Debug, Clone, PartialEq)]
pub enum Ranks {
    U8(Vec<u8>),
    U16(Vec<u16>),
    U32(Vec<u32>),
}

impl Ranks {
    /// The rank of voxel `i`.
    pub fn get(&self, i: usize) -> u32 {
        match self {
            Ranks::U8(r) => r[i].into(),
            Ranks::U16(r) => r[i].into(),
            Ranks::U32(r) => r[i],
        }
    }
}

/// The per-voxel inputs of a sweep.
#[derive(Debug, Clone)]
pub struct Field {
    pub dims: [usize; 3],
    pub spacing: [f64; 3],
    /// Voxel width w = min(spacing).
    pub voxel_width: f64,
    pub ranks: Ranks,
    /// Unit normals; (0, 0, 0) marks a flat voxel (zero gradient), which has none, and
    /// [`SKIP_NORMAL`] a voxel whose light is not needed (see [`Field::restrict`]).
    pub normals: Vec<[f32; 3]>,
    /// The box (inclusive voxel ranges per axis) that sweeps walk; None walks the whole grid.
    pub crop: Option<[[usize; 2]; 3]>,
    /// Voxels ranked below this can neither be needed nor block a needed voxel: sweeps skip
    /// them (0 outside [`Field::restrict`]).
    pub floor: u32,
    /// Per voxel, whether its light is computed (None: every voxel's); a byte per voxel is
    /// cheaper for the CPU sweep to read than the normal it would otherwise test.
    pub needed: Option<Vec<bool>>,
    /// A brick's place in the whole grid ([`Field::place`]); None: this grid is the whole one.
    pub placement: Option<crate::grid::Placement>,
}

/// The normal that marks a voxel whose light is not needed: no sweep accumulates into it, so it
/// keeps Ẽ = 1. Unit normals never have a component of 2.
pub const SKIP_NORMAL: [f32; 3] = [2.0, 0.0, 0.0];

/// The test for [`SKIP_NORMAL`] in the GPU kernel: an x component above this (midway between a
/// unit normal's largest, 1, and SKIP_NORMAL's 2, so no rounding can cross it).
pub const SKIP_NORMAL_ABOVE: f32 = 1.5;

impl Field {
    /// Ranks and normals of a volume; refuses non-finite samples.
    pub fn new(volume: &Volume) -> Result<Field> {
        volume.check_finite()?;
        let spacing = volume.spacing();
        Ok(Field {
            dims: volume.dims(),
            spacing,
            voxel_width: spacing.iter().copied().fold(f64::INFINITY, f64::min),
            ranks: ranks(volume.samples()),
            normals: normals(volume),
            crop: None,
            floor: 0,
            needed: None,
            placement: None,
        })
    }

    pub fn len(&self) -> usize {
        self.normals.len()
    }

    pub fn is_empty(&self) -> bool {
        self.normals.is_empty()
    }
}

/// Order-preserving ranks: 8- and 16-bit types map directly; wider types are sorted and ranked
/// densely, in 16 bits when they hold at most 65 536 distinct values.
pub fn ranks(samples: &Samples) -> Ranks {
    match samples {
        Samples::U8(v) => Ranks::U8(v.clone()),
        Samples::I8(v) => Ranks::U8(v.par_iter().map(|&x| (x as u8) ^ 0x80).collect()),
        Samples::U16(v) => Ranks::U16(v.clone()),
        Samples::I16(v) => Ranks::U16(v.par_iter().map(|&x| (x as u16) ^ 0x8000).collect()),
        other => {
            let values = other.to_f64();
            let mut distinct = values.clone();
            distinct.par_sort_unstable_by(f64::total_cmp);
            // −0.0 and 0.0 are equal values: merge them.
            distinct.dedup_by(|a, b| a == b);
            let rank = |x: &f64| distinct.partition_point(|d| d < x);
            if distinct.len() <= 1 << 16 {
                Ranks::U16(values.par_iter().map(|x| rank(x) as u16).collect())
            } else {
                Ranks::U32(values.par_iter().map(|x| rank(x) as u32).collect())
            }
        }
    }
}

/// Normals by central differences in physical units, one-sided at borders (SPEC "Normals").
///
/// The gradient is formed as (Δρ/2)·(w/s) instead of Δρ/(2s): the common factor w/2 leaves the
/// direction unchanged, and it keeps differences of values near the limits of f64 and spacings
/// far below 1 from overflowing. The length is taken after scaling by the largest component, so
/// tiny gradients (f32 1e-30 steps) do not underflow when squared.
#[allow(clippy::unnecessary_cast)] // see `each_samples!`
pub fn normals(volume: &Volume) -> Vec<[f32; 3]> {
    let dims = volume.dims();
    let [nx, ny, nz] = dims;
    let spacing = volume.spacing();
    let w = spacing.iter().copied().fold(f64::INFINITY, f64::min);
    let scale = spacing.map(|s| w / s);
    let strides = [1usize, nx, nx * ny];
    let mut out = vec![[0f32; 3]; nx * ny * nz];
    each_samples!(volume.samples(), v => {
        out.par_chunks_mut(nx * ny).enumerate().for_each(|(k, slab)| {
            for j in 0..ny {
                for i in 0..nx {
                    let q = [i, j, k];
                    let idx = i + nx * (j + ny * k);
                    let mut g = [0f64; 3];
                    for b in 0..3 {
                        let n = dims[b];
                        if n == 1 {
                            continue;
                        }
                        let at = |d: isize| v[(idx as isize + d * strides[b] as isize) as usize] as f64;
                        let half_diff = if q[b] == 0 {
                            at(1) * 0.5 - at(0) * 0.5
                        } else if q[b] == n - 1 {
                            at(0) * 0.5 - at(-1) * 0.5
                        } else {
                            (at(1) * 0.5 - at(-1) * 0.5) * 0.5
                        };
                        g[b] = half_diff * scale[b];
                    }
                    slab[i + nx * j] = unit_normal(g);
                }
            }
        });
    });
    out
}

/// N = −g/|g| as f32, or (0, 0, 0) when g is exactly zero.
fn unit_normal(g: [f64; 3]) -> [f32; 3] {
    let m = g.iter().fold(0f64, |m, x| m.max(x.abs()));
    if m == 0.0 {
        return [0.0; 3];
    }
    let s = g.map(|x| x / m);
    let len = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
    s.map(|x| (-x / len) as f32)
}

impl Field {
    /// Limits the work to `subset`: voxels it does not need are marked with [`SKIP_NORMAL`],
    /// and sweeps walk only its crop box. Ranks and the normals of needed voxels are untouched,
    /// so every needed voxel gets exactly the value of the full run.
    /// Refuses a subset made for another volume (its flags must cover every voxel).
    pub fn restrict(&mut self, subset: crate::subset::Subset) -> Result<()> {
        if subset.needed.len() != self.len() {
            return Err(Error::InvalidParameter(format!(
                "a subset of {} voxels cannot restrict a field of {}",
                subset.needed.len(),
                self.len()
            )));
        }
        for (n, &needed) in self.normals.iter_mut().zip(&subset.needed) {
            if !needed {
                *n = SKIP_NORMAL;
            }
        }
        self.crop = Some(subset.bounds);
        self.floor = (0..self.normals.len())
            .filter(|&i| subset.needed[i])
            .map(|i| self.ranks.get(i))
            .min()
            .unwrap_or(u32::MAX);
        self.needed = Some(subset.needed);
        Ok(())
    }

    /// Makes this field a brick of a larger grid (see [`crate::brick`]): its lines become the
    /// whole grid's, and only the core's voxels are computed (the halo is marked with
    /// [`SKIP_NORMAL`] and only blocks). Call after [`Field::restrict`], if at all: a subset
    /// keeps its needed voxels in the core. Every computed voxel gets exactly the whole run's
    /// value there.
    pub fn place(&mut self, placement: crate::grid::Placement) -> Result<()> {
        placement.validate(self.dims)?;
        let [nx, ny, _] = self.dims;
        let mut needed = self.needed.take().unwrap_or_else(|| vec![true; self.len()]);
        needed
            .par_iter_mut()
            .zip(self.normals.par_iter_mut())
            .enumerate()
            .for_each(|(i, (needed, normal))| {
                if !placement.in_core([i % nx, (i / nx) % ny, i / (nx * ny)]) {
                    *needed = false;
                    *normal = SKIP_NORMAL;
                }
            });
        // No voxel below the lowest needed rank can block a needed one.
        self.floor = needed
            .par_iter()
            .enumerate()
            .filter(|&(_, &n)| n)
            .map(|(i, _)| self.ranks.get(i))
            .min()
            .unwrap_or(u32::MAX);
        self.needed = Some(needed);
        self.placement = Some(placement);
        Ok(())
    }

    /// The lines a sweep of the pair ±`w` walks: the grid's, cut to the crop box if there is one.
    /// A brick's are the whole grid's lines cut to the brick (and its crop box), in the brick's
    /// indices ([`crate::lines::LineSet::rebase`]).
    pub fn lines(&self, w: glam::DVec3) -> crate::lines::LineSet {
        use crate::lines::LineSet;
        let Some(p) = self.placement else {
            let lines = LineSet::new(w, self.dims, self.spacing);
            return match self.crop {
                Some(bounds) => lines.crop(bounds),
                None => lines,
            };
        };
        let local = self
            .crop
            .unwrap_or(self.dims.map(|n| [0, n.saturating_sub(1)]));
        let global = std::array::from_fn(|a| local[a].map(|x| x + p.offset[a]));
        LineSet::new(w, p.whole, self.spacing)
            .crop(global)
            .rebase(p.offset, self.dims)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::Geometry;

    #[test]
    fn ramp_normal_points_down_the_gradient_in_physical_units() {
        // ρ = 2i + 3j − k on spacing (0.5, 2, 1): g = (4, 1.5, −1).
        let dims = [5, 4, 3];
        let mut v = Vec::new();
        for k in 0..3 {
            for j in 0..4 {
                for i in 0..5 {
                    v.push(2.0 * i as f32 + 3.0 * j as f32 - k as f32);
                }
            }
        }
        let geometry = Geometry {
            spacing: [0.5, 2.0, 1.0],
            ..Geometry::default()
        };
        let vol = Volume::new(dims, Samples::F32(v), geometry).unwrap();
        let g = [4.0f64, 1.5, -1.0];
        let len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        for n in normals(&vol) {
            for b in 0..3 {
                assert!((n[b] as f64 + g[b] / len).abs() < 1e-6, "{n:?}");
            }
        }
    }

    #[test]
    fn flat_and_extreme_values() {
        let vol = Volume::from_samples([2, 2, 2], Samples::F64(vec![f64::MAX; 8])).unwrap();
        assert!(normals(&vol).iter().all(|n| *n == [0.0; 3]));
        let vol = Volume::from_samples([2, 1, 1], Samples::F64(vec![-f64::MAX, f64::MAX])).unwrap();
        assert_eq!(normals(&vol)[0], [-1.0, 0.0, 0.0]);
        let vol = Volume::from_samples([2, 1, 1], Samples::F32(vec![0.0, 1e-30])).unwrap();
        assert_eq!(normals(&vol)[1], [-1.0, 0.0, 0.0]);
    }

    #[test]
    fn ranks_preserve_order_and_ties() {
        let v = vec![3.5f32, -1.0, 3.5, 0.0, -0.0, 1e30];
        let Ranks::U16(r) = ranks(&Samples::F32(v.clone())) else {
            panic!("few distinct values rank in 16 bits")
        };
        for a in 0..v.len() {
            for b in 0..v.len() {
                assert_eq!(v[a] <= v[b], r[a] <= r[b]);
            }
        }
        let Ranks::U16(r) = ranks(&Samples::I16(vec![-32768, -1, 0, 32767])) else {
            panic!()
        };
        assert!(r.windows(2).all(|w| w[0] < w[1]));
        let big: Vec<u32> = (0..70_000u32).rev().map(|x| x * 61_000).collect();
        let Ranks::U32(r) = ranks(&Samples::U32(big)) else {
            panic!("more than 65536 distinct values need 32-bit ranks")
        };
        assert!(r.windows(2).all(|w| w[0] > w[1]));
    }
}
