//! Run parameters: plain structs with public fields and defaults matching the CLI.

use crate::error::{Error, Result};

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

/// Which engine computes the light volume.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// A hardware GPU when there is one, else the CPU.
    #[default]
    Auto,
    Cpu,
    Gpu,
}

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

/// Largest step distance accepted, in voxel widths: the heuristic window is walked voxel by voxel.
pub const MAX_STEP_DISTANCE: f64 = 64.0;

impl Params {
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
