//! The brute-force oracle: per voxel, per direction, walk the discrete line from the voxel until
//! a blocker, the end of the volume or r (O(n·s·r)).
//!
//! It shares with the sweep only what SPEC defines as data: normals, the direction set and the
//! integer step test. Everything the sweep does its own way is done here independently: the line
//! is recomputed from SPEC's formulas voxel by voxel (no tables), blocking compares the original
//! sample values (not ranks), L and L_max follow SPEC's formulas literally, and the sums are over
//! all directions in f64.

use glam::DVec3;

use crate::directions::DirectionSet;
use crate::error::Result;
use crate::field::Field;
use crate::heuristic::{quantize_normal, StepTest};
use crate::params::Occlusion;
use crate::params::Params;
use crate::volume::Volume;

/// What the oracle needs besides the volume.
pub struct Oracle<'a> {
    pub volume: &'a Volume,
    pub values: Vec<f64>,
    pub field: &'a Field,
    pub directions: Vec<DVec3>,
    pub occlusion: Occlusion,
    pub radius: f64,
    pub step_test: Option<StepTest>,
}

impl<'a> Oracle<'a> {
    /// The oracle for `volume` (whose field is `field`) over every direction of `directions`.
    pub fn new(
        volume: &'a Volume,
        field: &'a Field,
        directions: &DirectionSet,
        params: &Params,
    ) -> Result<Oracle<'a>> {
        let resolved = params.resolve(field.spacing)?;
        Ok(Oracle {
            volume,
            values: volume.samples().to_f64(),
            field,
            directions: directions.all(),
            occlusion: resolved.occlusion,
            radius: resolved.radius,
            step_test: resolved.step_test,
        })
    }

    /// Ẽ of every voxel (slow: O(n·s·r)).
    pub fn light_volume(&self) -> Vec<f64> {
        use rayon::prelude::*;
        (0..self.volume.len())
            .into_par_iter()
            .map(|i| self.vicinity(self.volume.coords(i)))
            .collect()
    }

    /// Ẽ at voxel q (SPEC Eq. 1).
    pub fn vicinity(&self, q: [usize; 3]) -> f64 {
        let u = self.volume.index(q[0], q[1], q[2]);
        let n = self.field.normals[u];
        let flat = n == [0.0; 3];
        let nd = DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64);
        let (mut num, mut den) = (0.0, 0.0);
        for &w in &self.directions {
            let c = if flat { 1.0 } else { nd.dot(w) };
            if c <= 0.0 {
                continue;
            }
            let (l, lmax) = self.light(q, w, n, flat);
            num += l * c;
            den += lmax * c;
        }
        if den == 0.0 {
            1.0
        } else {
            num / den
        }
    }

    /// (L, L_max) at voxel q in direction w.
    pub fn light(&self, q: [usize; 3], w: DVec3, n: [f32; 3], flat: bool) -> (f64, f64) {
        let dims = self.volume.dims();
        let s = self.volume.spacing();
        let delta = [w.x / s[0], w.y / s[1], w.z / s[2]];
        let a = (0..3).fold(0, |a, b| {
            if delta[b].abs() > delta[a].abs() {
                b
            } else {
                a
            }
        });
        let sign: i64 = if delta[a] > 0.0 { 1 } else { -1 };
        let lambda = s[a] / w[a].abs();
        let offset = |b: usize, t: i64| (t as f64 * (delta[b] / delta[a])).round() as i64;
        let key: [i64; 3] = std::array::from_fn(|b| {
            if b == a {
                0
            } else {
                q[b] as i64 - offset(b, q[a] as i64)
            }
        });
        let rho_u = self.values[self.volume.index(q[0], q[1], q[2])];
        let nq = quantize_normal(n);
        let mut blocker = None;
        let mut end = None;
        // Walk until the volume ends or r is passed: the first blocker gives L, the end L_max.
        for k in 1i64.. {
            let t = q[a] as i64 + sign * k;
            let v: [i64; 3] =
                std::array::from_fn(|b| if b == a { t } else { key[b] + offset(b, t) });
            if (0..3).any(|b| v[b] < 0 || v[b] >= dims[b] as i64) {
                end = Some(k - 1);
                break;
            }
            if k as f64 * lambda > self.radius {
                break;
            }
            if blocker.is_some() {
                continue;
            }
            let rho_v = self.values[self
                .volume
                .index(v[0] as usize, v[1] as usize, v[2] as usize)];
            if rho_v < rho_u {
                continue;
            }
            let excused = match &self.step_test {
                Some(test) if !flat => {
                    test.excused(nq, std::array::from_fn(|b| (v[b] - q[b] as i64) as i32))
                }
                _ => false,
            };
            if !excused {
                blocker = Some(k);
            }
        }
        let d_b = blocker.map_or(f64::INFINITY, |k| k as f64 * lambda);
        // d_e > r whenever the walk stopped at r inside the volume.
        let d_e = end.map_or(f64::INFINITY, |e| e as f64 * lambda);
        match self.occlusion {
            Occlusion::Binary => (if d_b <= self.radius { 0.0 } else { 1.0 }, 1.0),
            Occlusion::Partial => {
                let lmax = self.radius.min(d_e);
                (d_b.min(lmax), lmax)
            }
        }
    }
}
