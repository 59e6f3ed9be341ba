//! Built-in transfer functions for `--tf NAME`.
//!
//! The CT presets are in Hounsfield units. A CT whose values are all ≥ 0 is taken to be stored
//! as HU + 1024 (the usual unsigned layout, as in `cthead` and `headsq`), and the preset is
//! shifted by +1024. The MRI preset has no units to hold to: its control points are fractions
//! of the volume's 99.5th percentile. Either way [`resolve`] returns absolute values, which the
//! command line prints so that a user can copy them into a file and adjust them.

use crate::tf::{ControlPoint, TransferFunction};

/// The names `--tf` accepts besides a file.
pub const NAMES: [&str; 3] = ["ct-bone", "ct-skin", "mri-brain"];

fn point(value: f64, opacity: f64, color: [f64; 3]) -> ControlPoint {
    ControlPoint {
        value,
        opacity,
        color,
    }
}

/// The preset `name` for a volume with the given sorted-sample statistics: `min` and the 99.5th
/// percentile `p995`. None for an unknown name.
pub fn resolve(name: &str, min: f64, p995: f64) -> Option<TransferFunction> {
    let shift = if min >= 0.0 { 1024.0 } else { 0.0 };
    let bone = [0.95, 0.92, 0.85];
    let skin = [0.95, 0.75, 0.62];
    let points = match name {
        "ct-bone" => vec![
            point(150.0 + shift, 0.0, bone),
            point(400.0 + shift, 0.6, bone),
            point(1500.0 + shift, 0.9, [1.0, 1.0, 1.0]),
        ],
        "ct-skin" => vec![
            point(-600.0 + shift, 0.0, skin),
            point(-350.0 + shift, 0.35, skin),
            point(150.0 + shift, 0.35, skin),
            point(400.0 + shift, 0.8, bone),
        ],
        "mri-brain" => vec![
            point(0.25 * p995, 0.0, [0.9, 0.8, 0.75]),
            point(0.45 * p995, 0.25, [0.95, 0.85, 0.8]),
            point(0.8 * p995, 0.6, [1.0, 0.95, 0.9]),
        ],
        _ => return None,
    };
    Some(TransferFunction { points })
}

/// The preset `name` resolved for `volume` (its minimum and 99.5th percentile, the nearest rank
/// at ⌊0.995·(n − 1)⌋). None for an unknown name.
pub fn for_volume(name: &str, volume: &crate::volume::Volume) -> Option<TransferFunction> {
    if !NAMES.contains(&name) {
        return None;
    }
    let mut values = volume.samples().to_f64();
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    let rank = ((values.len() - 1) as f64 * 0.995) as usize;
    let p995 = *values.select_nth_unstable_by(rank, f64::total_cmp).1;
    resolve(name, min, p995)
}
