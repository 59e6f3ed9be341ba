//! Criterion benches of the CPU sweep and the brute-force oracle on the synthetic CT phantom.
//! `cargo bench` measures; `vicinity bench` prints the table quoted in docs/performance.md.

use criterion::{criterion_group, criterion_main, Criterion};
use vicinity::bench::{seconds_per_sweep, spread_pairs};
use vicinity::cpu::oracle::Oracle;
use vicinity::field::Field;
use vicinity::{DirectionSet, Params, Radius};

fn sweeps(c: &mut Criterion) {
    let volume = vicinity::synthetic::phantom(96);
    let field = Field::new(&volume).unwrap();
    let pairs = spread_pairs(4);
    let mut group = c.benchmark_group("sweep_phantom96");
    group.sample_size(10);
    for r in [8.0, 100.0, 200.0] {
        let params = Params {
            radius: Radius::Voxels(r),
            ..Params::default()
        };
        group.bench_function(format!("4 sweeps, r = {r}"), |b| {
            b.iter(|| seconds_per_sweep(&field, &params, &pairs).unwrap())
        });
    }
    group.finish();
}

fn oracle(c: &mut Criterion) {
    let volume = vicinity::synthetic::phantom(64);
    let field = Field::new(&volume).unwrap();
    let directions = DirectionSet::from_pairs(&spread_pairs(4)).unwrap();
    let params = Params {
        radius: Radius::Voxels(32.0),
        ..Params::default()
    };
    let oracle = Oracle::new(&volume, &field, &directions, &params).unwrap();
    c.bench_function(
        "oracle_phantom64 1000 voxels × 8 directions, r = 32",
        |b| {
            b.iter(|| {
                (0..1000)
                    .map(|i| oracle.vicinity(volume.coords(i * 251 % volume.len())))
                    .sum::<f64>()
            })
        },
    );
}

criterion_group!(benches, sweeps, oracle);
criterion_main!(benches);
