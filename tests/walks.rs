//! Every CPU walk gives the same sums, bit for bit (issue 13): the lockstep walk (portable and,
//! where the CPU has it, AVX2) against the line-by-line walk it replaces, on random volumes and on
//! the cases where the two could part: ties and plateaus, flat voxels, binary occlusion, r shorter
//! than the heuristic window, anisotropic spacing, 32-bit ranks, subsets, lines of one voxel, and
//! directions along axes and diagonals (each dominant axis, so both contiguous and strided lanes).
//!
//! Exact equality is the right test: both walks add the same f64 terms in the same order per
//! voxel, so any difference is a different blocker, not rounding.

mod common;

use common::{random_volume, Rng};
use glam::DVec3;
use proptest::prelude::*;
use vicinity::cpu::sums::Sums;
use vicinity::cpu::sweep::{Sweeper, Walk};
use vicinity::field::Field;
use vicinity::subset::Subset;
use vicinity::volume::{Geometry, Samples};
use vicinity::{Occlusion, Params, Radius, StepHeuristic, Volume};

/// Sums of every walk for the pairs `pairs`; panics naming the first voxel where one differs
/// from the line-by-line walk.
fn assert_walks_agree(name: &str, field: &Field, params: &Params, pairs: &[DVec3]) {
    let resolved = params.resolve(field.spacing).unwrap();
    let run = |walk| {
        let sweeper = Sweeper::with_walk(field, &resolved, walk);
        assert_eq!(sweeper.walk(), walk, "{walk} is supported here");
        let mut sums = Sums::new(field.dims);
        for &w in pairs {
            sweeper.sweep(w, &mut sums);
        }
        sums.into_plain()
    };
    let expected = run(Walk::Scalar);
    assert!(Walk::supported().len() >= 2);
    for walk in Walk::supported().into_iter().skip(1) {
        let got = run(walk);
        for (i, (g, e)) in got.iter().zip(&expected).enumerate() {
            assert!(
                g[0].to_bits() == e[0].to_bits() && g[1].to_bits() == e[1].to_bits(),
                "{name}: {walk} gives {g:?} at voxel {i} of {:?} where the scalar walk gives {e:?} ({params:?}, pairs {pairs:?})",
                field.dims
            );
        }
    }
}

fn params(r: f64, occlusion: Occlusion, step: Option<StepHeuristic>) -> Params {
    Params {
        radius: Radius::Voxels(r),
        occlusion,
        step_heuristic: step,
        ..Params::default()
    }
}

/// Axes, face and body diagonals, and slopes that round half-way, in every dominant axis.
fn special_pairs() -> Vec<DVec3> {
    vec![
        DVec3::X,
        DVec3::Y,
        DVec3::Z,
        DVec3::new(1.0, 1.0, 0.0),
        DVec3::new(1.0, 0.0, -1.0),
        DVec3::new(0.0, 1.0, 1.0),
        DVec3::new(1.0, -1.0, 1.0),
        DVec3::new(2.0, 1.0, 0.0),
        DVec3::new(1.0, 2.0, 0.5),
        DVec3::new(0.3, -0.5, 2.0),
    ]
}

fn volume(dims: [usize; 3], samples: Samples, spacing: [f64; 3]) -> Volume {
    let geometry = Geometry {
        spacing,
        ..Geometry::default()
    };
    Volume::new(dims, samples, geometry).unwrap()
}

fn check_seed(seed: u64) {
    let mut rng = Rng(seed);
    let volume = random_volume(&mut rng, 40, 20_000);
    let mut field = Field::new(&volume).unwrap();
    if rng.chance(0.25) {
        // A subset: only voxels in a value range are needed, inside its crop box.
        let v = volume.samples().to_f64();
        let (lo, hi) = v
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        let cut = lo + (hi - lo) * rng.range(0.3, 0.9);
        field.restrict(Subset::new(&volume, &[[cut, hi]])).unwrap();
    }
    let extent = volume.dims().iter().copied().max().unwrap() as f64;
    let r = if rng.chance(0.25) {
        rng.range(0.5, 4.0)
    } else {
        rng.range(0.5, 2.0 * extent)
    };
    let occlusion = if rng.chance(0.5) {
        Occlusion::Partial
    } else {
        Occlusion::Binary
    };
    let step = match rng.int(0, 3) {
        0 => None,
        1 => Some(StepHeuristic {
            distance: rng.range(0.5, 8.0),
            tangent: rng.range(0.0, 3.0),
        }),
        _ => Some(StepHeuristic::default()),
    };
    let mut pairs: Vec<DVec3> = (0..rng.int(1, 3)).map(|_| rng.direction()).collect();
    let special = special_pairs();
    pairs.push(special[rng.int(0, special.len() - 1)]);
    assert_walks_agree(
        &format!("seed {seed}"),
        &field,
        &params(r, occlusion, step),
        &pairs,
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, failure_persistence: None, ..ProptestConfig::default() })]
    #[test]
    fn every_walk_gives_the_scalar_sums_on_random_volumes(seed in any::<u64>()) {
        check_seed(seed);
    }
}

#[test]
fn plateaus_ties_and_flat_voxels() {
    // Few levels: ties everywhere; a constant block: flat voxels (weight 1 in both senses).
    let dims = [37, 21, 19];
    let n: usize = dims.iter().product();
    let v: Vec<u8> = (0..n)
        .map(|i| {
            let (x, y, z) = (i % 37, i / 37 % 21, i / (37 * 21));
            if (8..20).contains(&x) && (5..15).contains(&y) && (4..12).contains(&z) {
                200
            } else {
                ((x / 5 + y / 3 + z / 4) % 3) as u8 * 40
            }
        })
        .collect();
    let field = Field::new(&volume(dims, Samples::U8(v), [1.0; 3])).unwrap();
    for occlusion in [Occlusion::Partial, Occlusion::Binary] {
        for step in [None, Some(StepHeuristic::default())] {
            for r in [1.0, 2.5, 3.0, 4.0, 9.0, 100.0] {
                assert_walks_agree(
                    "plateaus",
                    &field,
                    &params(r, occlusion, step),
                    &special_pairs(),
                );
            }
        }
    }
}

#[test]
fn radius_shorter_than_the_window_and_wide_windows() {
    let mut rng = Rng(7);
    let dims = [30, 26, 22];
    let n: usize = dims.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.range(0.0, 1.0) as f32).collect();
    let field = Field::new(&volume(dims, Samples::F32(v), [1.0; 3])).unwrap();
    for distance in [1.0, 3.0, 6.0, 12.0] {
        let step = Some(StepHeuristic {
            distance,
            tangent: 1.5,
        });
        for r in [0.5, 1.0, 2.0, 3.0, 5.0, 7.0, 13.0, 40.0] {
            assert_walks_agree(
                "window",
                &field,
                &params(r, Occlusion::Partial, step),
                &special_pairs(),
            );
        }
    }
}

#[test]
fn anisotropic_spacing_and_thirty_two_bit_ranks() {
    // 70 000 distinct f64 values need 32-bit ranks.
    let mut rng = Rng(11);
    let dims = [50, 40, 36];
    let n: usize = dims.iter().product();
    let v: Vec<f64> = (0..n).map(|_| rng.range(-1e6, 1e6)).collect();
    let field = Field::new(&volume(dims, Samples::F64(v), [0.4, 1.0, 2.5])).unwrap();
    assert!(matches!(field.ranks, vicinity::field::Ranks::U32(_)));
    for r in [2.0, 10.0, 60.0] {
        assert_walks_agree(
            "32-bit ranks",
            &field,
            &params(r, Occlusion::Partial, Some(StepHeuristic::default())),
            &special_pairs(),
        );
    }
}

#[test]
fn tiny_and_degenerate_volumes() {
    let mut rng = Rng(3);
    for dims in [
        [1, 1, 1],
        [1, 1, 40],
        [40, 1, 1],
        [1, 33, 1],
        [2, 17, 1],
        [17, 1, 2],
        [3, 3, 3],
        [16, 16, 1],
        [17, 17, 17],
    ] {
        let n: usize = dims.iter().product();
        let v: Vec<i16> = (0..n).map(|_| rng.int(0, 6) as i16 * 100).collect();
        let field = Field::new(&volume(dims, Samples::I16(v), [1.0, 0.7, 1.3])).unwrap();
        for r in [0.5, 3.0, 50.0] {
            for step in [None, Some(StepHeuristic::default())] {
                assert_walks_agree(
                    &format!("{dims:?}"),
                    &field,
                    &params(r, Occlusion::Partial, step),
                    &special_pairs(),
                );
            }
        }
    }
}

#[test]
fn ct_phantom_whole_and_subset() {
    // The synthetic CT phantom: air, soft tissue and bone ranges with smooth normals.
    let volume = vicinity::synthetic::phantom(48);
    let mut field = Field::new(&volume).unwrap();
    let p = params(30.0, Occlusion::Partial, Some(StepHeuristic::default()));
    assert_walks_agree("phantom", &field, &p, &special_pairs());
    field
        .restrict(Subset::new(&volume, &[[300.0, 3000.0]]))
        .unwrap();
    assert_walks_agree("phantom subset", &field, &p, &special_pairs());
}

#[test]
fn sparse_subsets_leave_most_steps_out() {
    // A thin band of values near the top: few needed voxels, so most groups and most steps of
    // a group need no light, and a needed voxel's blockers lie in steps that need none.
    for seed in 0..12u64 {
        let mut rng = Rng(seed ^ 0x5eed);
        let volume = random_volume(&mut rng, 40, 20_000);
        let v = volume.samples().to_f64();
        let (lo, hi) = v
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        let cut = lo + (hi - lo) * rng.range(0.85, 0.99);
        let mut field = Field::new(&volume).unwrap();
        field
            .restrict(Subset::new(&volume, &[[cut, cut + (hi - lo) * 0.01]]))
            .unwrap();
        let r = rng.range(0.5, 40.0);
        let mut pairs: Vec<DVec3> = (0..2).map(|_| rng.direction()).collect();
        pairs.extend([DVec3::X, DVec3::Y, DVec3::Z]);
        assert_walks_agree(
            &format!("sparse seed {seed}"),
            &field,
            &params(r, Occlusion::Partial, Some(StepHeuristic::default())),
            &pairs,
        );
    }
}
