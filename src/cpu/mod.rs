//! The CPU backend: a mirror of each GPU kernel, shaped like it (`sweep`, `finalize`,
//! `render`), and the brute-force `oracle` that checks the sweep without being shaped like it.

pub mod finalize;
pub mod oracle;
pub mod render;
pub mod sweep;

use crate::directions::DirectionSet;
use crate::field::Field;
use crate::params::Resolved;

/// All sweeps on the CPU, then the ratio: Ẽ of every voxel of `field`, calling
/// `progress(done, total)` after each sweep.
pub fn light(
    field: &Field,
    directions: &DirectionSet,
    resolved: &Resolved,
    progress: &mut dyn FnMut(usize, usize),
) -> Vec<f32> {
    let sweeper = sweep::Sweeper::new(field, resolved);
    let mut accum = vec![[0.0f64; 2]; field.len()];
    let total = directions.pairs().len();
    for (i, &w) in directions.pairs().iter().enumerate() {
        sweeper.sweep(w, &mut accum);
        progress(i + 1, total);
    }
    finalize::finalize(&accum)
}
