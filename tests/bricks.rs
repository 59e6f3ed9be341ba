//! Bricks with halos: a volume computed brick by brick equals the whole run at every voxel, bit
//! for bit on the CPU (and within 1e-5 on the GPU), for bricks that cut lines at every angle,
//! anisotropic spacing, r larger than a brick, needed subsets and both occlusion methods.

mod common;

use common::{random_volume, Rng};
use vicinity::brick::{compute_bricked, halo, sub_volume, Brick, Placement};
use vicinity::{
    Backend, DirectionSet, Engine, Needed, Occlusion, Params, Radius, RunOptions, StepHeuristic,
    Volume,
};

fn whole(engine: &Engine, volume: &Volume, dirs: &DirectionSet, params: &Params) -> Vec<f32> {
    let options = RunOptions {
        directions: Some(dirs),
        ..Default::default()
    };
    let (light, _) = engine.run(volume, params, options, &mut |_, _| {}).unwrap();
    light.values
}

fn bricked(
    engine: &Engine,
    volume: &Volume,
    dirs: &DirectionSet,
    params: &Params,
    size: [usize; 3],
) -> Vec<f32> {
    let options = RunOptions {
        directions: Some(dirs),
        ..Default::default()
    };
    compute_bricked(engine, volume, params, options, size, &mut |_, _| {})
        .unwrap()
        .values
}

/// Voxel by voxel: bit for bit, or within `tolerance`.
fn assert_same(name: &str, volume: &Volume, got: &[f32], want: &[f32], tolerance: f32) {
    for i in 0..volume.len() {
        let same = if tolerance == 0.0 {
            got[i].to_bits() == want[i].to_bits()
        } else {
            (got[i] - want[i]).abs() <= tolerance
        };
        assert!(
            same,
            "{name}: voxel {:?}: bricked {} vs whole {}",
            volume.coords(i),
            got[i],
            want[i]
        );
    }
}

fn gpu_engine() -> Option<Engine> {
    #[cfg(feature = "gpu")]
    return common::gpu().map(|g| Engine::from_gpu(std::sync::Arc::new(g)));
    #[cfg(not(feature = "gpu"))]
    None
}

#[test]
fn random_volumes_bricked_equal_the_whole_run_at_every_voxel() {
    let mut rng = Rng(0xB81C5);
    let cpu = Engine::cpu();
    let gpu = gpu_engine();
    for case in 0..40 {
        let volume = random_volume(&mut rng, 20, 3000);
        let dims = volume.dims();
        let dirs = DirectionSet::icosphere(if rng.chance(0.5) { 12 } else { 42 }).unwrap();
        let needed = if rng.chance(0.3) {
            let (lo, hi) = volume.samples().range().unwrap();
            let v = lo + (hi - lo) * rng.unit();
            Needed::Values(vec![[v, v]])
        } else {
            Needed::All
        };
        let params = Params {
            // From shorter than a brick to longer than the volume.
            radius: Radius::Voxels(rng.range(0.8, 30.0)),
            step_heuristic: rng.chance(0.7).then(StepHeuristic::default),
            occlusion: if rng.chance(0.3) {
                Occlusion::Binary
            } else {
                Occlusion::Partial
            },
            needed,
            ..Params::default()
        };
        let size = dims.map(|n| rng.int(1, n));
        let name = format!(
            "case {case}: {dims:?} spacing {:?} bricks {size:?} r {:?} {:?}",
            volume.spacing(),
            params.radius,
            params.needed
        );
        let want = whole(&cpu, &volume, &dirs, &params);
        let got = bricked(&cpu, &volume, &dirs, &params, size);
        assert_same(&name, &volume, &got, &want, 0.0);
        if let Some(gpu) = gpu.as_ref().filter(|_| case % 5 == 0) {
            let got = bricked(gpu, &volume, &dirs, &params, size);
            assert_same(&format!("{name} (GPU)"), &volume, &got, &want, 1e-5);
        }
    }
}

/// The planned halo is what exactness needs, and no more along the axes: r = 3 mm on spacing
/// 0.5 × 1 × 2 mm gives ⌈3 / s⌉ = 6, 3 and 2 voxels, and sweeps along x and y reach exactly 6 and
/// 3 voxels, so bricks with one voxel less of halo in x, or in y, get some voxel wrong (which
/// also shows this test can see a halo that is too small). Binary occlusion, because there a
/// blocker at exactly r counts (d_b ≤ r); with partial occlusion it gives L = r = L_max, as no
/// blocker does.
#[test]
fn the_halo_is_r_over_each_spacing_and_one_voxel_less_shows() {
    let mut volume = vicinity::synthetic::phantom(24);
    volume.geometry.spacing = [0.5, 1.0, 2.0];
    let params = Params {
        radius: Radius::Physical(3.0),
        occlusion: Occlusion::Binary,
        ..Params::default()
    };
    let planned = halo(&params, volume.spacing()).unwrap();
    assert_eq!(planned, [6, 3, 2]);
    let dirs = DirectionSet::from_pairs(&[glam::DVec3::X, glam::DVec3::Y, glam::DVec3::Z]).unwrap();
    let cpu = Engine::cpu();
    let want = whole(&cpu, &volume, &dirs, &params);
    let dims = volume.dims();
    let with_halo = |halo: [usize; 3]| -> Vec<f32> {
        let mut out = vec![f32::NAN; volume.len()];
        for brick in Brick::plan(dims, [8, 8, 8], halo).unwrap() {
            let sub = sub_volume(&volume, brick.grown).unwrap();
            let options = RunOptions {
                directions: Some(&dirs),
                ..Default::default()
            };
            let (core, _) = cpu
                .run_brick(
                    &sub,
                    &brick.placement(dims),
                    &params,
                    options,
                    &mut |_, _| {},
                )
                .unwrap();
            vicinity::brick::paste_box(&core, &mut out, dims, brick.core);
        }
        out
    };
    assert_same("planned halo", &volume, &with_halo(planned), &want, 0.0);
    for short in [[5, 3, 2], [6, 2, 2]] {
        let got = with_halo(short);
        let wrong = got
            .iter()
            .zip(&want)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert!(wrong > 0, "a halo of {short:?} changed no voxel");
    }
}

#[test]
fn cthead_from_shared_data_bricked_equals_the_whole_run() {
    let Some(head) = common::shared_volume("cthead.nrrd") else {
        return;
    };
    let dirs = DirectionSet::icosphere(12).unwrap();
    let cpu = Engine::cpu();
    for needed in [Needed::All, Needed::Values(vec![[1500.0, 1500.0]])] {
        let params = Params {
            backend: Backend::Cpu,
            needed,
            ..Params::default()
        };
        let want = whole(&cpu, &head, &dirs, &params);
        // r = 100 voxels, longer than every brick: 3 × 3 × 2 bricks.
        let got = bricked(&cpu, &head, &dirs, &params, [100, 100, 60]);
        assert_same(
            &format!("cthead {:?}", params.needed),
            &head,
            &got,
            &want,
            0.0,
        );
    }
}

#[test]
fn a_brick_that_does_not_fit_its_grid_is_refused() {
    let volume = vicinity::synthetic::phantom(8);
    let placement = Placement {
        offset: [4, 0, 0],
        whole: [10, 8, 8],
        core: [[0, 7], [0, 7], [0, 7]],
    };
    let err = Engine::cpu()
        .run_brick(
            &volume,
            &placement,
            &Params::default(),
            RunOptions::default(),
            &mut |_, _| {},
        )
        .unwrap_err();
    assert!(err.to_string().contains("does not fit"), "{err}");
}
