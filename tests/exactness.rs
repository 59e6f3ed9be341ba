//! The sweep equals the brute-force oracle at every voxel (issue: CPU engine, "Exactness").
//!
//! Tolerance 1e-6: both evaluate the cosines and sums in f64 and differ only in summation order
//! (relative error ~1e-16 per term); Ẽ is stored as f32 (half an ulp ≤ 6e-8).

mod common;

use common::{random_volume, Rng};
use proptest::prelude::*;
use vicinity::cpu::oracle::Oracle;
use vicinity::field::Field;
use vicinity::{DirectionSet, Occlusion, Params, Radius, StepHeuristic};

fn check_seed(seed: u64) -> Result<(), String> {
    let mut rng = Rng(seed);
    let volume = random_volume(&mut rng, 40, 12_000);
    let mut pairs: Vec<_> = (0..rng.int(1, 4)).map(|_| rng.direction()).collect();
    if rng.chance(0.3) {
        // Axis and diagonal directions: rounding ties in the line tables.
        let special = [
            glam::DVec3::X,
            glam::DVec3::Y,
            glam::DVec3::Z,
            glam::DVec3::new(1.0, 1.0, 0.0),
            glam::DVec3::new(1.0, -1.0, 1.0),
            glam::DVec3::new(2.0, 1.0, 0.0),
        ];
        pairs.push(special[rng.int(0, special.len() - 1)]);
    }
    let directions = DirectionSet::from_pairs(&pairs).unwrap();
    let extent = volume.dims().iter().copied().max().unwrap() as f64;
    let params = Params {
        radius: Radius::Voxels(if rng.chance(0.2) {
            rng.range(0.5, 1.5)
        } else {
            rng.range(0.5, 2.0 * extent)
        }),
        occlusion: if rng.chance(0.5) {
            Occlusion::Partial
        } else {
            Occlusion::Binary
        },
        step_heuristic: match rng.int(0, 3) {
            0 => None,
            1 => Some(StepHeuristic {
                distance: rng.range(0.5, 6.0),
                tangent: rng.range(0.0, 3.0),
            }),
            _ => Some(StepHeuristic::default()),
        },
        backend: vicinity::Backend::Cpu,
        ..Params::default()
    };
    let (light, _) =
        vicinity::compute_with_directions(&volume, &directions, &params, &mut |_, _| {})
            .map_err(|e| e.to_string())?;
    let field = Field::new(&volume).unwrap();
    let oracle = Oracle::new(&volume, &field, &directions, &params).unwrap();
    let expected = oracle.light_volume();
    for (i, (&got, &want)) in light.values.iter().zip(&expected).enumerate() {
        if !(0.0..=1.0).contains(&got) || (got as f64 - want).abs() > 1e-6 {
            return Err(format!(
                "seed {seed}: voxel {:?} of {:?} (spacing {:?}, {:?}): sweep {got}, oracle {want}",
                volume.coords(i),
                volume.dims(),
                volume.spacing(),
                params
            ));
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, failure_persistence: None, ..ProptestConfig::default() })]
    #[test]
    fn sweep_equals_oracle_on_random_volumes(seed in any::<u64>()) {
        if let Err(message) = check_seed(seed) {
            prop_assert!(false, "{}", message);
        }
    }
}
