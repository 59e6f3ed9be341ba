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
    /// The sweep kernels to time, side by side.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "lockstep,lockstep-apart,line"
    )]
    kernel: Vec<crate::trace::KernelArg>,
    /// Sweeps the trace model traces for the bytes each voxel and sweep asks of memory (spread
    /// over the sphere; 0 leaves the model's columns out).
    #[arg(long, default_value_t = 4)]
    model_sweeps: usize,
    /// Edge of the phantom the GPU is first checked against the CPU on.
    #[arg(long, default_value_t = 24, value_parser = parse_edge)]
    check_size: usize,
    /// Volume files the GPU is checked against the CPU on as well (42 directions each).
    #[arg(long)]
    check_volume: Vec<PathBuf>,
    /// Also time the sweeps of each kind apart (the 3 axes, the 4 body diagonals, 8 spread over
    /// the sphere): device time per sweep.
    #[arg(long)]
    per_class: bool,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    json: bool,
    /// Also write that JSON object to this file (the tables still print).
    #[arg(long)]
    json_out: Option<PathBuf>,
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
    use vicinity::bench::gpu::{copy_bandwidth, stream_pass, timed_run};
    use vicinity::field::Field;
    use vicinity::gpu::trace::{self, SweepTrace};
    use vicinity::gpu::GpuOptions;
    use vicinity::DirectionSet;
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
    let params = Params::default();
    let features = gpu.device.features();
    let timestamps = features.contains(wgpu::Features::TIMESTAMP_QUERY);
    let limits = gpu.device.limits();
    let log = |line: String| -> Result<(), Failure> {
        if !args.json {
            out!("{line}");
        }
        Ok(())
    };
    log(format!("adapter: {}", gpu.adapter_description()))?;
    log(format!(
        "timestamps: {}; storage binding {} MiB, workgroup storage {} B, {} invocations per workgroup",
        if timestamps { "yes" } else { "no (kernel time is the host's clock)" },
        limits.max_storage_buffer_binding_size >> 20,
        limits.max_compute_workgroup_storage_size,
        limits.max_compute_invocations_per_workgroup
    ))?;

    // The result first: the GPU against the CPU on a small phantom and any volumes named.
    let mut checks = vec![(
        format!("phantom {0}³", args.check_size),
        vicinity::synthetic::phantom(args.check_size),
    )];
    for path in &args.check_volume {
        // The reader's errors name the file.
        let volume = vicinity::io::read(path).map_err(|e| Failure {
            code: 2,
            message: e.to_string(),
        })?;
        checks.push((path.display().to_string(), volume));
    }
    let mut checked = Vec::new();
    for (name, check) in &checks {
        let check_field = Field::new(check)?;
        let check_dirs = DirectionSet::icosphere(42)?;
        let check_resolved = params.resolve(check_field.spacing)?;
        let (cpu, _) = vicinity::compute_with_directions(
            check,
            &check_dirs,
            &Params {
                backend: vicinity::Backend::Cpu,
                ..params.clone()
            },
            &mut |_, _| {},
        )?;
        let (_, gpu_values) = timed_run(
            gpu,
            &check_field,
            &check_dirs,
            &check_resolved,
            GpuOptions::default(),
        )?;
        let worst = cpu
            .values
            .iter()
            .zip(&gpu_values)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        log(format!(
            "check: {name}, 42 directions: largest |GPU − CPU| = {worst:.2e} (bound 1e-5)"
        ))?;
        if worst.is_nan() || worst > 1e-5 || gpu_values.len() != cpu.values.len() {
            return Err(Failure {
                code: 1,
                message: format!(
                    "the GPU's light differs from the CPU's by {worst:e} on {name} (more than 1e-5): not timing a wrong result"
                ),
            });
        }
        checked.push(json!({"volume": name, "directions": 42, "max_abs_diff": worst}));
    }

    let volume = vicinity::synthetic::phantom(args.size);
    let field = Field::new(&volume)?;
    let n = volume.len() as f64;
    let resolved = params.resolve(field.spacing)?;
    let copy = copy_bandwidth(gpu, 1 << 30)?;
    let (stream_s, stream_bytes) = stream_pass(gpu, volume.len(), 5)?;
    let stream = stream_bytes / stream_s;
    log(format!(
        "device-to-device copy: {:.1} GB/s (1 GiB buffer, read + write); streaming pass (rank, normal, sums read and written): {:.1} GB/s",
        copy / 1e9,
        stream / 1e9
    ))?;

    // What the model says each voxel and sweep asks of memory on this volume, per kernel.
    let kernels = args.kernel.clone();
    let mut models = Vec::new();
    for &kernel in &kernels {
        if args.model_sweeps == 0 {
            models.push(None);
            continue;
        }
        let pairs = vicinity::bench::spread_pairs(args.model_sweeps);
        let dirs = DirectionSet::from_pairs(&pairs)?;
        let options = kernel.options();
        let traces = trace::trace_sweeps(&field, &dirs, &resolved, options);
        let total = SweepTrace::total(&traces).expect("at least one sweep");
        let per = |x: u64| x as f64 / (n * traces.len() as f64);
        let (requested, dram) = (
            per(trace::SECTOR * total.global_sectors()),
            per(total.dram_bytes()),
        );
        log(format!(
            "model, {} kernel ({} sweeps): {requested:.0} B requested per voxel and sweep, DRAM estimate {dram:.0} B",
            kernel.name(),
            args.model_sweeps
        ))?;
        models.push(Some((requested, dram)));
    }
    log("| volume | directions | kernel | wall s | prepare s | sweeps s | kernel s | finalize + read s | overflowed | requested GB/s (model) | of copy | of stream |".into())?;
    log("|---|---|---|---|---|---|---|---|---|---|---|---|".into())?;
    let size = args.size;
    let mut rows = Vec::new();
    for &count in &args.directions {
        let dirs = DirectionSet::icosphere(count)?;
        let sweeps = dirs.pairs().len() as f64;
        let mut variants = Vec::new();
        for (&kernel, &model) in kernels.iter().zip(&models) {
            variants.push((kernel, false, model, kernel.name().to_string()));
            if args.compare_generic {
                variants.push((kernel, true, model, format!("{}, generic", kernel.name())));
            }
        }
        for (kernel, generic, model, label) in variants {
            let options = GpuOptions {
                generic,
                ..kernel.options()
            };
            let (t, _) = timed_run(gpu, &field, &dirs, &resolved, options)?;
            let device_s = t.kernel.unwrap_or(t.sweeps);
            let wall = t.prepare + t.sweeps + t.finalize_and_read;
            let achieved = model.map(|(requested, _)| requested * n * sweeps / device_s);
            let pct = |x: Option<f64>, of: f64| {
                x.map_or("".into(), |x| format!("{:.0}%", 100.0 * x / of))
            };
            log(format!(
                "| phantom {size}³ | {count} | {label} | {wall:.3} | {:.3} | {:.3} | {} | {:.3} | {} | {} | {} | {} |",
                t.prepare,
                t.sweeps,
                t.kernel.map_or("".into(), |k| format!("{k:.3}")),
                t.finalize_and_read,
                t.overflowed,
                achieved.map_or("".into(), |a| format!("{:.1}", a / 1e9)),
                pct(achieved, copy),
                pct(achieved, stream),
            ))?;
            rows.push(json!({
                "volume": format!("phantom {size}³"), "directions": count, "kernel": label,
                "wall_s": wall, "prepare_s": t.prepare, "sweeps_s": t.sweeps, "kernel_s": t.kernel,
                "finalize_and_read_s": t.finalize_and_read, "overflowed_walks": t.overflowed,
                "requested_bytes_per_s": achieved,
            }));
        }
        if args.with_cpu {
            let cpu = Params {
                directions: count,
                ..params.clone()
            };
            let start = std::time::Instant::now();
            vicinity::Engine::cpu().compute(&volume, &cpu)?;
            let t = start.elapsed().as_secs_f64();
            log(format!(
                "| phantom {size}³ | {count} | cpu ({} threads) | {t:.3} | | | | | | | | |",
                rayon::current_num_threads()
            ))?;
            rows.push(json!({
                "volume": format!("phantom {size}³"), "directions": count,
                "kernel": format!("cpu ({} threads)", rayon::current_num_threads()), "wall_s": t,
            }));
        }
    }
    if args.per_class {
        log("".into())?;
        log("| volume | sweeps | n | kernel ms per sweep | sweeps ms per sweep (host) |".into())?;
        log("|---|---|---|---|---|".into())?;
        let classes = [
            ("axes", vicinity::bench::axis_pairs()),
            ("diagonals", vicinity::bench::diagonal_pairs()),
            ("spread", vicinity::bench::spread_pairs(8)),
        ];
        for (name, pairs) in classes {
            let dirs = DirectionSet::from_pairs(&pairs)?;
            for &kernel in &kernels {
                let options = kernel.options();
                let (t, _) = timed_run(gpu, &field, &dirs, &resolved, options)?;
                let k = pairs.len() as f64;
                log(format!(
                    "| phantom {size}³ | {name}, {} | {} | {} | {:.2} |",
                    kernel.name(),
                    pairs.len(),
                    t.kernel
                        .map_or("".into(), |x| format!("{:.2}", 1e3 * x / k)),
                    1e3 * t.sweeps / k
                ))?;
                rows.push(json!({
                    "volume": format!("phantom {size}³"), "class": name, "sweeps": pairs.len(),
                    "kernel": kernel.name(), "kernel_s": t.kernel, "sweeps_s": t.sweeps,
                }));
            }
        }
    }
    let report = json!({
        "adapter": gpu.adapter_description(),
        "timestamps": timestamps,
        "checks": checked,
        "copy_bytes_per_s": copy,
        "stream_bytes_per_s": stream,
        "model": kernels.iter().zip(&models).map(|(k, m)| json!({
            "kernel": k.name(), "sweeps": args.model_sweeps,
            "requested_bytes": m.map(|m| m.0), "dram_bytes_estimate": m.map(|m| m.1),
        })).collect::<Vec<_>>(),
        "rows": rows,
    });
    if let Some(path) = &args.json_out {
        std::fs::write(path, format!("{report}\n")).map_err(|e| Failure {
            code: 1,
            message: format!("{}: {e}", path.display()),
        })?;
    }
    if args.json {
        out!("{report}");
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
