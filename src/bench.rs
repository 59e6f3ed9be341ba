//! Timing helpers shared by `vicinity bench` and the criterion benches.

use std::time::Instant;

use glam::DVec3;

use crate::cpu::oracle::Oracle;
use crate::directions::DirectionSet;
use crate::engine::Sweeper;
use crate::error::Result;
use crate::field::Field;
use crate::params::Params;
use crate::volume::Volume;

/// `count` direction pairs spread evenly over the icosphere of 2562 directions, so a timed subset
/// of sweeps mixes axis-near and diagonal lines as a full run does.
pub fn spread_pairs(count: usize) -> Vec<DVec3> {
    let all = DirectionSet::icosphere(2562).expect("2562 is an icosphere size");
    let pairs = all.pairs();
    let count = count.clamp(1, pairs.len());
    (0..count).map(|i| pairs[i * pairs.len() / count]).collect()
}

/// Mean wall seconds per sweep over the given direction pairs.
pub fn seconds_per_sweep(field: &Field, params: &Params, pairs: &[DVec3]) -> Result<f64> {
    let radius = params.validate(field.voxel_width)?;
    let sweeper = Sweeper::new(field, params, radius);
    let mut accum = vec![[0.0f64; 2]; field.len()];
    // One untimed sweep warms the caches and the thread pool.
    sweeper.sweep(pairs[0], &mut accum);
    let start = Instant::now();
    for &w in pairs {
        sweeper.sweep(w, &mut accum);
    }
    Ok(start.elapsed().as_secs_f64() / pairs.len() as f64)
}

/// Wall seconds per voxel-direction of the brute-force oracle, measured on `voxels` voxels spread
/// through the volume with every direction of `directions`.
pub fn oracle_seconds_per_update(
    volume: &Volume,
    field: &Field,
    params: &Params,
    directions: &DirectionSet,
    voxels: usize,
) -> Result<f64> {
    use rayon::prelude::*;
    let oracle = Oracle::new(volume, field, directions, params)?;
    let n = volume.len();
    let picks: Vec<usize> = (0..voxels)
        .map(|i| (i * 7919 + i * i * 104_729) % n)
        .collect();
    let start = Instant::now();
    let sum: f64 = picks
        .par_iter()
        .map(|&i| oracle.vicinity(volume.coords(i)))
        .sum();
    let seconds = start.elapsed().as_secs_f64();
    std::hint::black_box(sum);
    Ok(seconds / (voxels as f64 * directions.len() as f64))
}
