//! `vicinity bench` (the CPU sweep) and `vicinity gpu-bench` (the GPU backend against the CPU
//! and a device-to-device copy; see scripts/gpu-bench.sh).

use std::path::PathBuf;

use clap::Args;
use serde_json::json;
use vicinity::cpu::sweep::Walk;
use vicinity::{Params, Radius, Volume};

use crate::args::{parse_edge, Failure};

#[derive(Args)]
pub struct BenchArgs {
    /// Sweeps timed per measurement (spread over the sphere).
    #[arg(long, default_value_t = 8)]
    sweeps: usize,
    /// A real CT to include (skipped with a message when absent).
    #[arg(long, default_value = "../shared/data/cthead.nrrd")]
    cthead: PathBuf,
    /// Largest synthetic phantom edge (128 and this are timed).
    #[arg(long, default_value_t = 256, value_parser = parse_edge)]
    size: usize,
    /// CPU walks to time side by side (default: every one this CPU supports; the first listed
    /// is the baseline for the speed-up column).
    #[arg(long, value_delimiter = ',')]
    walks: Vec<Walk>,
    /// Timed passes per figure; the least is reported (the one least disturbed by other load).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Voxels sampled for the brute-force oracle's rate.
    #[arg(long, default_value_t = 2000)]
    oracle_voxels: usize,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct GpuBenchArgs {
    /// Edge of the synthetic CT phantom (256 gives 256³).
    #[arg(long, default_value_t = 256, value_parser = parse_edge)]
    size: usize,
    /// Direction counts to time.
    #[arg(long, value_delimiter = ',', default_value = "642,2562")]
    directions: Vec<usize>,
    /// Also time the CPU path on the same volume (slow for large volumes on few cores).
    #[arg(long)]
    with_cpu: bool,
    /// Use any adapter (lavapipe included), not only a hardware GPU.
    #[arg(long)]
    any_adapter: bool,
    /// Also time the generic sweep kernel (occlusion method and heuristic read at run time), to
    /// show what specialising the pipeline saves.
    #[arg(long)]
    compare_generic: bool,
}

pub fn bench(args: BenchArgs) -> Result<(), Failure> {
    use vicinity::bench::{
        axis_pairs, diagonal_pairs, oracle_seconds_per_update, seconds_per_sweep_with,
        spread_pairs, streaming_seconds,
    };
    use vicinity::field::Field;
    let pairs = spread_pairs(args.sweeps.max(1));
    let params = |r: f64| Params {
        radius: Radius::Voxels(r),
        ..Params::default()
    };
    let walks = if args.walks.is_empty() {
        Walk::supported()
    } else {
        args.walks.clone()
    };
    let best = Walk::best();
    let mut volumes: Vec<(String, Volume)> = vec![
        ("phantom 128³".into(), vicinity::synthetic::phantom(128)),
        (
            format!("phantom {0}³", args.size),
            vicinity::synthetic::phantom(args.size),
        ),
    ];
    match vicinity::io::read(&args.cthead) {
        Ok(v) => volumes.insert(1, (args.cthead.display().to_string(), v)),
        Err(e) => note!("skipping cthead: {e}"),
    }
    let threads = rayon::current_num_threads();
    if !args.json {
        out!(
            "CPU sweep, {threads} threads, r in voxel widths; ms per sweep (one direction pair), the least of {} passes, over {} directions spread over the 2562-sphere, the 3 axes and the 4 body diagonals; `stream` is one pass reading every voxel's rank and normal and updating its two sums ({threads} threads)",
            args.repeat.max(1),
            pairs.len()
        );
        out!("| volume | dims | walk | stream ms | spread r=100 | × stream | axes | diagonals | speed-up vs {} |", walks[0]);
        out!("|---|---|---|---|---|---|---|---|---|");
    }
    let mut rows = Vec::new();
    let mut radii = Vec::new();
    for (name, volume) in &volumes {
        let field = Field::new(volume)?;
        let d = volume.dims();
        let stream = streaming_seconds(&field, 5);
        let mut baseline = None;
        for &walk in &walks {
            let time = |pairs: &[glam::DVec3]| {
                seconds_per_sweep_with(&field, &params(100.0), pairs, walk, args.repeat)
            };
            let (spread, axes, diagonals) = (
                time(&pairs)?,
                time(&axis_pairs())?,
                time(&diagonal_pairs())?,
            );
            let speedup = baseline.get_or_insert(spread).to_owned() / spread;
            if !args.json {
                out!(
                    "| {name} | {}×{}×{} | {walk} | {:.1} | {:.1} | {:.2} | {:.1} | {:.1} | {speedup:.2} |",
                    d[0], d[1], d[2], stream * 1e3, spread * 1e3, spread / stream, axes * 1e3, diagonals * 1e3
                );
            }
            rows.push(json!({"volume": name, "dims": d, "walk": walk.to_string(),
                "stream_seconds": stream, "seconds_per_sweep_r100": spread, "of_stream": spread / stream,
                "axes_seconds": axes, "diagonals_seconds": diagonals, "speedup": speedup,
                "updates_per_second": 2.0 * volume.len() as f64 / spread}));
        }
        // Independence of r, with the fastest walk: the two radii alternate, so that a change
        // in the machine's load falls on both.
        let once = |r: f64| seconds_per_sweep_with(&field, &params(r), &pairs, best, 1);
        let (mut t8, mut t200) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..args.repeat.max(1) {
            t8 = t8.min(once(8.0)?);
            t200 = t200.min(once(200.0)?);
        }
        radii.push(json!({"volume": name, "walk": best.to_string(), "seconds_r8": t8, "seconds_r200": t200, "ratio_r200_r8": t200 / t8}));
        if !args.json {
            note!(
                "{name}, {best}: r = 8: {:.1} ms, r = 200: {:.1} ms per sweep: r200/r8 = {:.2}",
                t8 * 1e3,
                t200 * 1e3,
                t200 / t8
            );
        }
    }
    // Speed-up over the oracle, on the 128³ phantom.
    let (name, volume) = &volumes[0];
    let field = Field::new(volume)?;
    let dirs = vicinity::DirectionSet::from_pairs(&pairs)?;
    let mut speedups = Vec::new();
    for r in [32.0, 100.0] {
        let sweep = seconds_per_sweep_with(&field, &params(r), &pairs, best, args.repeat)?
            / (2.0 * volume.len() as f64);
        let oracle =
            oracle_seconds_per_update(volume, &field, &params(r), &dirs, args.oracle_voxels)?;
        if !args.json {
            out!(
                "sweep ({best}) vs brute-force oracle on {name}, r = {r}: {:.2} ns vs {:.1} ns per voxel-direction: {:.0}× faster",
                sweep * 1e9,
                oracle * 1e9,
                oracle / sweep
            );
        }
        speedups.push(json!({"radius": r, "sweep_ns": sweep * 1e9, "oracle_ns": oracle * 1e9, "speedup": oracle / sweep}));
    }
    if args.json {
        out!(
            "{}",
            json!({"threads": threads, "best_walk": best.to_string(), "rows": rows, "radius": radii, "oracle": speedups})
        );
    }
    Ok(())
}

#[cfg(feature = "gpu")]
pub fn gpu_bench(args: GpuBenchArgs) -> Result<(), Failure> {
    use vicinity::bench::gpu::{copy_bandwidth, run_seconds};
    use vicinity::field::Field;
    use vicinity::gpu::GpuOptions;
    // The one open policy: `auto` is a hardware GPU (or the CPU, which is no use here); with
    // --any-adapter, `gpu` takes lavapipe too.
    let choice = if args.any_adapter {
        vicinity::Backend::Gpu
    } else {
        vicinity::Backend::Auto
    };
    let engine = vicinity::Engine::shared(choice)?;
    let gpu = engine.gpu().ok_or_else(|| Failure {
        code: 1,
        message: "gpu-bench needs a GPU and found no hardware adapter (--any-adapter takes a software one such as lavapipe too)".into(),
    })?;
    let volume = vicinity::synthetic::phantom(args.size);
    let field = Field::new(&volume)?;
    let n = volume.len() as f64;
    let params = Params::default();
    let resolved = params.resolve(field.spacing)?;
    let copy = copy_bandwidth(gpu, 1 << 30)?;
    let size = args.size;
    out!("adapter: {}", gpu.adapter_description());
    out!(
        "device-to-device copy: {:.1} GB/s (1 GiB buffer, read + write)",
        copy / 1e9
    );
    out!("| volume | directions | backend | seconds | voxel-directions/s | sweep bytes/s | of copy |");
    out!("|---|---|---|---|---|---|---|");
    for &count in &args.directions {
        let dirs = vicinity::DirectionSet::icosphere(count)?;
        let kernels: &[(bool, &str)] = if args.compare_generic {
            &[(false, "gpu"), (true, "gpu, generic kernel")]
        } else {
            &[(false, "gpu")]
        };
        for &(generic, label) in kernels {
            let options = GpuOptions {
                generic,
                ..GpuOptions::default()
            };
            let t = run_seconds(gpu, &field, &dirs, &resolved, options)?;
            // Bytes the sweep kernel must move per voxel and sweep at the least: rank (2 or 4),
            // normal (12), the two f32 sums read and written (16).
            let bytes = 30.0 * n * dirs.pairs().len() as f64;
            out!(
                "| phantom {size}³ | {count} | {label} | {t:.3} | {:.3e} | {:.1} GB/s | {:.0}% |",
                n * count as f64 / t,
                bytes / t / 1e9,
                100.0 * bytes / t / copy
            );
        }
        if args.with_cpu {
            let cpu = Params {
                directions: count,
                ..params.clone()
            };
            let start = std::time::Instant::now();
            vicinity::Engine::cpu().compute(&volume, &cpu)?;
            let t = start.elapsed().as_secs_f64();
            out!(
                "| phantom {size}³ | {count} | cpu ({} threads) | {t:.3} | {:.3e} | | |",
                rayon::current_num_threads(),
                n * count as f64 / t
            );
        }
    }
    Ok(())
}

#[cfg(not(feature = "gpu"))]
pub fn gpu_bench(_: GpuBenchArgs) -> Result<(), Failure> {
    Err(Failure {
        code: 1,
        message: "built without the `gpu` feature".into(),
    })
}
