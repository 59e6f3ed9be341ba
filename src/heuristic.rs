//! The step heuristic (§3.3.2, Fig. 6; SPEC "Blocking"), evaluated exactly in integers.
//!
//! A voxel v is excused from blocking u when |P(v) − P(u)| ≤ D and |N(u)·(P(v) − P(u))| ≤ T.
//! SPEC states the test over the reals. Evaluated in floating point, the GPU (f32, with whatever
//! fused multiply-adds its compiler chooses) and the CPU (f64) would decide differently on the
//! exact ties that voxel data is full of (axis-aligned normals, displacements of whole voxels),
//! and one flipped decision changes a voxel's Ẽ by a large amount. So every backend evaluates the
//! test in 32-bit integer arithmetic on fixed-point operands:
//!
//! - N(u) as round_ties_even(N·2¹⁴) per component (N is stored as f32; scaling by a power of two
//!   and rounding are exact on every backend),
//! - each displacement component Δ_b·s_b as round_ties_even(Δ_b·s_b / D · 2¹⁴), from a table
//!   computed once in f64 on the CPU (components beyond D are clamped to 2¹⁴ + 1, which fails the
//!   distance test),
//! - distance: Σ d_b² ≤ 2²⁸; tangent: |Σ n_b·d_b| ≤ ⌊T/D · 2²⁸⌋.
//!
//! All sums stay below 2³¹. The test differs from the real-number one only when a quantity lies
//! within about 2⁻¹³·D of its threshold; then it is still the same on every backend.

use crate::error::{Error, Result};

/// The step heuristic of §3.3.2 (Fig. 6): a denser voxel v close to u and close to u's tangent
/// plane does not block u.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepHeuristic {
    /// Largest |P(v) − P(u)| that can be excused, in voxel widths (paper: 3).
    pub distance: f64,
    /// Largest |N(u)·(P(v) − P(u))| that can be excused, in voxel widths (paper: 1.5).
    pub tangent: f64,
}

impl Default for StepHeuristic {
    fn default() -> Self {
        StepHeuristic {
            distance: 3.0,
            tangent: 1.5,
        }
    }
}

/// Largest step distance accepted, in voxel widths: the heuristic window is walked voxel by voxel.
pub const MAX_STEP_DISTANCE: f64 = 64.0;

/// Most steps a heuristic window may span along any axis (w is the smallest spacing, so a valid
/// distance spans at most [`MAX_STEP_DISTANCE`] of them; a caller's own `w` could ask for more).
pub const MAX_WINDOW: usize = 1024;

/// Fixed-point one: 2¹⁴.
pub const ONE: i32 = 1 << 14;

/// The integer form of the step heuristic for one grid.
#[derive(Debug, Clone, PartialEq)]
pub struct StepTest {
    /// Largest number of steps along each dominant axis at which v can be excused.
    pub window: [usize; 3],
    /// Largest |Δ| in the tables: max(window).
    pub max_steps: usize,
    /// Per axis, fixed-point displacement of Δ voxels, at index Δ + max_steps.
    pub table: [Vec<i32>; 3],
    /// Fixed-point tangent threshold ⌊T/D · 2²⁸⌋ (clamped to i32::MAX).
    pub tangent: i32,
}

impl StepTest {
    /// The test for heuristic `h` (in voxel widths) on a grid of `spacing` with voxel width `w`.
    /// Refuses what would make the window tables absurd (a distance of 1e10 asked for 80 GB):
    /// a distance outside (0, [`MAX_STEP_DISTANCE`]], a negative or non-finite tangent, a
    /// spacing or `w` that is not positive and finite, or a window over [`MAX_WINDOW`] steps.
    pub fn new(h: StepHeuristic, spacing: [f64; 3], w: f64) -> Result<StepTest> {
        let bad = |m: String| Err(Error::InvalidParameter(m));
        if !(h.distance.is_finite() && h.distance > 0.0 && h.distance <= MAX_STEP_DISTANCE) {
            return bad(format!(
                "step distance {} must be in (0, {MAX_STEP_DISTANCE}] voxel widths",
                h.distance
            ));
        }
        if !(h.tangent.is_finite() && h.tangent >= 0.0) {
            return bad(format!(
                "step tangent distance {} must be finite and non-negative",
                h.tangent
            ));
        }
        if !spacing
            .iter()
            .chain([&w])
            .all(|s| s.is_finite() && *s > 0.0)
        {
            return bad(format!(
                "spacing {spacing:?} and voxel width {w} must be positive and finite"
            ));
        }
        let d = h.distance * w;
        // k steps along axis a move k·s_a along it, so k > D/s_a can never be excused. The
        // quantised distance test admits at most half a unit more: widen by 2⁻¹⁴.
        let steps = spacing.map(|s| (d / s * (1.0 + 1.0 / ONE as f64)).floor());
        if steps.iter().any(|&k| k > MAX_WINDOW as f64) {
            return bad(format!(
                "a step distance of {} voxel widths spans {steps:?} voxels on spacing {spacing:?}, more than {MAX_WINDOW}",
                h.distance
            ));
        }
        let window = steps.map(|k| k as usize);
        let max_steps = window.into_iter().max().unwrap_or(0);
        let table = spacing.map(|s| {
            (-(max_steps as i64)..=max_steps as i64)
                .map(|delta| {
                    let q = (delta as f64 * s / d * ONE as f64).round_ties_even();
                    q.clamp(-(ONE as f64 + 1.0), ONE as f64 + 1.0) as i32
                })
                .collect()
        });
        let tangent = ((h.tangent / h.distance) * (1u64 << 28) as f64)
            .floor()
            .min(i32::MAX as f64) as i32;
        Ok(StepTest {
            window,
            max_steps,
            table,
            tangent,
        })
    }

    /// Whether v, displaced by `delta` voxels from u with fixed-point normal `n`, is excused.
    #[inline]
    pub fn excused(&self, n: [i32; 3], delta: [i32; 3]) -> bool {
        self.near(delta)
            .is_some_and(|d| self.in_tangent_plane(n, d))
    }

    /// The fixed-point displacement of `delta` voxels when it passes the distance test.
    #[inline]
    pub fn near(&self, delta: [i32; 3]) -> Option<[i32; 3]> {
        let m = self.max_steps as i32;
        // Beyond the tables a component alone exceeds the distance D.
        if delta.iter().any(|d| d.abs() > m) {
            return None;
        }
        let d = [0, 1, 2].map(|b| self.table[b][(delta[b] + m) as usize]);
        let dist2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        (dist2 <= ONE * ONE).then_some(d)
    }

    /// The tangent test for a fixed-point displacement `d` that passed [`StepTest::near`].
    #[inline]
    pub fn in_tangent_plane(&self, n: [i32; 3], d: [i32; 3]) -> bool {
        (n[0] * d[0] + n[1] * d[1] + n[2] * d[2]).abs() <= self.tangent
    }
}

/// Fixed-point normal: round_ties_even(N·2¹⁴), exact from the stored f32 normal.
#[inline]
pub fn quantize_normal(n: [f32; 3]) -> [i32; 3] {
    n.map(quantize)
}

/// round_ties_even(x·2¹⁴) for |x| ≤ 1 (any |x| below 2⁸ works).
///
/// Adding 1.5·2²³ rounds an f32 of magnitude below 2²² to the nearest integer, ties to even, in
/// the default rounding mode: the same result as `round_ties_even` (and WGSL's `round`), without
/// the libm call that x86-64 makes for it when SSE4.1 is not assumed. The sum's bits are then
/// those of 1.5·2²³ plus the integer, so no float-to-int conversion is needed either (Rust's
/// saturating `as` keeps a loop of them from vectorising).
#[inline(always)]
pub fn quantize(x: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2²³
    (x * ONE as f32 + MAGIC).to_bits() as i32 - MAGIC.to_bits() as i32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> StepTest {
        StepTest::new(StepHeuristic::default(), [1.0; 3], 1.0).unwrap()
    }

    #[test]
    fn exact_ties_are_included_as_spec_says() {
        let t = paper();
        assert_eq!(t.window, [3, 3, 3]);
        let up = quantize_normal([0.0, 0.0, 1.0]);
        // Three voxels along x: distance exactly 3w, in the tangent plane: excused.
        assert!(t.excused(up, [3, 0, 0]));
        // Distance √10 > 3: not excused.
        assert!(!t.excused(up, [3, 1, 0]));
        // One up, one across: |N·Δ| = 1 ≤ 1.5: excused; two up: 2 > 1.5: not.
        assert!(t.excused(up, [1, 0, 1]));
        assert!(!t.excused(up, [1, 0, 2]));
        // Normal (1, 0, 1)/√2 and Δ = (1, 0, 1): N·Δ = √2 ≤ 1.5.
        let diag = quantize_normal([
            std::f32::consts::FRAC_1_SQRT_2,
            0.0,
            std::f32::consts::FRAC_1_SQRT_2,
        ]);
        assert!(t.excused(diag, [1, 0, 1]));
        assert!(!t.excused(diag, [2, 0, 1]));
    }

    #[test]
    fn quantisation_rounds_ties_to_even_like_the_gpu() {
        for i in -40_000..=40_000 {
            let x = i as f32 / 2.0 / ONE as f32; // every half-unit, ties included
            let n = quantize_normal([x, -x, 0.3 * x]);
            assert_eq!(n[0], (x * ONE as f32).round_ties_even() as i32);
            assert_eq!(n[1], (-x * ONE as f32).round_ties_even() as i32);
            assert_eq!(n[2], (0.3 * x * ONE as f32).round_ties_even() as i32);
        }
    }

    #[test]
    fn anisotropic_spacing_narrows_the_window() {
        let t = StepTest::new(StepHeuristic::default(), [0.3, 0.3, 5.0], 0.3).unwrap();
        assert_eq!(t.window, [3, 3, 0]);
        let t = StepTest::new(StepHeuristic::default(), [1.0, 1.5, 2.0], 1.0).unwrap();
        assert_eq!(t.window, [3, 2, 1]);
        // Δy = 1 is 1.5 mm: on the tangent threshold exactly, still excused.
        assert!(t.excused(quantize_normal([0.0, 1.0, 0.0]), [0, 1, 0]));
    }
}
