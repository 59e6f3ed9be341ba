//! Continuum checks: scenes whose Ẽ is known in closed form, with the expected value and its
//! tolerance derived here from the geometry, not fitted to the output.

use glam::DVec3;
use vicinity::synthetic::solid;
use vicinity::{DirectionSet, Occlusion, Params, Radius, Volume};

fn light_at(volume: &Volume, params: &Params, q: [usize; 3]) -> f64 {
    let light = vicinity::compute(volume, params).unwrap();
    light.values[volume.index(q[0], q[1], q[2])] as f64
}

/// Σ c over the directions within `alpha` of +z, over Σ c of the upper hemisphere: the discrete
/// version of sin²α for the same direction set, so sampling error cancels out of the comparison.
fn cone_fraction(directions: &DirectionSet, alpha: f64) -> f64 {
    let (mut inside, mut total) = (0.0, 0.0);
    for w in directions.all() {
        if w.z > 0.0 {
            total += w.z;
            if w.z.acos() < alpha {
                inside += w.z;
            }
        }
    }
    inside / total
}

/// All-or-nothing at the bottom centre of a cylindrical well of radius a and depth h: light
/// arrives only within the cone of half-angle atan(a/h) once r reaches the rim, so Ẽ → sin²α.
///
/// Tolerance: the discrete line's voxels stay within √2/2 voxel of the ray across it, so a ray
/// escapes when it clears the rim by more than that and is caught when it misses by more; Ẽ must
/// lie between the cone fractions for atan((a ∓ √2/2)/h) over the same 2562 directions.
#[test]
fn cylindrical_well_bottom_tends_to_sin2_alpha() {
    let (a, h, floor, margin) = (12.0f64, 24usize, 4usize, 6usize);
    let n = 2 * (a as usize + margin) + 1;
    let c = (n / 2) as f64;
    let dims = [n, n, floor + h];
    let volume = solid(dims, |p| {
        p.z < floor as f64 || (p.x - c).powi(2) + (p.y - c).powi(2) > a * a
    });
    let params = Params {
        directions: 2562,
        radius: Radius::Voxels(200.0),
        occlusion: Occlusion::Binary,
        step_heuristic: None,
        backend: vicinity::Backend::Cpu,
        ..Params::default()
    };
    let e = light_at(&volume, &params, [c as usize, c as usize, floor - 1]);
    let dirs = DirectionSet::icosphere(2562).unwrap();
    let slack = std::f64::consts::FRAC_1_SQRT_2;
    let lo = cone_fraction(&dirs, ((a - slack) / h as f64).atan());
    let hi = cone_fraction(&dirs, ((a + slack) / h as f64).atan());
    let continuum = (a / h as f64).atan().sin().powi(2);
    eprintln!("well: Ẽ = {e:.4}, bounds [{lo:.4}, {hi:.4}], continuum sin²α = {continuum:.4}");
    assert!((lo..=hi).contains(&e), "Ẽ = {e} outside [{lo}, {hi}]");
    // The closed form itself sits inside the same bounds: the bound is about the scene, not slack.
    assert!((lo..=hi).contains(&continuum));
}

/// Partial occlusion on the inner surface of a closed spherical shell of inner radius R, with
/// r ≥ 2R: the chord at angle θ from the normal is 2R·cosθ ≤ r and L_max = r, so
/// Ẽ = ∫2R·cos²θ / ∫r·cosθ = 4R/(3r).
///
/// The discrete counterpart over the same directions, Σ 2R·c_i² / Σ r·c_i, removes sampling
/// error. Tolerance: each chord is measured to the first voxel centre at or beyond R, a whole
/// number of steps λ ≤ √3 along a line whose voxels stray up to √2/2 across the ray; so each L_i is
/// within (√3 + √2/2) voxels of 2R·cosθ_i and Ẽ within (√3 + √2/2)/r of the discrete value.
#[test]
fn closed_spherical_shell_gives_4r_over_3r() {
    let (radius, thickness) = (12.0f64, 3.0);
    let r = 2.0 * radius;
    let n = 56;
    let c = (n / 2) as f64;
    let center = DVec3::splat(c);
    let volume = solid([n, n, n], |p| {
        let d = p.distance(center);
        d >= radius && d <= radius + thickness
    });
    let params = Params {
        directions: 642,
        radius: Radius::Voxels(r),
        occlusion: Occlusion::Partial,
        step_heuristic: None,
        backend: vicinity::Backend::Cpu,
        ..Params::default()
    };
    // The innermost shell voxel below the centre: its centre lies on the inner sphere.
    let probe = [c as usize, c as usize, (c - radius) as usize];
    let e = light_at(&volume, &params, probe);
    let dirs = DirectionSet::icosphere(642).unwrap();
    let (mut num, mut den) = (0.0, 0.0);
    for w in dirs.all().into_iter().filter(|w| w.z > 0.0) {
        num += 2.0 * radius * w.z * w.z;
        den += r * w.z;
    }
    let discrete = num / den;
    let continuum = 4.0 * radius / (3.0 * r);
    let tol = (3f64.sqrt() + std::f64::consts::FRAC_1_SQRT_2) / r;
    eprintln!(
        "shell: Ẽ = {e:.4}, discrete {discrete:.4} ± {tol:.4}, continuum 4R/(3r) = {continuum:.4}"
    );
    assert!(
        (e - discrete).abs() <= tol,
        "Ẽ = {e}, expected {discrete} ± {tol}"
    );
}

/// The top of a gently tilted half-space: over a plane nothing occludes, so the continuum Ẽ is 1.
/// Voxelised, the plane is a staircase and each step shadows the voxels just below it (the
/// paper's Fig. 6): without the heuristic Ẽ dips in bands, one per step; with it, the steps are
/// excused and Ẽ stays close to 1.
#[test]
fn tilted_half_space_is_lit_with_the_heuristic_and_banded_without() {
    let slope = 1.0 / 6.0;
    let dims = [48, 12, 24];
    let volume = solid(dims, |p| p.z <= 8.0 + slope * p.x);
    // Top voxel of each column, away from the borders where lines leave the volume early.
    let probes: Vec<[usize; 3]> = (12..36)
        .map(|i| [i, 6, (8.0 + slope * i as f64).floor() as usize])
        .collect();
    let run = |heuristic| {
        let params = Params {
            directions: 642,
            radius: Radius::Voxels(16.0),
            step_heuristic: heuristic,
            backend: vicinity::Backend::Cpu,
            ..Params::default()
        };
        let light = vicinity::compute(&volume, &params).unwrap();
        probes
            .iter()
            .map(|q| light.values[volume.index(q[0], q[1], q[2])] as f64)
            .collect::<Vec<f64>>()
    };
    let with = run(Some(vicinity::StepHeuristic::default()));
    let without = run(None);
    let stats = |v: &[f64]| {
        let min = v.iter().copied().fold(1.0, f64::min);
        let max = v.iter().copied().fold(0.0, f64::max);
        (min, max, v.iter().sum::<f64>() / v.len() as f64)
    };
    let (wmin, wmax, wmean) = stats(&with);
    let (nmin, nmax, nmean) = stats(&without);
    eprintln!("tilted, heuristic on: min {wmin:.4} max {wmax:.4} mean {wmean:.4}; off: min {nmin:.4} max {nmax:.4} mean {nmean:.4}");
    // With the heuristic every voxel within 3w is excused, and a staircase voxel further away
    // rises at most one voxel above the plane, so only directions within atan(1/3) of the tangent
    // plane can still be blocked: at most sin²(atan(1/3)) = 0.1 of the cosine-weighted light.
    let bound = 1.0 - (1.0f64 / 3.0).atan().sin().powi(2);
    assert!(wmin >= bound, "heuristic on: min Ẽ {wmin} < {bound}");
    // Without it the dips are bands: they recur with the staircase's period 1/slope = 6 voxels,
    // and the darkest probe of every period sits at the same phase.
    let period = 6;
    let phase = |v: &[f64], start: usize| {
        (0..period)
            .min_by(|&a, &b| v[start + a].total_cmp(&v[start + b]))
            .unwrap()
    };
    let phases: Vec<usize> = (0..without.len() / period)
        .map(|p| phase(&without, p * period))
        .collect();
    assert!(
        phases.iter().all(|&p| p == phases[0]),
        "no banding: {without:?}"
    );
    assert!(nmean < wmean - 0.1 && nmax - nmin > 0.2, "off: {without:?}");
}
