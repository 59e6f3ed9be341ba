//! Extreme shapes, spacings and values: the sweep equals the oracle, Ẽ stays in [0, 1], and no
//! backend panics or produces NaN. (The full stiff-case suite with documented behaviour per case
//! is issue #6; these are the cases the engine must already survive.)

mod common;

use common::Rng;
use vicinity::cpu::oracle::Oracle;
use vicinity::field::Field;
use vicinity::{Backend, DirectionSet, Geometry, Params, Radius, Samples, StepHeuristic, Volume};

fn check(name: &str, volume: &Volume, params: &Params) {
    let dirs = DirectionSet::icosphere(162).unwrap();
    let cpu = Params {
        backend: Backend::Cpu,
        ..params.clone()
    };
    let (light, _) =
        vicinity::compute_with_directions(volume, &dirs, &cpu, &mut |_, _| {}).unwrap();
    let field = Field::new(volume).unwrap();
    let oracle = Oracle::new(volume, &field, &dirs, &cpu)
        .unwrap()
        .light_volume();
    for (i, (&got, &want)) in light.values.iter().zip(&oracle).enumerate() {
        assert!((0.0..=1.0).contains(&got), "{name}: voxel {i} = {got}");
        assert!(
            (got as f64 - want).abs() <= 1e-6,
            "{name}: voxel {:?}: sweep {got}, oracle {want}",
            volume.coords(i)
        );
    }
}

fn noise(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng(seed);
    (0..n).map(|_| rng.int(0, 4) as f32).collect()
}

#[test]
fn degenerate_and_elongated_shapes() {
    for dims in [
        [1, 1, 1],
        [2, 2, 2],
        [1, 1, 40],
        [40, 1, 1],
        [1, 40, 1],
        [4096, 2, 2],
        [3, 1, 200],
    ] {
        let n = dims.iter().product();
        let v = Volume::from_samples(dims, Samples::F32(noise(n, n as u64))).unwrap();
        for r in [0.5, 3.0, 1e4] {
            check(
                &format!("{dims:?} r={r}"),
                &v,
                &Params {
                    radius: Radius::Voxels(r),
                    ..Params::default()
                },
            );
        }
    }
}

#[test]
fn spacing_from_1e_minus_3_to_1e3_and_strongly_anisotropic() {
    let dims = [12, 10, 9];
    for spacing in [[1e-3; 3], [1e3; 3], [0.3, 0.3, 5.0], [1e-3, 1.0, 1e3]] {
        let v = Volume::new(
            dims,
            Samples::F32(noise(1080, 7)),
            Geometry {
                spacing,
                ..Geometry::default()
            },
        )
        .unwrap();
        for h in [None, Some(StepHeuristic::default())] {
            check(
                &format!("spacing {spacing:?}"),
                &v,
                &Params {
                    radius: Radius::Voxels(20.0),
                    step_heuristic: h,
                    ..Params::default()
                },
            );
        }
    }
}

#[test]
fn values_at_the_limits_of_their_types() {
    let dims = [7, 6, 5];
    let n = 210;
    let pick = |k: usize, lo: f64, hi: f64| if (k * 7919) % 3 == 0 { lo } else { hi };
    let cases: Vec<(&str, Samples)> = vec![
        (
            "u16 65535",
            Samples::U16((0..n).map(|k| pick(k, 0.0, 65535.0) as u16).collect()),
        ),
        (
            "i16 -32768",
            Samples::I16((0..n).map(|k| pick(k, -32768.0, 32767.0) as i16).collect()),
        ),
        (
            "f32 1e-30",
            Samples::F32((0..n).map(|k| pick(k, 0.0, 1e-30) as f32).collect()),
        ),
        (
            "f32 1e30",
            Samples::F32((0..n).map(|k| pick(k, -1e30, 1e30) as f32).collect()),
        ),
        (
            "f32 subnormal",
            Samples::F32(
                (0..n)
                    .map(|k| if k % 3 == 0 { 1e-45 } else { 0.0 })
                    .collect(),
            ),
        ),
        (
            "f64 max",
            Samples::F64((0..n).map(|k| pick(k, -f64::MAX, f64::MAX)).collect()),
        ),
        (
            "u32 distinct",
            Samples::U32(
                (0..n as u32)
                    .map(|k| k.wrapping_mul(2_654_435_761))
                    .collect(),
            ),
        ),
    ];
    for (name, samples) in cases {
        let v = Volume::from_samples(dims, samples).unwrap();
        for n in Field::new(&v).unwrap().normals {
            assert!(n.iter().all(|c| c.is_finite()), "{name}: normal {n:?}");
        }
        check(
            name,
            &v,
            &Params {
                radius: Radius::Voxels(10.0),
                ..Params::default()
            },
        );
    }
}

#[test]
fn plateaus_checkerboards_and_constant_volumes() {
    let dims = [9, 8, 7];
    let board: Vec<u8> = (0..504)
        .map(|i| (((i % 9) + (i / 9 % 8) + (i / 72)) % 2) as u8)
        .collect();
    let constant = vec![5u8; 504];
    for (name, v) in [("checkerboard", board), ("constant", constant)] {
        let vol = Volume::from_samples(dims, Samples::U8(v)).unwrap();
        for occlusion in [vicinity::Occlusion::Partial, vicinity::Occlusion::Binary] {
            check(
                name,
                &vol,
                &Params {
                    radius: Radius::Voxels(6.0),
                    occlusion,
                    ..Params::default()
                },
            );
        }
    }
}
