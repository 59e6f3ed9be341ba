//! Built-in analytic scenes whose continuum Ẽ is known in closed form, each with the probes
//! where the report measures error. Derivations are in the function docs; `tests/continuum.rs`
//! checks the same closed forms against the engine with tolerances.
//!
//! A cosine-weighted hemisphere projects onto the tangent plane as the uniform unit disc
//! (Nusselt's analogue), so "the fraction of Σ c from directions in a set" is the area of the
//! set's projection divided by π. All-or-nothing occlusion makes Ẽ exactly that fraction for the
//! open directions.

use glam::DVec3;

use crate::params::{Occlusion, Params, Radius, StepHeuristic};
use crate::synthetic::solid;
use crate::volume::Volume;

/// A scene: a volume, the parameters its closed form holds for, and (voxel, continuum Ẽ) probes.
#[derive(Debug, Clone)]
pub struct Analytic {
    pub name: &'static str,
    pub volume: Volume,
    /// Radius and heuristic of the closed form; `occlusion` is the first of `occlusions`.
    pub params: Params,
    /// The occlusion methods the closed form holds for.
    pub occlusions: Vec<Occlusion>,
    pub probes: Vec<(usize, f64)>,
    /// The closed form, in words, for the report.
    pub formula: &'static str,
}

/// Every scene: a well, a trench, a closed shell, and two tilted planes.
pub fn all() -> Vec<Analytic> {
    vec![
        well(),
        trench(),
        shell(),
        tilted_plane("plane 1/6", 1.0 / 6.0, 0.0),
        tilted_plane("plane 1/2,1/3", 0.5, 1.0 / 3.0),
    ]
}

/// The bottom centre of a cylindrical well of radius a = 12 and depth h = 24 in a solid block,
/// all-or-nothing, r = 200 ≥ every wall hit: light arrives through the opening only, the
/// projected disc of radius sin α, α = atan(a/h): Ẽ = sin²α = 0.2.
pub fn well() -> Analytic {
    let (a, h, floor, margin) = (12.0f64, 24usize, 4usize, 6usize);
    let n = 2 * (a as usize + margin) + 1;
    let c = (n / 2) as f64;
    let volume = solid([n, n, floor + h], |p| {
        p.z < floor as f64 || (p.x - c).powi(2) + (p.y - c).powi(2) > a * a
    });
    let probe = volume.index(c as usize, c as usize, floor - 1);
    Analytic {
        name: "well",
        volume,
        params: Params {
            radius: Radius::Voxels(200.0),
            occlusion: Occlusion::Binary,
            step_heuristic: None,
            ..Params::default()
        },
        occlusions: vec![Occlusion::Binary],
        probes: vec![(probe, (a / h as f64).atan().sin().powi(2))],
        formula: "bottom of a cylindrical well, binary: sin²(atan(a/h))",
    }
}

/// The floor centre line of a straight trench of half-width a = 6 and depth h = 12, running
/// along y, all-or-nothing with r = 40 (the grid runs r past the probes along y, so nothing
/// leaves it sooner). A direction ω is blocked iff it meets a wall within r: it clears the walls
/// when |ω_x|/ω_z ≤ a/h, and it meets a wall beyond r when |ω_x| < a/r. On the projected disc the
/// first set is the ellipse x²/s² + y² ≤ 1 with s = sin(atan(a/h)), the second the strip
/// |x| < c = a/r; Ẽ = area(ellipse ∪ strip)/π, with
/// area(strip ∩ disc) = 2(c√(1−c²) + asin c) and area(strip ∩ ellipse) = 2s(u√(1−u²) + asin u),
/// u = c/s (c < s here).
pub fn trench() -> Analytic {
    let (a, h, floor, wall, r) = (6.0f64, 12usize, 3usize, 4usize, 40.0f64);
    let nx = 2 * (a as usize + wall) + 1;
    let ny = 2 * r as usize + 1 + 8;
    let c = (nx / 2) as f64;
    let volume = solid([nx, ny, floor + h], |p| {
        p.z < floor as f64 || (p.x - c).abs() > a
    });
    let s = (a / h as f64).atan().sin();
    let strip = a / r;
    let u = strip / s;
    let ellipse = std::f64::consts::PI * s;
    let strip_disc = 2.0 * (strip * (1.0 - strip * strip).sqrt() + strip.asin());
    let strip_ellipse = 2.0 * s * (u * (1.0 - u * u).sqrt() + u.asin());
    let expected = (ellipse + strip_disc - strip_ellipse) / std::f64::consts::PI;
    let mid = ny / 2;
    let probes = (mid - 2..=mid + 2)
        .map(|j| (volume.index(c as usize, j, floor - 1), expected))
        .collect();
    Analytic {
        name: "trench",
        volume,
        params: Params {
            radius: Radius::Voxels(r),
            occlusion: Occlusion::Binary,
            step_heuristic: None,
            ..Params::default()
        },
        occlusions: vec![Occlusion::Binary],
        probes,
        formula: "floor of a trench, binary, r finite: area(ellipse ∪ strip)/π",
    }
}

/// The inner surface of a closed spherical shell of inner radius R = 12, partial occlusion,
/// r = 2R: the chord at angle θ from the normal is 2R·cosθ ≤ r and L_max = r, so
/// Ẽ = ∫2R·cos²θ / ∫r·cosθ = 4R/(3r) = 2/3. Probes: the six innermost voxels on the axes.
pub fn shell() -> Analytic {
    let (radius, thickness) = (12.0f64, 3.0);
    let r = 2.0 * radius;
    let n = 2 * (radius + thickness) as usize + 7;
    let c = (n / 2) as f64;
    let centre = DVec3::splat(c);
    let volume = solid([n, n, n], |p| {
        let d = p.distance(centre);
        d >= radius && d <= radius + thickness
    });
    let (ci, ri) = (c as usize, radius as usize);
    let probes = [
        [ci, ci, ci - ri],
        [ci, ci, ci + ri],
        [ci - ri, ci, ci],
        [ci + ri, ci, ci],
        [ci, ci - ri, ci],
        [ci, ci + ri, ci],
    ]
    .iter()
    .map(|q| (volume.index(q[0], q[1], q[2]), 4.0 * radius / (3.0 * r)))
    .collect();
    Analytic {
        name: "shell",
        volume,
        params: Params {
            radius: Radius::Voxels(r),
            occlusion: Occlusion::Partial,
            step_heuristic: None,
            ..Params::default()
        },
        occlusions: vec![Occlusion::Partial],
        probes,
        formula: "inside a closed spherical shell, partial, r = 2R: 4R/(3r)",
    }
}

/// The top face of a half-space z ≤ 4 + m_x·x + m_y·y, with the step heuristic: nothing
/// occludes a plane's upper hemisphere, so Ẽ = 1 at every surface voxel (a solid voxel with an
/// empty voxel above), under either occlusion method. What remains is the staircase of the
/// voxelised plane, which the heuristic excuses within 3 voxel widths (see `tests/continuum.rs`
/// for the bound 1 − sin²(atan(1/3)) on what it leaves).
pub fn tilted_plane(name: &'static str, mx: f64, my: f64) -> Analytic {
    // Probes stay r from the sides: there the grid ends, and partial occlusion's L_max with it,
    // which an unbounded plane does not have.
    let (side, r) = (56usize, 12usize);
    let dims = [side, side, (6.0 + side as f64 * (mx + my)) as usize + 4];
    let volume = solid(dims, |p| p.z <= 4.0 + mx * p.x + my * p.y);
    let [nx, ny, nz] = dims;
    let samples = volume.samples();
    let at = |i: usize, j: usize, k: usize| samples.get_f64(i + nx * (j + ny * k)) > 0.0;
    let mut probes = Vec::new();
    for k in 0..nz - 1 {
        for j in r..ny - r {
            for i in r..nx - r {
                if at(i, j, k) && !at(i, j, k + 1) {
                    probes.push((i + nx * (j + ny * k), 1.0));
                }
            }
        }
    }
    Analytic {
        name,
        volume,
        params: Params {
            radius: Radius::Voxels(r as f64),
            occlusion: Occlusion::Partial,
            step_heuristic: Some(StepHeuristic::default()),
            ..Params::default()
        },
        occlusions: vec![Occlusion::Partial, Occlusion::Binary],
        probes,
        formula: "top face of a tilted half-space, heuristic on: 1",
    }
}
