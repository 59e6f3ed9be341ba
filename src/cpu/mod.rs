//! The CPU backend: a mirror of each GPU kernel, shaped like it (`sweep`, `finalize`,
//! `render`), and the brute-force `oracle` that checks the sweep without being shaped like it.

pub mod finalize;
mod lanes;
pub mod lockstep;
pub mod oracle;
pub mod render;
pub mod sums;
pub mod sweep;

use crate::cancel::Cancel;
use crate::directions::DirectionSet;
use crate::error::Result;
use crate::field::Field;
use crate::params::Resolved;

/// All sweeps on the CPU, then the ratio: Ẽ of every voxel of `field`, calling
/// `progress(done, total)` after each sweep; [`crate::Error::Cancelled`] before the next sweep
/// once `cancel` is set.
pub fn light(
    field: &Field,
    directions: &DirectionSet,
    resolved: &Resolved,
    cancel: Option<&Cancel>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<f32>> {
    let sums = sums_of(field, directions, resolved, cancel, progress)?;
    Ok(finalize::finalize(&sums))
}

/// The two sums (Σ L·c, Σ L_max·c) of every voxel of `field` over the sweeps of `directions`,
/// before the ratio: what a direction shard hands on to be added to the others'.
pub fn sums_of(
    field: &Field,
    directions: &DirectionSet,
    resolved: &Resolved,
    cancel: Option<&Cancel>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<sweep::Accum>> {
    let sweeper = sweep::Sweeper::new(field, resolved);
    let mut sums = sums::Sums::new(field.dims);
    let pairs = sweep_order(directions.pairs(), field);
    let total = pairs.len();
    for (i, &w) in pairs.iter().enumerate() {
        crate::cancel::check(cancel)?;
        sweeper.sweep(w, &mut sums);
        progress(i + 1, total);
    }
    Ok(sums.into_plain())
}

/// The order the CPU sweeps `pairs` in: those along x first, then the others, each in the
/// direction set's order. Sweeps along x add into the sums held y-first ([`sums::Order`]); grouped
/// so, the sums change order once, not at about one pair in five (each change is a pass over all
/// of them: 24 ms on cthead). Every walk sums in this order, so they stay bit-identical; the
/// order changes only the f64 rounding of the sums (about 1e-16 relative).
pub fn sweep_order(pairs: &[glam::DVec3], field: &Field) -> Vec<glam::DVec3> {
    let mut order = pairs.to_vec();
    order.sort_by_key(|&w| crate::lines::dominant_axis(w, field.spacing) != 0);
    order
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lines::LineSet;

    #[test]
    fn sweeps_along_x_come_first_each_group_in_the_sets_order() {
        let directions = DirectionSet::icosphere(642).unwrap();
        // Anisotropic, so the dominant axis in index space differs from the physical one.
        let mut volume = crate::synthetic::phantom(8);
        volume.geometry.spacing = [0.5, 1.0, 2.0];
        let field = Field::new(&volume).unwrap();
        let order = sweep_order(directions.pairs(), &field);
        let along_x = |w: &glam::DVec3| LineSet::new(*w, field.dims, field.spacing).axis == 0;
        let (x, rest): (Vec<_>, Vec<_>) = directions.pairs().iter().partition(|w| along_x(w));
        assert!(!x.is_empty() && !rest.is_empty());
        assert_eq!(order, [x, rest].concat());
    }
}
