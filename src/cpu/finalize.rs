//! The CPU mirror of `shaders/finalize.wgsl`: Ẽ = Σ L·c / Σ L_max·c per voxel (SPEC Eq. 1), 1
//! where the denominator is 0 (no direction reached the voxel from its lit side).

use super::sweep::Accum;

/// Ẽ of every voxel from its two sums.
pub fn finalize(accum: &[Accum]) -> Vec<f32> {
    accum.iter().map(|&a| ratio(a)).collect()
}

/// Ẽ from the two sums: in [0, 1], never NaN.
pub fn ratio([num, den]: Accum) -> f32 {
    if den > 0.0 {
        (num / den).clamp(0.0, 1.0) as f32
    } else {
        1.0
    }
}
