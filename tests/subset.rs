//! Leaving out what a scene does not need: every needed voxel equals the full run exactly, on the
//! CPU and the GPU; the needed set contains every corner a trilinear lookup of a shown value
//! touches; voxels not computed hold 1; the counts add up.

mod common;

use common::{random_volume, Rng};
use vicinity::subset::Subset;
use vicinity::{Backend, DirectionSet, Needed, Params, Radius, StepHeuristic, Volume};

fn run(volume: &Volume, dirs: &DirectionSet, params: &Params) -> (Vec<f32>, vicinity::RunStats) {
    let (light, stats) =
        vicinity::compute_with_directions(volume, dirs, params, &mut |_, _| {}).unwrap();
    (light.values, stats)
}

/// Full run and restricted run of each backend; needed voxels must agree bit for bit, the rest
/// must hold 1.
fn check(name: &str, volume: &Volume, dirs: &DirectionSet, params: &Params, ranges: &[[f64; 2]]) {
    let (full, _) = run(volume, dirs, params);
    let restricted = Params {
        needed: Needed::Values(ranges.to_vec()),
        ..params.clone()
    };
    let (part, stats) = run(volume, dirs, &restricted);
    let subset = Subset::new(volume, ranges);
    let sub = stats
        .subset
        .expect("restricted runs report what they computed");
    assert_eq!(sub.computed, subset.computed, "{name}");
    assert_eq!(sub.computed + sub.skipped, volume.len(), "{name}");
    for i in 0..volume.len() {
        if subset.needed[i] {
            assert_eq!(
                part[i].to_bits(),
                full[i].to_bits(),
                "{name} {:?}: voxel {:?} {} vs full {}",
                params.backend,
                volume.coords(i),
                part[i],
                full[i]
            );
        } else {
            assert_eq!(
                part[i],
                1.0,
                "{name}: voxel {:?} not needed",
                volume.coords(i)
            );
        }
    }
}

fn random_ranges(rng: &mut Rng, volume: &Volume) -> Vec<[f64; 2]> {
    let (lo, hi) = volume.samples().range().unwrap();
    let pick = |rng: &mut Rng| lo + (hi - lo) * rng.unit();
    (0..rng.int(1, 3))
        .map(|_| {
            if rng.chance(0.5) {
                let v = pick(rng);
                [v, v]
            } else {
                let (a, b) = (pick(rng), pick(rng));
                [a.min(b), a.max(b)]
            }
        })
        .collect()
}

/// Whether the GPU backend can run here (with CI=true a missing adapter fails the test).
fn gpu_available() -> bool {
    #[cfg(feature = "gpu")]
    return common::gpu().is_some();
    #[cfg(not(feature = "gpu"))]
    false
}

#[test]
fn random_volumes_and_ranges_match_the_full_run_on_every_needed_voxel() {
    let mut rng = Rng(0x5EB5E7);
    let gpu = gpu_available();
    for case in 0..40 {
        let volume = random_volume(&mut rng, 18, 2500);
        let ranges = random_ranges(&mut rng, &volume);
        let dirs = DirectionSet::icosphere(if rng.chance(0.5) { 12 } else { 42 }).unwrap();
        let params = Params {
            radius: Radius::Voxels(rng.range(1.0, 30.0)),
            step_heuristic: rng.chance(0.7).then(StepHeuristic::default),
            occlusion: if rng.chance(0.3) {
                vicinity::Occlusion::Binary
            } else {
                vicinity::Occlusion::Partial
            },
            backend: Backend::Cpu,
            ..Params::default()
        };
        let name = format!("case {case} {:?} {ranges:?}", volume.dims());
        check(&name, &volume, &dirs, &params, &ranges);
        if gpu && case % 4 == 0 {
            let params = Params {
                backend: Backend::Gpu,
                ..params
            };
            check(&name, &volume, &dirs, &params, &ranges);
        }
    }
}

#[test]
fn the_real_ct_head_at_skin_and_bone_matches_the_full_run() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/headsq.nrrd");
    let head = vicinity::io::read(&path).unwrap();
    let dirs = DirectionSet::icosphere(42).unwrap();
    let mut backends = vec![Backend::Cpu];
    if gpu_available() {
        backends.push(Backend::Gpu);
    }
    for backend in backends {
        let params = Params {
            backend,
            radius: Radius::Voxels(40.0),
            ..Params::default()
        };
        // headsq: skin ≈ 500, bone ≈ 1150 (data/NOTICE.md); and both at once.
        for ranges in [
            vec![[500.0, 500.0]],
            vec![[1150.0, 1150.0]],
            vec![[500.0, 500.0], [1150.0, 1150.0]],
        ] {
            check(
                &format!("headsq {ranges:?}"),
                &head,
                &dirs,
                &params,
                &ranges,
            );
        }
    }
}

#[test]
fn cthead_bone_and_skin_from_shared_data_when_present_on_cpu_and_gpu() {
    let Some(head) = common::shared_volume("cthead.nrrd") else {
        return;
    };
    let dirs = DirectionSet::icosphere(12).unwrap();
    let mut backends = vec![Backend::Cpu];
    if gpu_available() {
        backends.push(Backend::Gpu);
    }
    for backend in backends {
        let params = Params {
            backend,
            ..Params::default()
        };
        for iso in [600.0, 1500.0] {
            check(
                &format!("cthead iso {iso}"),
                &head,
                &dirs,
                &params,
                &[[iso, iso]],
            );
        }
    }
}

/// Trilinear value at a point of the grid (index coordinates).
fn trilinear(volume: &Volume, p: [f64; 3]) -> (f64, Vec<usize>) {
    let d = volume.dims();
    let mut value = 0.0;
    let mut corners = Vec::new();
    let base: [usize; 3] = std::array::from_fn(|a| (p[a].floor() as usize).min(d[a] - 1));
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let q = [base[0] + dx, base[1] + dy, base[2] + dz];
                if q.iter().zip(&d).any(|(&c, &n)| c >= n) {
                    continue;
                }
                let w: f64 = (0..3)
                    .map(|a| {
                        let f = p[a] - base[a] as f64;
                        if q[a] == base[a] {
                            1.0 - f
                        } else {
                            f
                        }
                    })
                    .product();
                let i = volume.index(q[0], q[1], q[2]);
                value += w * volume.samples().get_f64(i);
                if w > 0.0 {
                    corners.push(i);
                }
            }
        }
    }
    (value, corners)
}

#[test]
fn every_corner_of_a_shown_sample_is_needed() {
    // Sample points at random; where the interpolated value lies in a range, every corner that
    // weighs in must be needed — the property a renderer relies on.
    let mut rng = Rng(77);
    for _ in 0..60 {
        let volume = random_volume(&mut rng, 12, 1500);
        let ranges = random_ranges(&mut rng, &volume);
        let subset = Subset::new(&volume, &ranges);
        let d = volume.dims();
        for _ in 0..3000 {
            let p: [f64; 3] = std::array::from_fn(|a| rng.range(0.0, (d[a] - 1) as f64));
            let (v, corners) = trilinear(&volume, p);
            if ranges.iter().any(|&[lo, hi]| lo <= v && v <= hi) {
                for i in corners {
                    assert!(subset.needed[i], "{p:?} value {v} in {ranges:?}");
                }
            }
        }
        assert_eq!(
            subset.computed,
            subset.needed.iter().filter(|&&n| n).count()
        );
        // The box holds every voxel at or above the lowest needed value.
        if let Some(lowest) = subset.lowest {
            for i in 0..volume.len() {
                if volume.samples().get_f64(i) >= lowest {
                    let q = volume.coords(i);
                    for (c, [lo, hi]) in q.iter().zip(subset.bounds) {
                        assert!(lo <= *c && *c <= hi);
                    }
                }
            }
        }
    }
}

#[test]
fn values_beyond_the_volume_need_nothing_and_leave_every_voxel_at_one() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/headsq.nrrd");
    let head = vicinity::io::read(&path).unwrap();
    let params = Params {
        backend: Backend::Cpu,
        directions: 12,
        needed: Needed::Values(vec![[1e6, 2e6]]),
        ..Params::default()
    };
    let mut backends = vec![Backend::Cpu];
    if gpu_available() {
        backends.push(Backend::Gpu);
    }
    for backend in backends {
        let params = Params {
            backend,
            ..params.clone()
        };
        let (light, stats) =
            vicinity::compute_with_progress(&head, &params, &mut |_, _| {}).unwrap();
        assert!(light.values.iter().all(|&v| v == 1.0), "{backend:?}");
        let sub = stats.subset.unwrap();
        assert_eq!((sub.computed, sub.box_voxels, sub.lowest), (0, 0, None));
    }
    // Bad ranges are refused.
    for bad in [vec![], vec![[2.0, 1.0]], vec![[f64::NAN, 1.0]]] {
        let params = Params {
            needed: Needed::Values(bad.clone()),
            ..params.clone()
        };
        assert!(vicinity::compute(&head, &params).is_err(), "{bad:?}");
    }
}

#[cfg(feature = "gpu")]
#[test]
fn specialised_and_generic_gpu_kernels_agree_bit_for_bit() {
    use vicinity::field::Field;
    use vicinity::gpu::{compute_values, Gpu, GpuOptions};
    if !gpu_available() {
        return;
    }
    let gpu = Gpu::new(false).unwrap();
    let mut rng = Rng(0x6E6E);
    for case in 0..6 {
        let volume = random_volume(&mut rng, 16, 2000);
        let dirs = DirectionSet::icosphere(42).unwrap();
        let params = Params {
            radius: Radius::Voxels(rng.range(2.0, 20.0)),
            step_heuristic: (case % 2 == 0).then(StepHeuristic::default),
            occlusion: if case % 3 == 0 {
                vicinity::Occlusion::Binary
            } else {
                vicinity::Occlusion::Partial
            },
            ..Params::default()
        };
        let mut field = Field::new(&volume).unwrap();
        if case >= 3 {
            field
                .restrict(Subset::new(&volume, &random_ranges(&mut rng, &volume)))
                .unwrap();
        }
        let resolved = params.resolve(field.spacing).unwrap();
        let run = |generic| {
            let options = GpuOptions {
                generic,
                ..GpuOptions::default()
            };
            compute_values(&gpu, &field, &dirs, &resolved, options)
                .unwrap()
                .0
        };
        let (fixed, generic) = (run(false), run(true));
        assert!(
            fixed
                .iter()
                .zip(&generic)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "case {case}"
        );
    }
}
