//! Direction shards: the sums of shards that split a direction set, added in any order, equal
//! the whole run's within 1e-12 (relative; f64 summation order is all that differs), on the CPU;
//! GPU shards give the CPU's light within 1e-5. Bad shard requests are refused.

mod common;

use common::{random_volume, Rng};
use vicinity::cpu::finalize::ratio;
use vicinity::{DirectionSet, Engine, Needed, Occlusion, Params, Radius, RunOptions, Volume};

fn sums(engine: &Engine, volume: &Volume, dirs: &DirectionSet, params: &Params) -> Vec<[f64; 2]> {
    let options = RunOptions {
        directions: Some(dirs),
        ..Default::default()
    };
    engine
        .run_sums(volume, params, options, &mut |_, _| {})
        .unwrap()
        .0
}

/// The shards' sums added in the order `order` gives.
fn merged(
    engine: &Engine,
    volume: &Volume,
    dirs: &DirectionSet,
    params: &Params,
    count: usize,
    order: &[usize],
) -> Vec<[f64; 2]> {
    let parts: Vec<_> = (0..count)
        .map(|i| sums(engine, volume, &dirs.shard(i, count).unwrap(), params))
        .collect();
    let mut total = vec![[0.0; 2]; volume.len()];
    for &i in order {
        for (t, p) in total.iter_mut().zip(&parts[i]) {
            t[0] += p[0];
            t[1] += p[1];
        }
    }
    total
}

#[test]
fn shards_in_any_order_add_up_to_the_whole_run() {
    let mut rng = Rng(0x5A4D5);
    let cpu = Engine::cpu();
    for case in 0..25 {
        let volume = random_volume(&mut rng, 16, 2000);
        let dirs = DirectionSet::icosphere(if rng.chance(0.5) { 42 } else { 162 }).unwrap();
        let params = Params {
            radius: Radius::Voxels(rng.range(1.0, 20.0)),
            occlusion: if rng.chance(0.3) {
                Occlusion::Binary
            } else {
                Occlusion::Partial
            },
            needed: if rng.chance(0.3) {
                let (lo, hi) = volume.samples().range().unwrap();
                Needed::Values(vec![[lo, lo + (hi - lo) * rng.unit()]])
            } else {
                Needed::All
            },
            ..Params::default()
        };
        let whole = sums(&cpu, &volume, &dirs, &params);
        let count = rng.int(1, dirs.pairs().len().min(9));
        // A shuffled order of the shards.
        let mut order: Vec<usize> = (0..count).collect();
        for i in (1..count).rev() {
            order.swap(i, rng.int(0, i));
        }
        let total = merged(&cpu, &volume, &dirs, &params, count, &order);
        for (i, (t, w)) in total.iter().zip(&whole).enumerate() {
            for k in 0..2 {
                let scale = w[k].abs().max(1e-300);
                assert!(
                    (t[k] - w[k]).abs() <= 1e-12 * scale,
                    "case {case}, {count} shards {order:?}: voxel {:?} sum {k}: {} vs whole {}",
                    volume.coords(i),
                    t[k],
                    w[k]
                );
            }
            let (a, b) = (ratio(*t), ratio(*w));
            assert!((a - b).abs() <= 1e-6, "case {case}: Ẽ {a} vs {b}");
        }
    }
}

#[test]
fn gpu_shards_give_the_cpu_light() {
    #[cfg(feature = "gpu")]
    {
        let Some(gpu) = common::gpu() else { return };
        let gpu = Engine::from_gpu(std::sync::Arc::new(gpu));
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/headsq.nrrd");
        let head = vicinity::io::read(&path).unwrap();
        let dirs = DirectionSet::icosphere(42).unwrap();
        let params = Params {
            radius: Radius::Voxels(20.0),
            ..Params::default()
        };
        let cpu = sums(&Engine::cpu(), &head, &dirs, &params);
        let total = merged(&gpu, &head, &dirs, &params, 3, &[2, 0, 1]);
        for (i, (t, w)) in total.iter().zip(&cpu).enumerate() {
            let (a, b) = (ratio(*t), ratio(*w));
            assert!(
                (a - b).abs() <= 1e-5,
                "voxel {:?}: GPU shards {a} vs CPU {b}",
                head.coords(i)
            );
        }
    }
}

#[test]
fn shard_requests_out_of_range_are_refused() {
    let dirs = DirectionSet::icosphere(12).unwrap();
    assert_eq!(dirs.pairs().len(), 6);
    for (i, n) in [(0, 0), (3, 3), (0, 7)] {
        let err = dirs.shard(i, n).unwrap_err().to_string();
        assert!(err.contains(&format!("shard {i}/{n}")), "{err}");
    }
    // Every pair once, in order.
    let joined: Vec<_> = (0..4)
        .flat_map(|i| dirs.shard(i, 4).unwrap().pairs().to_vec())
        .collect();
    assert_eq!(joined, dirs.pairs());
}

/// A brick's sums (`Engine::run_brick_sums`) are the whole run's sums at its core, bit for bit
/// (the same sweeps in the same order), for random volumes, bricks, radii and direction shards;
/// so parts of bricks times shards add up to the whole run as shards do.
#[test]
fn a_bricks_sums_are_the_whole_runs_at_its_core() {
    use vicinity::brick::{copy_box, halo, sub_volume, Brick};
    let mut rng = Rng(0xB51C);
    let cpu = Engine::cpu();
    for case in 0..20 {
        let volume = random_volume(&mut rng, 18, 2500);
        let set = DirectionSet::icosphere(42).unwrap();
        let count = rng.int(1, 4);
        let index = rng.int(0, count - 1);
        let dirs = set.shard(index, count).unwrap();
        let params = Params {
            radius: Radius::Voxels(rng.range(1.0, 12.0)),
            ..Params::default()
        };
        let whole = sums(&cpu, &volume, &dirs, &params);
        let dims = volume.dims();
        let size = dims.map(|n| rng.int(1, n));
        let plan = Brick::plan(dims, size, halo(&params, volume.spacing()).unwrap()).unwrap();
        for b in &plan {
            let sub = sub_volume(&volume, b.grown).unwrap();
            let options = RunOptions {
                directions: Some(&dirs),
                ..Default::default()
            };
            let (core, _) = cpu
                .run_brick_sums(&sub, &b.placement(dims), &params, options, &mut |_, _| {})
                .unwrap();
            assert!(
                core == copy_box(&whole, dims, b.core),
                "case {case}: {dims:?} brick {b:?} of size {size:?}"
            );
        }
    }
}
