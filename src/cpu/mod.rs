//! The CPU backend: a mirror of each GPU kernel, shaped like it (`sweep`, `finalize`,
//! `render`), and the brute-force `oracle` that checks the sweep without being shaped like it.

pub mod finalize;
mod lanes;
pub mod lockstep;
pub mod oracle;
pub mod render;
pub mod sums;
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
    let mut sums = sums::Sums::new(field.dims);
    let total = directions.pairs().len();
    for (i, &w) in directions.pairs().iter().enumerate() {
        sweeper.sweep(w, &mut sums);
        progress(i + 1, total);
    }
    finalize::finalize(&sums.into_plain())
}
