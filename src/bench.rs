//! Timing helpers shared by `vicinity bench` and the criterion benches.

use std::time::Instant;

use glam::DVec3;

use crate::cpu::lockstep::stages;
use crate::cpu::oracle::Oracle;
use crate::cpu::sums::Sums;
use crate::cpu::sweep::{Accum, Sweeper, Walk};
use crate::directions::DirectionSet;
use crate::error::Result;
use crate::field::Field;
use crate::params::Params;
use crate::volume::Volume;

/// `count` direction pairs spread evenly over the icosphere of 2562 directions, so a timed subset
/// of sweeps mixes axis-near and diagonal lines as a full run does.
pub fn spread_pairs(count: usize) -> Vec<DVec3> {
    let all = DirectionSet::icosphere(2562).expect("2562 is an icosphere size");
    let pairs = all.pairs();
    let count = count.clamp(1, pairs.len());
    (0..count).map(|i| pairs[i * pairs.len() / count]).collect()
}

/// The 3 axis directions and the 4 body diagonals: the sweeps whose lines are straightest and
/// most staircase-like, timed apart because they cost differently.
pub fn axis_pairs() -> Vec<DVec3> {
    vec![DVec3::X, DVec3::Y, DVec3::Z]
}

/// See [`axis_pairs`].
pub fn diagonal_pairs() -> Vec<DVec3> {
    vec![
        DVec3::new(1.0, 1.0, 1.0),
        DVec3::new(1.0, -1.0, 1.0),
        DVec3::new(-1.0, 1.0, 1.0),
        DVec3::new(1.0, 1.0, -1.0),
    ]
}

/// Mean wall seconds per sweep over the given direction pairs, with the fastest walk.
pub fn seconds_per_sweep(field: &Field, params: &Params, pairs: &[DVec3]) -> Result<f64> {
    seconds_per_sweep_with(field, params, pairs, Walk::best(), 1)
}

/// Mean wall seconds per sweep over the given direction pairs, with `walk`: the least of
/// `repeats` timed passes over them (on a shared machine, the least is the one least disturbed).
pub fn seconds_per_sweep_with(
    field: &Field,
    params: &Params,
    pairs: &[DVec3],
    walk: Walk,
    repeats: usize,
) -> Result<f64> {
    with_warm_sweeper(field, params, pairs, walk, |pass| {
        (0..repeats.max(1))
            .map(|_| pass())
            .fold(f64::INFINITY, f64::min)
    })
}

/// One timed pass over the given direction pairs with a lockstep `walk`, recording its stages:
/// the wall seconds per sweep, and the seconds per sweep of each stage summed over the threads
/// (in [`stages::Stage::ALL`]'s order). Sweeps run beside it in this process would add to the stages.
pub fn stage_seconds_per_sweep(
    field: &Field,
    params: &Params,
    pairs: &[DVec3],
    walk: Walk,
) -> Result<(f64, [f64; 5])> {
    with_warm_sweeper(field, params, pairs, walk, |pass| {
        stages::record(true);
        let wall = pass();
        stages::record(false);
        (wall, stages::recorded().map(|s| s / pairs.len() as f64))
    })
}

/// Calls `f` with a function that sweeps every pair once with `walk` and returns the wall
/// seconds per sweep, after one untimed sweep per dominant axis has warmed the caches and the
/// thread pool and made the y-first copy that sweeps along x use.
fn with_warm_sweeper<T>(
    field: &Field,
    params: &Params,
    pairs: &[DVec3],
    walk: Walk,
    f: impl FnOnce(&mut dyn FnMut() -> f64) -> T,
) -> Result<T> {
    let resolved = params.resolve(field.spacing)?;
    let sweeper = Sweeper::with_walk(field, &resolved, walk);
    let mut sums = Sums::new(field.dims);
    for w in [DVec3::X, DVec3::Y, DVec3::Z, pairs[0]] {
        sweeper.sweep(w, &mut sums);
    }
    // In the order a run sweeps them: the sums change order once per list, as once per run.
    let pairs = crate::cpu::sweep_order(pairs, field);
    let mut pass = || {
        let start = Instant::now();
        for &w in &pairs {
            sweeper.sweep(w, &mut sums);
        }
        start.elapsed().as_secs_f64() / pairs.len() as f64
    };
    Ok(f(&mut pass))
}

/// Wall seconds of the streaming reference: one parallel pass that reads every voxel's rank and
/// normal and read-modify-writes its two accumulators, the memory traffic a sweep cannot avoid.
/// A sweep's time as a multiple of it means the same on any machine. Best of `reps` passes.
pub fn streaming_seconds(field: &Field, reps: usize) -> f64 {
    use crate::field::Ranks;
    let mut accum: Vec<Accum> = vec![[0.0; 2]; field.len()];
    let pass = |accum: &mut [Accum]| {
        let start = Instant::now();
        match &field.ranks {
            Ranks::U8(r) => stream(r, &field.normals, accum),
            Ranks::U16(r) => stream(r, &field.normals, accum),
            Ranks::U32(r) => stream(r, &field.normals, accum),
        }
        start.elapsed().as_secs_f64()
    };
    pass(&mut accum);
    let best = (0..reps.max(1))
        .map(|_| pass(&mut accum))
        .fold(f64::INFINITY, f64::min);
    std::hint::black_box(&accum);
    best
}

fn stream<R: Copy + Into<u32> + Sync>(ranks: &[R], normals: &[[f32; 3]], accum: &mut [Accum]) {
    use rayon::prelude::*;
    const CHUNK: usize = 1 << 14;
    accum
        .par_chunks_mut(CHUNK)
        .zip(ranks.par_chunks(CHUNK))
        .zip(normals.par_chunks(CHUNK))
        .for_each(|((accum, ranks), normals)| {
            for ((a, &r), n) in accum.iter_mut().zip(ranks).zip(normals) {
                a[0] += Into::<u32>::into(r) as f64 * n[0] as f64;
                a[1] += n[1] as f64 + n[2] as f64;
            }
        });
}

/// Wall seconds per voxel-direction of the brute-force oracle, measured on `voxels` voxels spread
/// through the volume with every direction of `directions`.
pub fn oracle_seconds_per_update(
    volume: &Volume,
    field: &Field,
    params: &Params,
    directions: &DirectionSet,
    voxels: usize,
) -> Result<f64> {
    use rayon::prelude::*;
    let oracle = Oracle::new(volume, field, directions, params)?;
    let n = volume.len();
    let picks: Vec<usize> = (0..voxels)
        .map(|i| (i * 7919 + i * i * 104_729) % n)
        .collect();
    let start = Instant::now();
    let sum: f64 = picks
        .par_iter()
        .map(|&i| oracle.vicinity(volume.coords(i)))
        .sum();
    let seconds = start.elapsed().as_secs_f64();
    std::hint::black_box(sum);
    Ok(seconds / (voxels as f64 * directions.len() as f64))
}

/// GPU timings for `vicinity gpu-bench`, so the binary holds no wgpu code.
#[cfg(feature = "gpu")]
pub mod gpu {
    use std::time::Instant;

    use crate::directions::DirectionSet;
    use crate::error::Result;
    use crate::field::Field;
    use crate::gpu::{compute_light, Gpu, GpuOptions};
    use crate::params::Resolved;

    /// Device-to-device copy bandwidth in bytes per second (read + write), over buffers of up to
    /// `size` bytes (half the adapter's largest buffer at most).
    pub fn copy_bandwidth(gpu: &Gpu, size: u64) -> Result<f64> {
        let size =
            size.min(gpu.device.limits().max_buffer_size / 2) & !(wgpu::COPY_BUFFER_ALIGNMENT - 1);
        let make = |usage| crate::gpu::resources::empty(gpu, "vicinity.copy_bench", size, usage);
        let src = make(wgpu::BufferUsages::COPY_SRC);
        let dst = make(wgpu::BufferUsages::COPY_DST);
        let run = |reps: u32| {
            let mut enc = gpu.device.create_command_encoder(&Default::default());
            for _ in 0..reps {
                enc.copy_buffer_to_buffer(&src, 0, &dst, 0, size);
            }
            let start = Instant::now();
            gpu.queue.submit([enc.finish()]);
            gpu.wait().map(|_| start.elapsed().as_secs_f64())
        };
        run(1)?;
        let reps = 8;
        Ok(2.0 * size as f64 * reps as f64 / run(reps)?)
    }

    /// Seconds per pass of the streaming reference (`shaders/stream.wgsl`: read every voxel's
    /// rank and normal, read and write its two sums, coalesced) over `voxels` voxels (fewer where
    /// one storage binding could not hold their normals), and the bytes that pass moves: the
    /// median of `reps` timed passes, by timestamps where the device has them, else by the host's
    /// clock around a waited submission.
    pub fn stream_pass(gpu: &Gpu, voxels: usize, reps: usize) -> Result<(f64, f64)> {
        use crate::gpu::device::PipelineKey;
        use crate::gpu::layout::Kernel;
        use crate::gpu::resources::{bind_buffers, empty, grid, layout_entry, READ, WRITE};
        let limit = gpu.device.limits().max_storage_buffer_binding_size;
        let n = (voxels as u64).min(limit / 12).max(2) & !1;
        let entries = [
            layout_entry(0, READ, false),
            layout_entry(1, READ, false),
            layout_entry(2, WRITE, false),
        ];
        let pipeline = gpu.pipeline(
            &PipelineKey::plain(Kernel::Stream, "vicinity.stream"),
            Some(&entries),
        )?;
        let usage = wgpu::BufferUsages::STORAGE;
        let ranks = empty(gpu, "vicinity.stream_ranks", 2 * n, usage);
        let normals = empty(gpu, "vicinity.stream_normals", 12 * n, usage);
        let sums = empty(gpu, "vicinity.stream_sums", 8 * n, usage);
        let group = bind_buffers(
            gpu,
            "vicinity.stream",
            &pipeline.layout,
            &[&ranks, &normals, &sums],
        );
        let (x, y) = grid(gpu, n as u32, crate::gpu::resources::WORKGROUP);
        let timer = gpu
            .device
            .features()
            .contains(wgpu::Features::TIMESTAMP_QUERY)
            .then(|| {
                gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("vicinity.stream"),
                    ty: wgpu::QueryType::Timestamp,
                    count: 2,
                })
            });
        let resolve = empty(
            gpu,
            "vicinity.stream_time",
            16,
            wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
        );
        let mut times = Vec::new();
        for rep in 0..reps.max(1) + 1 {
            let mut encoder = gpu.device.create_command_encoder(&Default::default());
            {
                let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("vicinity.stream"),
                    timestamp_writes: timer.as_ref().map(|q| wgpu::ComputePassTimestampWrites {
                        query_set: q,
                        beginning_of_pass_write_index: Some(0),
                        end_of_pass_write_index: Some(1),
                    }),
                });
                pass.set_pipeline(&pipeline.pipeline);
                pass.set_bind_group(0, &group, &[]);
                pass.dispatch_workgroups(x, y, 1);
            }
            if let Some(q) = &timer {
                encoder.resolve_query_set(q, 0..2, &resolve, 0);
            }
            let start = Instant::now();
            gpu.queue.submit([encoder.finish()]);
            gpu.wait()?;
            let wall = start.elapsed().as_secs_f64();
            let seconds = match &timer {
                Some(_) => {
                    let bytes = crate::gpu::read_buffer(gpu, &resolve, 0, 16)?;
                    let t: &[u64] = bytemuck::cast_slice(&bytes);
                    t[1].saturating_sub(t[0]) as f64
                        * gpu.queue.get_timestamp_period() as f64
                        * 1e-9
                }
                None => wall,
            };
            // The first pass warms up (first touch of the buffers).
            if rep > 0 {
                times.push(seconds);
            }
        }
        times.sort_by(f64::total_cmp);
        Ok((times[times.len() / 2], 30.0 * n as f64))
    }

    /// Where the time of one GPU run goes.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct RunTimes {
        /// Line tables built and uploaded, pipelines fetched (host and transfer).
        pub prepare: f64,
        /// The sweeps, submitted until the run's one wait returned (host clock).
        pub sweeps: f64,
        /// The sweep passes on the device, from timestamps (None where the device has none).
        pub kernel: Option<f64>,
        /// The ratio, and Ẽ read back to the host.
        pub finalize_and_read: f64,
        /// Walks the fallback redid.
        pub overflowed: u64,
    }

    /// One GPU run over `directions`, timed by stage, after a 12-direction warm-up (pipeline
    /// compilation and first-touch allocation are not part of it). Returns Ẽ as well.
    pub fn timed_run(
        gpu: &Gpu,
        field: &Field,
        directions: &DirectionSet,
        resolved: &Resolved,
        options: GpuOptions,
    ) -> Result<(RunTimes, Vec<f32>)> {
        use crate::gpu::sweep::Sweeps;
        let twelve = DirectionSet::icosphere(12)?;
        compute_light(gpu, field, &twelve, resolved, options, None, &mut |_, _| {})?;
        let scopes = crate::gpu::device::Scopes::open(gpu);
        let run = (|| {
            let start = Instant::now();
            let sweeps = Sweeps::new(gpu, field, directions, resolved, options)?;
            gpu.wait()?;
            let prepare = start.elapsed().as_secs_f64();
            let start = Instant::now();
            let overflowed = sweeps.run(gpu, None, &mut |_, _| {})?;
            let swept = start.elapsed().as_secs_f64();
            let start = Instant::now();
            let buffers = crate::gpu::finalize::finalize(gpu, &sweeps, field.len())?;
            let mut values = Vec::with_capacity(field.len());
            for b in &buffers {
                let bytes = crate::gpu::read_buffer(gpu, b, 0, b.size())?;
                values.extend_from_slice(bytemuck::cast_slice::<u8, f32>(&bytes));
            }
            let times = RunTimes {
                prepare,
                sweeps: swept,
                kernel: sweeps.kernel_seconds.get(),
                finalize_and_read: start.elapsed().as_secs_f64(),
                overflowed,
            };
            Ok((times, values))
        })();
        scopes.finish(gpu, "gpu-bench")?;
        run
    }

    /// Wall seconds of one GPU run over `directions` until the device is idle, after a
    /// 12-direction warm-up (pipeline compilation and first-touch allocation are not part of it).
    pub fn run_seconds(
        gpu: &Gpu,
        field: &Field,
        directions: &DirectionSet,
        resolved: &Resolved,
        options: GpuOptions,
    ) -> Result<f64> {
        let twelve = DirectionSet::icosphere(12)?;
        compute_light(gpu, field, &twelve, resolved, options, None, &mut |_, _| {})?;
        let start = Instant::now();
        let light = compute_light(
            gpu,
            field,
            directions,
            resolved,
            options,
            None,
            &mut |_, _| {},
        )?;
        gpu.wait()?;
        let seconds = start.elapsed().as_secs_f64();
        drop(light);
        Ok(seconds)
    }
}
