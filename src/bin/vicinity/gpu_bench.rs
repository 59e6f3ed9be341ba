//! `vicinity gpu-bench`: the GPU backend checked against the CPU, then timed against a
//! device-to-device copy, a streaming pass and the trace model's bytes (see
//! scripts/gpu-bench.sh and scripts/device-check.sh).

use std::path::PathBuf;

use clap::Args;

use crate::args::{parse_edge, Failure};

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

/// Prints a table line unless the report is JSON.
#[derive(Clone, Copy)]
#[cfg_attr(not(feature = "gpu"), allow(dead_code))]
struct Log {
    json: bool,
}

impl Log {
    fn line(self, line: String) -> Result<(), Failure> {
        if !self.json {
            out!("{line}");
        }
        Ok(())
    }
}

#[cfg(feature = "gpu")]
mod run {
    use serde_json::{json, Value};
    use vicinity::bench::gpu::{copy_bandwidth, stream_pass, timed_run};
    use vicinity::field::Field;
    use vicinity::gpu::trace::{self, SweepTrace};
    use vicinity::gpu::{Gpu, GpuOptions};
    use vicinity::{DirectionSet, Params, Resolved, Volume};

    use super::{GpuBenchArgs, Log};
    use crate::args::Failure;
    use crate::trace::KernelArg;

    /// The model's bytes per voxel and sweep of one kernel: (requested, DRAM estimate).
    type Model = Option<(f64, f64)>;

    pub fn gpu_bench(args: GpuBenchArgs) -> Result<(), Failure> {
        let log = Log { json: args.json };
        let gpu = open(&args)?;
        let timestamps = describe(gpu, log)?;
        let params = Params::default();
        // The result first: the GPU against the CPU on a small phantom and any volumes named.
        let checked = check(gpu, &args, &params, log)?;

        let volume = vicinity::synthetic::phantom(args.size);
        let field = Field::new(&volume)?;
        let resolved = params.resolve(field.spacing)?;
        let copy = copy_bandwidth(gpu, 1 << 30)?;
        let (stream_s, stream_bytes) = stream_pass(gpu, volume.len(), 5)?;
        let stream = stream_bytes / stream_s;
        log.line(format!(
            "device-to-device copy: {:.1} GB/s (1 GiB buffer, read + write); streaming pass (rank, normal, sums read and written): {:.1} GB/s",
            copy / 1e9,
            stream / 1e9
        ))?;
        let models = models(&args, &field, &resolved, log)?;
        let bench = Bench {
            gpu,
            args: &args,
            volume: &volume,
            field: &field,
            resolved: &resolved,
            log,
        };
        let mut rows = bench.directions(&params, &models, [copy, stream])?;
        if args.per_class {
            rows.extend(bench.classes()?);
        }
        let report = json!({
            "adapter": gpu.adapter_description(),
            "timestamps": timestamps,
            "checks": checked,
            "copy_bytes_per_s": copy,
            "stream_bytes_per_s": stream,
            "model": args.kernel.iter().zip(&models).map(|(k, m)| json!({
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

    /// The adapter: with --any-adapter any (lavapipe too), else a hardware GPU.
    fn open(args: &GpuBenchArgs) -> Result<&'static Gpu, Failure> {
        // The one open policy: `auto` is a hardware GPU (or the CPU, which is no use here);
        // with --any-adapter, `gpu` takes lavapipe too.
        let choice = if args.any_adapter {
            vicinity::Backend::Gpu
        } else {
            vicinity::Backend::Auto
        };
        let engine = vicinity::Engine::shared(choice)?;
        engine.gpu().ok_or_else(|| Failure {
            code: 1,
            message: "gpu-bench needs a GPU and found no hardware adapter (--any-adapter takes a software one such as lavapipe too)".into(),
        })
    }

    /// Prints the adapter and its limits; whether it has timestamps.
    fn describe(gpu: &Gpu, log: Log) -> Result<bool, Failure> {
        let timestamps = gpu
            .device
            .features()
            .contains(wgpu::Features::TIMESTAMP_QUERY);
        let limits = gpu.device.limits();
        log.line(format!("adapter: {}", gpu.adapter_description()))?;
        log.line(format!(
            "timestamps: {}; storage binding {} MiB, workgroup storage {} B, {} invocations per workgroup",
            if timestamps { "yes" } else { "no (kernel time is the host's clock)" },
            limits.max_storage_buffer_binding_size >> 20,
            limits.max_compute_workgroup_storage_size,
            limits.max_compute_invocations_per_workgroup
        ))?;
        Ok(timestamps)
    }

    /// The GPU's light against the CPU's (42 directions) on a phantom and the volumes named:
    /// a difference over 1e-5 ends the bench before anything is timed.
    fn check(
        gpu: &Gpu,
        args: &GpuBenchArgs,
        params: &Params,
        log: Log,
    ) -> Result<Vec<Value>, Failure> {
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
            log.line(format!(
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
        Ok(checked)
    }

    /// What the model says each voxel and sweep asks of memory on this volume, per kernel.
    fn models(
        args: &GpuBenchArgs,
        field: &Field,
        resolved: &Resolved,
        log: Log,
    ) -> Result<Vec<Model>, Failure> {
        let n = field.len() as f64;
        let mut models = Vec::new();
        for &kernel in &args.kernel {
            if args.model_sweeps == 0 {
                models.push(None);
                continue;
            }
            let pairs = vicinity::bench::spread_pairs(args.model_sweeps);
            let dirs = DirectionSet::from_pairs(&pairs)?;
            let traces = trace::trace_sweeps(field, &dirs, resolved, kernel.options());
            let total = SweepTrace::total(&traces).expect("at least one sweep");
            let per = |x: u64| x as f64 / (n * traces.len() as f64);
            let (requested, dram) = (
                per(trace::SECTOR * total.global_sectors()),
                per(total.dram_bytes()),
            );
            log.line(format!(
                "model, {} kernel ({} sweeps): {requested:.0} B requested per voxel and sweep, DRAM estimate {dram:.0} B",
                kernel.name(),
                args.model_sweeps
            ))?;
            models.push(Some((requested, dram)));
        }
        Ok(models)
    }

    /// What every timing of the bench shares.
    struct Bench<'a> {
        gpu: &'a Gpu,
        args: &'a GpuBenchArgs,
        volume: &'a Volume,
        field: &'a Field,
        resolved: &'a Resolved,
        log: Log,
    }

    impl Bench<'_> {
        /// The table of whole runs: each direction count, each kernel (and its generic form),
        /// and the CPU where asked; `bandwidths` are the copy's and the streaming pass's.
        fn directions(
            &self,
            params: &Params,
            models: &[Model],
            [copy, stream]: [f64; 2],
        ) -> Result<Vec<Value>, Failure> {
            let (args, log, size) = (self.args, self.log, self.args.size);
            let n = self.field.len() as f64;
            log.line("| volume | directions | kernel | wall s | prepare s | sweeps s | kernel s | finalize + read s | overflowed | requested GB/s (model) | of copy | of stream |".into())?;
            log.line("|---|---|---|---|---|---|---|---|---|---|---|---|".into())?;
            let mut rows = Vec::new();
            for &count in &args.directions {
                let dirs = DirectionSet::icosphere(count)?;
                let sweeps = dirs.pairs().len() as f64;
                for (kernel, generic, model, label) in variants(args, models) {
                    let options = GpuOptions {
                        generic,
                        ..kernel.options()
                    };
                    let (t, _) = timed_run(self.gpu, self.field, &dirs, self.resolved, options)?;
                    let device_s = t.kernel.unwrap_or(t.sweeps);
                    let wall = t.prepare + t.sweeps + t.finalize_and_read;
                    let achieved = model.map(|(requested, _)| requested * n * sweeps / device_s);
                    let pct = |x: Option<f64>, of: f64| {
                        x.map_or("".into(), |x| format!("{:.0}%", 100.0 * x / of))
                    };
                    log.line(format!(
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
                    rows.push(self.cpu_row(params, count)?);
                }
            }
            Ok(rows)
        }

        /// The CPU's whole run of `count` directions on the same volume.
        fn cpu_row(&self, params: &Params, count: usize) -> Result<Value, Failure> {
            let size = self.args.size;
            let cpu = Params {
                directions: count,
                ..params.clone()
            };
            let start = std::time::Instant::now();
            vicinity::Engine::cpu().compute(self.volume, &cpu)?;
            let t = start.elapsed().as_secs_f64();
            let threads = rayon::current_num_threads();
            self.log.line(format!(
                "| phantom {size}³ | {count} | cpu ({threads} threads) | {t:.3} | | | | | | | | |"
            ))?;
            Ok(json!({
                "volume": format!("phantom {size}³"), "directions": count,
                "kernel": format!("cpu ({threads} threads)"), "wall_s": t,
            }))
        }

        /// The sweeps of each kind apart (the 3 axes, the 4 body diagonals, 8 spread over the
        /// sphere): device time per sweep, per kernel.
        fn classes(&self) -> Result<Vec<Value>, Failure> {
            let (log, size) = (self.log, self.args.size);
            log.line("".into())?;
            log.line(
                "| volume | sweeps | n | kernel ms per sweep | sweeps ms per sweep (host) |".into(),
            )?;
            log.line("|---|---|---|---|---|".into())?;
            let classes = [
                ("axes", vicinity::bench::axis_pairs()),
                ("diagonals", vicinity::bench::diagonal_pairs()),
                ("spread", vicinity::bench::spread_pairs(8)),
            ];
            let mut rows = Vec::new();
            for (name, pairs) in classes {
                let dirs = DirectionSet::from_pairs(&pairs)?;
                for &kernel in &self.args.kernel {
                    let options = kernel.options();
                    let (t, _) = timed_run(self.gpu, self.field, &dirs, self.resolved, options)?;
                    let k = pairs.len() as f64;
                    log.line(format!(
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
            Ok(rows)
        }
    }

    /// Each kernel timed, and its generic form where asked: (kernel, generic, model, label).
    fn variants(args: &GpuBenchArgs, models: &[Model]) -> Vec<(KernelArg, bool, Model, String)> {
        let mut variants = Vec::new();
        for (&kernel, &model) in args.kernel.iter().zip(models) {
            variants.push((kernel, false, model, kernel.name().to_string()));
            if args.compare_generic {
                variants.push((kernel, true, model, format!("{}, generic", kernel.name())));
            }
        }
        variants
    }
}

#[cfg(feature = "gpu")]
pub use run::gpu_bench;

#[cfg(not(feature = "gpu"))]
pub fn gpu_bench(_: GpuBenchArgs) -> Result<(), Failure> {
    Err(Failure {
        code: 1,
        message: "built without the `gpu` feature".into(),
    })
}
