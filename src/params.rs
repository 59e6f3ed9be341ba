//! Run parameters: plain structs with public fields and defaults matching the CLI.

use crate::error::{Error, Result};
pub use crate::heuristic::StepHeuristic;
use crate::heuristic::StepTest;

/// How the light arriving along one direction is measured (§3.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Occlusion {
    /// L = distance to the blocker, L_max = distance to the end of the vicinity.
    #[default]
    Partial,
    /// All-or-nothing: L = 0 when a blocker lies within r, else 1; L_max = 1.
    Binary,
}

/// The vicinity radius r.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Radius {
    /// In voxel widths w = min(spacing) (the paper used 100).
    Voxels(f64),
    /// In physical units (the units of the spacing, usually mm).
    Physical(f64),
}

impl Default for Radius {
    fn default() -> Self {
        Radius::Voxels(100.0)
    }
}

impl Radius {
    /// r in physical units for voxel width `w`.
    pub fn physical(self, w: f64) -> f64 {
        match self {
            Radius::Voxels(v) => v * w,
            Radius::Physical(r) => r,
        }
    }
}

/// Which engine computes (and renders) the light volume: the one backend choice of the library,
/// the CLI's `--backend` and `--backends`. A run reports the backend that ran it as `Cpu` or
/// `Gpu`, never `Auto`. How a choice opens a device is [`crate::Engine::new`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Backend {
    /// A hardware GPU when there is one, else the CPU (software adapters such as lavapipe are
    /// slower than the CPU path and are not chosen).
    #[default]
    Auto,
    Cpu,
    /// Any GPU adapter, lavapipe included; an error when there is none.
    Gpu,
}

impl Backend {
    /// The names `FromStr` accepts, in declaration order.
    pub const NAMES: [&'static str; 3] = ["auto", "cpu", "gpu"];

    pub fn name(self) -> &'static str {
        match self {
            Backend::Auto => "auto",
            Backend::Cpu => "cpu",
            Backend::Gpu => "gpu",
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

impl std::str::FromStr for Backend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Backend> {
        match s {
            "auto" => Ok(Backend::Auto),
            "cpu" => Ok(Backend::Cpu),
            "gpu" => Ok(Backend::Gpu),
            other => Err(Error::InvalidParameter(format!(
                "backend {other:?}: expected auto, cpu or gpu"
            ))),
        }
    }
}

impl Occlusion {
    pub const NAMES: [&'static str; 2] = ["partial", "binary"];

    pub fn name(self) -> &'static str {
        match self {
            Occlusion::Partial => "partial",
            Occlusion::Binary => "binary",
        }
    }
}

impl std::str::FromStr for Occlusion {
    type Err = Error;
    fn from_str(s: &str) -> Result<Occlusion> {
        match s {
            "partial" => Ok(Occlusion::Partial),
            "binary" => Ok(Occlusion::Binary),
            other => Err(Error::InvalidParameter(format!(
                "occlusion {other:?}: expected partial or binary"
            ))),
        }
    }
}

impl std::fmt::Display for Radius {
    /// As [`FromStr`](std::str::FromStr) reads it: `100` or `40mm`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Radius::Voxels(v) => f.pad(&v.to_string()),
            Radius::Physical(r) => f.pad(&format!("{r}mm")),
        }
    }
}

impl std::str::FromStr for Radius {
    type Err = Error;
    /// `100` (voxel widths) or `40mm` (physical).
    fn from_str(s: &str) -> Result<Radius> {
        let s = s.trim();
        let (number, physical) = match s.strip_suffix("mm") {
            Some(n) => (n.trim(), true),
            None => (s, false),
        };
        let v: f64 = number.parse().map_err(|_| {
            Error::InvalidParameter(format!(
                "radius {s:?}: expected a number of voxel widths (100) or a length in mm (40mm)"
            ))
        })?;
        Ok(if physical {
            Radius::Physical(v)
        } else {
            Radius::Voxels(v)
        })
    }
}

/// Everything that defines a light volume besides the input.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Number of icosphere directions: 12, 42, 162, 642, 2562 or 10242.
    pub directions: usize,
    pub radius: Radius,
    pub occlusion: Occlusion,
    /// None switches the step heuristic off.
    pub step_heuristic: Option<StepHeuristic>,
    pub backend: Backend,
    /// Which voxels to compute: all, or those a view of some values needs (the rest hold 1).
    pub needed: crate::subset::Needed,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            directions: 642,
            radius: Radius::default(),
            occlusion: Occlusion::default(),
            step_heuristic: Some(StepHeuristic::default()),
            backend: Backend::default(),
            needed: crate::subset::Needed::All,
        }
    }
}

pub use crate::heuristic::MAX_STEP_DISTANCE;

impl Params {
    /// Checks every parameter and resolves what depends on the grid (r in physical units, the
    /// integer step test): what the sweeps of every backend read.
    pub fn resolve(&self, spacing: [f64; 3]) -> Result<Resolved> {
        // Public fields let a caller set any spacing after construction: check it here, where
        // every run passes (a zero or negative step would make every reach infinite or empty).
        if !spacing.iter().all(|s| s.is_finite() && *s > 0.0) {
            return Err(Error::InvalidVolume(format!(
                "spacing {} × {} × {} must be positive and finite",
                spacing[0], spacing[1], spacing[2]
            )));
        }
        let voxel_width = spacing.iter().copied().fold(f64::INFINITY, f64::min);
        let radius = self.validate(voxel_width)?;
        Ok(Resolved {
            occlusion: self.occlusion,
            radius,
            voxel_width,
            step_test: self
                .step_heuristic
                .map(|h| StepTest::new(h, spacing, voxel_width))
                .transpose()?,
        })
    }

    /// Checks ranges that do not depend on the volume; returns r in physical units.
    pub fn validate(&self, voxel_width: f64) -> Result<f64> {
        let r = self.radius.physical(voxel_width);
        self.needed.validate()?;
        if !(r.is_finite() && r > 0.0) {
            return Err(Error::InvalidParameter(format!(
                "radius {:?} must be positive and finite (r = 0 would leave every voxel unlit by definition)",
                self.radius
            )));
        }
        if let Some(h) = self.step_heuristic {
            if !(h.distance.is_finite() && h.distance > 0.0 && h.distance <= MAX_STEP_DISTANCE) {
                return Err(Error::InvalidParameter(format!(
                    "step distance {} must be in (0, {MAX_STEP_DISTANCE}] voxel widths",
                    h.distance
                )));
            }
            if !(h.tangent.is_finite() && h.tangent >= 0.0) {
                return Err(Error::InvalidParameter(format!(
                    "step tangent distance {} must be finite and non-negative",
                    h.tangent
                )));
            }
        }
        Ok(r)
    }
}

/// Parameters checked and resolved for one grid by [`Params::resolve`]: everything a sweep reads
/// besides the field and the direction, so nothing travels beside it.
#[derive(Debug, Clone, PartialEq)]
pub struct Resolved {
    pub occlusion: Occlusion,
    /// r in physical units.
    pub radius: f64,
    /// w = min(spacing).
    pub voxel_width: f64,
    /// The integer step test for this grid; None without the heuristic.
    pub step_test: Option<StepTest>,
}

impl Resolved {
    /// r in voxel widths.
    pub fn radius_voxels(&self) -> f64 {
        self.radius / self.voxel_width
    }

    /// R for a sweep whose line advances `step` per voxel: see [`reach_steps`].
    pub fn reach(&self, step: f64) -> usize {
        reach_steps(self.radius, step)
    }

    /// K, the heuristic window of a sweep along dominant axis `axis` (0 without the heuristic).
    pub fn lag(&self, axis: usize) -> usize {
        self.step_test.as_ref().map_or(0, |t| t.window[axis])
    }
}

/// The largest reach [`reach_steps`] returns: longer than any line can be (a line has at most
/// [`crate::volume::MAX_VOXELS`] voxels), so a larger r changes nothing.
pub const MAX_REACH: usize = 1 << 40;

/// The largest k ≥ 0 with k·λ ≤ r, evaluated exactly as SPEC's comparison d_b ≤ r, capped at
/// [`MAX_REACH`]. 0 for a step that is not positive or a radius that is NaN or negative.
pub fn reach_steps(radius: f64, step: f64) -> usize {
    let q = radius / step;
    // A NaN quotient (or step) fails both tests, so it is 0 too.
    let positive_step = step > 0.0;
    let non_negative = q >= 0.0;
    if !positive_step || !non_negative {
        return 0;
    }
    if q >= MAX_REACH as f64 {
        return MAX_REACH;
    }
    let mut k = q.floor() as usize;
    while k > 0 && k as f64 * step > radius {
        k -= 1;
    }
    while k < MAX_REACH && (k + 1) as f64 * step <= radius {
        k += 1;
    }
    k
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reach_is_the_exact_floor() {
        assert_eq!(reach_steps(100.0, 1.0), 100);
        assert_eq!(reach_steps(0.5, 1.0), 0);
        assert_eq!(reach_steps(0.3, 0.1), 2); // 3·0.1 = 0.30000000000000004 > 0.3
        assert_eq!(reach_steps(3.0 * 0.1, 0.1), 3);
    }

    /// These hung (a saturated `r/step` wrapped `k + 1`, or a non-positive step never passed r).
    #[test]
    fn reach_is_bounded_for_any_input() {
        assert_eq!(reach_steps(1e20, 1.0), MAX_REACH);
        assert_eq!(reach_steps(1e300, 0.5), MAX_REACH);
        assert_eq!(reach_steps(f64::INFINITY, 1.0), MAX_REACH);
        assert_eq!(reach_steps(5.0, 0.0), 0);
        assert_eq!(reach_steps(5.0, -1.0), 0);
        assert_eq!(reach_steps(f64::NAN, 1.0), 0);
        assert_eq!(reach_steps(-3.0, 1.0), 0);
        assert_eq!(reach_steps(MAX_REACH as f64 - 1.0, 1.0), MAX_REACH - 1);
    }

    #[test]
    fn resolve_refuses_degenerate_spacing() {
        let p = Params::default();
        for s in [
            [0.0, 1.0, 1.0],
            [1.0, -1.0, 1.0],
            [1.0, 1.0, f64::NAN],
            [f64::INFINITY; 3],
        ] {
            let e = p.resolve(s).unwrap_err().to_string();
            assert!(e.contains("spacing"), "{s:?}: {e}");
        }
        let r = Params {
            radius: Radius::Voxels(1e20),
            ..Params::default()
        };
        assert_eq!(r.resolve([1.0; 3]).unwrap().reach(1.0), MAX_REACH);
    }

    #[test]
    fn names_round_trip() {
        for name in Backend::NAMES {
            assert_eq!(name.parse::<Backend>().unwrap().name(), name);
        }
        for name in Occlusion::NAMES {
            assert_eq!(name.parse::<Occlusion>().unwrap().name(), name);
        }
        assert_eq!("40mm".parse::<Radius>().unwrap(), Radius::Physical(40.0));
        assert_eq!("100".parse::<Radius>().unwrap(), Radius::Voxels(100.0));
        assert!("tpu".parse::<Backend>().is_err() && "x".parse::<Radius>().is_err());
    }
}
