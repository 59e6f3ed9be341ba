//! The trace model (src/gpu/trace.rs) is the kernel's: on lavapipe, the sweep kernel compiled
//! with `TRACE` counts every access of every site, sums its indices and a hash of (index, walk,
//! step, pass), and the model must give exactly the same three numbers per site, for random
//! volumes, directions, ring depths (overflowing ones included), parameters and subsets. The
//! SIMT grouping on top of the model is checked against sector counts derived here by hand.
#![cfg(feature = "gpu")]

mod common;

use common::{random_volume, Rng};
use vicinity::field::Field;
use vicinity::gpu::layout::Site;
use vicinity::gpu::sweep::{HostCounts, SweepKernel};
use vicinity::gpu::trace::{self, SweepClass};
use vicinity::gpu::GpuOptions;
use vicinity::subset::Subset;
use vicinity::{DirectionSet, Occlusion, Params, Radius, Samples, StepHeuristic, Volume};

fn site_table(counts: &[[u32; 3]]) -> String {
    Site::ALL
        .iter()
        .zip(counts)
        .map(|(s, c)| format!("{:>14} {:>9} {:>10} {:>10}\n", s.name(), c[0], c[1], c[2]))
        .collect()
}

/// Kernel and model agree site by site; returns the kernel's counts.
fn check(
    gpu: &vicinity::gpu::Gpu,
    name: &str,
    field: &Field,
    dirs: &DirectionSet,
    params: &Params,
    options: GpuOptions,
) -> Vec<[u32; 3]> {
    let resolved = params.resolve(field.spacing).unwrap();
    let kernel = trace::kernel_counts(gpu, field, dirs, &resolved, options).unwrap();
    let model = trace::model_counts(field, dirs, &resolved, options);
    assert_eq!(
        kernel,
        model,
        "{name}: kernel (left) and model (right) differ\nkernel:\n{}model:\n{}",
        site_table(&kernel),
        site_table(&model)
    );
    kernel
}

/// Every kernel and sense mode the project ships: the lockstep kernel walks both senses of a
/// line in one pass on hardware and in a pass each on lavapipe.
fn modes() -> [(SweepKernel, bool); 3] {
    [
        (SweepKernel::Lockstep, true),
        (SweepKernel::Lockstep, false),
        (SweepKernel::Line, false),
    ]
}

fn count(counts: &[[u32; 3]], site: Site) -> u32 {
    counts[Site::ALL.iter().position(|&s| s == site).unwrap()][0]
}

#[test]
fn the_model_counts_every_site_as_the_kernel_does() {
    let Some(gpu) = common::gpu() else { return };
    let mut rng = Rng(0x7ACE_0001);
    let (mut overflowed, mut heuristic, mut subset) = (0, 0, 0);
    for seed in 0..24 {
        let volume = random_volume(&mut rng, 24, 24 * 24 * 12);
        let mut pairs: Vec<_> = (0..rng.int(1, 4)).map(|_| rng.direction()).collect();
        if seed % 4 == 0 {
            pairs.push(glam::DVec3::X);
        }
        let dirs = DirectionSet::from_pairs(&pairs).unwrap();
        let params = Params {
            radius: Radius::Voxels(rng.range(1.0, 30.0)),
            occlusion: if rng.chance(0.3) {
                Occlusion::Binary
            } else {
                Occlusion::Partial
            },
            step_heuristic: rng.chance(0.7).then(|| StepHeuristic {
                distance: rng.range(0.5, 6.0),
                tangent: rng.range(0.3, 3.0),
            }),
            ..Params::default()
        };
        let mut field = Field::new(&volume).unwrap();
        if seed % 3 == 2 {
            let (lo, hi) = volume.samples().range().unwrap();
            let v = lo + (hi - lo) * rng.unit();
            field.restrict(Subset::new(&volume, &[[v, hi]])).unwrap();
        }
        // Tiny rings overflow on most lines: the fallback's accesses are traced too.
        let ring = [None, Some(1), Some(2), Some(3)][seed % 4];
        // The lockstep kernel with both senses in one pass (as on hardware) and a pass each.
        for (kernel, together) in modes() {
            let options = GpuOptions {
                ring_depth: ring,
                // Several chunks: the traced indices are the whole volume's.
                max_binding_bytes: (seed % 5 == 1).then_some(24 * 24 * 12 * 4),
                kernel,
                senses_together: Some(together),
                ..GpuOptions::default()
            };
            let name = format!("random-{seed} {} together={together}", kernel.name());
            let counts = check(&gpu, &name, &field, &dirs, &params, options);
            overflowed += (count(&counts, Site::PushPos) > 0 && ring.is_some()) as u32;
            heuristic += (count(&counts, Site::StepX) > 0) as u32;
            subset += (count(&counts, Site::ScanVoxel) > 0) as u32;
        }
    }
    // The cases exercised what they were drawn for (each counted once per mode).
    assert!(
        overflowed >= 30 && heuristic >= 15 && subset >= 12,
        "{overflowed} {heuristic} {subset}"
    );
}

/// Ranks of more than 65 536 distinct values are not packed; the model follows.
#[test]
fn unpacked_ranks_are_traced_alike() {
    let Some(gpu) = common::gpu() else { return };
    let n = 42;
    // Every value distinct (7919 is prime to 42³), in no order along any axis.
    let values: Vec<f32> = (0..n * n * n)
        .map(|i| (i * 7919 % (n * n * n)) as f32)
        .collect();
    let volume = Volume::new([n; 3], Samples::F32(values), Default::default()).unwrap();
    let field = Field::new(&volume).unwrap();
    assert!(matches!(field.ranks, vicinity::field::Ranks::U32(_)));
    let dirs = DirectionSet::from_pairs(&[glam::DVec3::new(0.3, 1.0, 0.2)]).unwrap();
    for (kernel, together) in modes() {
        let options = GpuOptions {
            kernel,
            senses_together: Some(together),
            ..GpuOptions::default()
        };
        check(
            &gpu,
            kernel.name(),
            &field,
            &dirs,
            &Params::default(),
            options,
        );
    }
}

/// What the host records and waits for is what `host_counts` says.
#[test]
fn the_host_counts_what_it_records() {
    let Some(gpu) = common::gpu() else { return };
    let volume = vicinity::synthetic::phantom(12);
    let field = Field::new(&volume).unwrap();
    let resolved = Params::default().resolve(field.spacing).unwrap();
    for count in [42, 162] {
        let dirs = DirectionSet::icosphere(count).unwrap();
        for (kernel, together) in modes() {
            let options = GpuOptions {
                kernel,
                senses_together: Some(together),
                ..GpuOptions::default()
            };
            let measured = trace::host_measured(&gpu, &field, &dirs, &resolved, options).unwrap();
            let swept = HostCounts {
                merges: 0,
                ..measured
            };
            // One pass per sweep with both senses together, else one per sense; lines of 12
            // voxels hold at most 12 − K − 1 stack entries, so no ring overflows and no
            // fallback is recorded: one dispatch a pass, no clears.
            let passes = if together { 1 } else { 2 };
            assert_eq!(options.passes_per_sweep(gpu.is_software()), passes);
            let sweeps = dirs.pairs().len();
            assert_eq!(swept, vicinity::gpu::sweep::host_counts(passes, sweeps, 0));
            assert_eq!(
                (swept.dispatches, swept.clears),
                (passes * sweeps as u64, 0)
            );
            // A ring of 2 entries can overflow in every sweep: a fallback and two clears a pass.
            let tiny = GpuOptions {
                ring_depth: Some(2),
                ..options
            };
            let measured = trace::host_measured(&gpu, &field, &dirs, &resolved, tiny).unwrap();
            let model = trace::Model::new(&field, &dirs, &resolved, tiny);
            assert_eq!(model.fallback_sweeps(), sweeps);
            let expected = vicinity::gpu::sweep::host_counts(passes, sweeps, sweeps);
            assert_eq!(
                HostCounts {
                    merges: 0,
                    ..measured
                },
                expected
            );
            assert_eq!(
                (expected.dispatches, expected.clears),
                (2 * passes * sweeps as u64, 2 * passes * sweeps as u64)
            );
            // One merge of the y-fastest copy per chunk (one here), where lockstep swept along x.
            let merges = (kernel == SweepKernel::Lockstep) as u64;
            assert_eq!(measured.merges, merges, "{kernel:?}");
        }
    }
}

/// Sectors of an axis sweep derived by hand: lines along z put 32 lanes on 32 consecutive x
/// (ranks: 64 bytes, 2 sectors; one normal component: 32 words 12 bytes apart, 12 sectors, or
/// with the lockstep kernel's planes 128 bytes, 4 sectors; a sum: 8 bytes apart, 8 sectors, for
/// one sum or, with the lockstep kernel, both); lines along x put lanes 64 voxels apart (one
/// sector each) in the line kernel, and on consecutive y of the y-fastest copy (2 sectors) in
/// the lockstep kernel.
#[test]
fn axis_sweeps_request_the_sectors_derived_by_hand() {
    let (nx, ny, nz) = (64, 64, 5);
    // Values rising along y and z only, so no voxel is flat and every normal has a nonzero z
    // component of one sign (differences of 1, one-sided at the borders): one sense of a z
    // sweep lights every voxel, no sense of an x sweep lights any.
    let values: Vec<u8> = (0..nx * ny * nz)
        .map(|i| ((i / nx) % ny + i / (nx * ny)) as u8)
        .collect();
    let volume = Volume::new([nx, ny, nz], Samples::U8(values), Default::default()).unwrap();
    let field = Field::new(&volume).unwrap();
    let params = Params {
        step_heuristic: None,
        ..Params::default()
    };
    let resolved = params.resolve(field.spacing).unwrap();
    let dirs = DirectionSet::from_pairs(&[glam::DVec3::Z, glam::DVec3::X]).unwrap();
    for (kernel, normal_sectors) in [(SweepKernel::Line, 12), (SweepKernel::Lockstep, 4)] {
        let options = GpuOptions {
            kernel,
            ..GpuOptions::default()
        };
        let traces = trace::trace_sweeps(&field, &dirs, &resolved, options);
        let site = |t: &trace::SweepTrace, s: Site| {
            t.ring[Site::ALL.iter().position(|&x| x == s).unwrap()]
        };
        let z = &traces[0];
        assert_eq!(z.class, SweepClass::Axis(2));
        // Per sense: nx·ny / 32 warps, nz steps, every lane busy.
        let requests = (2 * nx * ny / 32 * nz) as u64;
        assert_eq!(z.warps, (2 * nx * ny / 32) as u64);
        assert_eq!(z.lane_utilisation(), 1.0);
        let rank = site(z, Site::Rank);
        assert_eq!((rank.requests, rank.sectors), (requests, 2 * requests));
        let normal = site(z, Site::NormalY);
        assert_eq!(
            (normal.requests, normal.sectors),
            (requests, normal_sectors * requests)
        );
        let sums = site(z, Site::SumLoad);
        assert_eq!(sums.accesses, (nx * ny * nz) as u64);
        assert_eq!(sums.sectors, 8 * sums.requests);
        let second = site(z, Site::MaxLoad).accesses;
        let expected = if kernel == SweepKernel::Line {
            sums.accesses
        } else {
            0
        };
        assert_eq!(second, expected, "{kernel:?}");

        // The lockstep kernel walks x sweeps over the y-fastest copy: lanes on consecutive y.
        let x = &traces[1];
        assert_eq!(x.class, SweepClass::Axis(0));
        let rank = site(x, Site::Rank);
        let requests = (2 * ny * nz / 32 * nx) as u64;
        let sectors = if kernel == SweepKernel::Line { 32 } else { 2 };
        assert_eq!(
            (rank.requests, rank.sectors),
            (requests, sectors * requests)
        );
        assert_eq!(site(x, Site::SumLoad).accesses, 0);
    }
}
