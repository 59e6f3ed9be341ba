//! `vicinity gpu-trace`: what the sweep kernel asks of memory, from the trace model
//! (`vicinity::gpu::trace`), with no GPU.

use clap::{Args, ValueEnum};
use serde_json::json;
use vicinity::{Params, Radius};

use crate::args::{parse_edge, Failure};

/// The sweep kernels, as the command line names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum KernelArg {
    /// 32 neighbouring line keys a workgroup stepping through the same t, the stack in workgroup
    /// memory, both senses of a line in one pass (`shaders/lockstep.wgsl`, the default on
    /// hardware).
    Lockstep,
    /// The lockstep kernel with a pass per sense (its default on lavapipe).
    LockstepApart,
    /// Each invocation walks its own line from its own end, the ring in private memory
    /// (`shaders/sweep.wgsl`).
    Line,
}

#[cfg(feature = "gpu")]
impl KernelArg {
    /// The run's options for this kernel.
    pub fn options(self) -> vicinity::gpu::GpuOptions {
        use vicinity::gpu::sweep::SweepKernel;
        let (kernel, together) = match self {
            KernelArg::Lockstep => (SweepKernel::Lockstep, true),
            KernelArg::LockstepApart => (SweepKernel::Lockstep, false),
            KernelArg::Line => (SweepKernel::Line, false),
        };
        vicinity::gpu::GpuOptions {
            kernel,
            senses_together: Some(together),
            ..Default::default()
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            KernelArg::Lockstep => "lockstep",
            KernelArg::LockstepApart => "lockstep-apart",
            KernelArg::Line => "line",
        }
    }
}

#[derive(Args)]
pub struct GpuTraceArgs {
    /// Edge of the synthetic CT phantom (256 gives 256³).
    #[arg(long, default_value_t = 256, value_parser = parse_edge)]
    size: usize,
    /// Sweeps traced for the direction mix, spread evenly over the run's directions (the axis and
    /// diagonal sweeps are traced as well, for their own rows).
    #[arg(long, default_value_t = 8)]
    sweeps: usize,
    /// Directions of the run the figures stand for (its host counts and totals).
    #[arg(long, default_value_t = 2562)]
    directions: usize,
    /// Radius r in voxel widths.
    #[arg(long, default_value_t = 100.0)]
    radius: f64,
    /// The kernels to model, side by side.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "lockstep,line"
    )]
    kernel: Vec<KernelArg>,
    /// DRAM bandwidth in TB/s for the DRAM-bound time estimate (H100 SXM: 3.35).
    #[arg(long, default_value_t = 3.35)]
    bandwidth: f64,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    json: bool,
}

#[cfg(feature = "gpu")]
pub fn gpu_trace(args: GpuTraceArgs) -> Result<(), Failure> {
    let mut reports = Vec::new();
    for kernel in &args.kernel {
        reports.push(trace_kernel(&args, *kernel)?);
    }
    if args.json {
        out!("{}", json!({ "kernels": reports }));
    }
    Ok(())
}

/// The model's report of one kernel (printed as tables unless --json).
#[cfg(feature = "gpu")]
fn trace_kernel(args: &GpuTraceArgs, choice: KernelArg) -> Result<serde_json::Value, Failure> {
    use vicinity::field::Field;
    use vicinity::gpu::trace::{self, SweepClass, SweepTrace};
    use vicinity::DirectionSet;

    let volume = vicinity::synthetic::phantom(args.size);
    let field = Field::new(&volume)?;
    let params = Params {
        radius: Radius::Voxels(args.radius),
        directions: args.directions,
        ..Params::default()
    };
    let resolved = params.resolve(field.spacing)?;
    let run = DirectionSet::icosphere(args.directions)?;
    let pairs = run.pairs();
    let count = args.sweeps.clamp(1, pairs.len());
    let mix: Vec<_> = (0..count).map(|i| pairs[i * pairs.len() / count]).collect();
    let mut traced = mix.clone();
    traced.extend(vicinity::bench::axis_pairs());
    traced.extend(&vicinity::bench::diagonal_pairs()[..1]);
    let dirs = DirectionSet::from_pairs(&traced)?;
    // The traced sweeps get the run's ring depth (the deepest any of its sweeps needs).
    let run_model = trace::Model::new(&field, &run, &resolved, choice.options());
    let options = vicinity::gpu::GpuOptions {
        ring_depth: Some(run_model.depth),
        ..choice.options()
    };
    let model = trace::Model::new(&field, &dirs, &resolved, options);
    let started = std::time::Instant::now();
    let traces = trace::trace_sweeps(&field, &dirs, &resolved, options);
    let seconds = started.elapsed().as_secs_f64();
    let voxels = volume.len() as f64;

    let mut classes: Vec<SweepClass> = traces.iter().map(|t| t.class).collect();
    classes.sort();
    classes.dedup();
    let mut rows: Vec<_> = classes
        .iter()
        .map(|&c| {
            let group: Vec<&SweepTrace> = traces.iter().filter(|t| t.class == c).collect();
            class_row(c.name(), &group, voxels)
        })
        .collect();
    let mix_traces: Vec<&SweepTrace> = traces[..count].iter().collect();
    let mix_row = class_row(
        format!("direction mix ({count} sweeps)"),
        &mix_traces,
        voxels,
    );
    rows.push(mix_row.clone());
    let mix = SweepTrace::total(mix_traces.iter().copied()).expect("the mix has a sweep");
    let sites = site_rows(&mix, options.kernel, count, voxels);
    // The whole run's host figures (its every sweep's tables, none of them traced).
    let host = run_model.host_counts(options);
    let run_voxel_sweeps = voxels * pairs.len() as f64;
    let dram = mix_row["dram_bytes_estimate"].as_f64().unwrap_or(0.0) * run_voxel_sweeps;
    let estimate_s = dram / (args.bandwidth * 1e12);
    let report = json!({
        "kernel": choice.name(),
        "volume": format!("phantom {0}³", args.size),
        "radius": args.radius,
        "window_k": resolved.lag(0),
        "ring_depth": model.depth,
        "run_sweeps": pairs.len(),
        "classes": rows,
        "sites": sites,
        "host": {
            "dispatches": host.dispatches,
            "clears": host.clears,
            "submits": host.submits,
            "waits": host.waits,
        },
        "estimate": {
            "dram_bytes_run": dram,
            "bandwidth_tb_s": args.bandwidth,
            "dram_bound_seconds": estimate_s,
        },
        "model_seconds": seconds,
    });
    if !args.json {
        print_report(args, &report, traces.len())?;
    }
    Ok(report)
}

/// A row of figures per voxel and sweep for `group` (the sweeps it adds up) of a volume of
/// `voxels`.
#[cfg(feature = "gpu")]
fn class_row(
    name: String,
    group: &[&vicinity::gpu::trace::SweepTrace],
    voxels: f64,
) -> serde_json::Value {
    use vicinity::gpu::layout::Site;
    use vicinity::gpu::trace::{self, SweepTrace};
    let t = SweepTrace::total(group.iter().copied()).expect("a group has a sweep");
    let n = group.len();
    let per = |x: u64| x as f64 / (voxels * n as f64);
    let site = |s: Site| t.ring[Site::ALL.iter().position(|&x| x == s).unwrap()];
    let ratio = |s: Site| {
        let x = site(s);
        x.sectors as f64 / x.requests.max(1) as f64
    };
    json!({
        "class": name,
        "sweeps": n,
        "global_bytes": per(trace::SECTOR * t.global_sectors()),
        "local_bytes": per(trace::SECTOR * t.local_sectors()),
        "workgroup_requests": per(t.workgroup_requests()),
        "requests": per(t.requests()),
        "rank_sectors_per_request": ratio(Site::Rank),
        "normal_sectors_per_request": ratio(Site::NormalX),
        "sum_sectors_per_request": ratio(Site::SumLoad),
        "lane_utilisation": t.lane_utilisation(),
        "warps_per_sweep": t.warps as f64 / n as f64,
        "dram_bytes_estimate": per(t.dram_bytes()),
        "overflowed_walks": t.overflowed,
    })
}

/// Each access site's figures per voxel and sweep over the `count` sweeps of the mix.
#[cfg(feature = "gpu")]
fn site_rows(
    mix: &vicinity::gpu::trace::SweepTrace,
    kernel: vicinity::gpu::sweep::SweepKernel,
    count: usize,
    voxels: f64,
) -> Vec<serde_json::Value> {
    use vicinity::gpu::layout::{Site, Space};
    use vicinity::gpu::sweep::SweepKernel;
    let per = |x: u64| x as f64 / (voxels * count as f64);
    Site::ALL
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let (r, f) = (mix.ring[i], mix.fallback[i]);
            let memory = match s.space() {
                Space::Stack if kernel == SweepKernel::Lockstep => "stack (workgroup)",
                Space::Stack => "ring (private)",
                Space::Tables => "tables",
                Space::Ranks => "ranks",
                Space::Normals => "normals",
                Space::Sums => "sums",
            };
            json!({
                "site": s.name(),
                "memory": memory,
                "store": s.is_store(),
                "accesses": per(r.accesses + f.accesses),
                "requests": per(r.requests + f.requests),
                "sectors_per_request": r.sectors as f64 / r.requests.max(1) as f64,
                "bytes": per(vicinity::gpu::trace::SECTOR * (r.sectors + f.sectors)),
            })
        })
        .collect()
}

/// The report as tables: the classes, the sites, the host counts and the estimate.
#[cfg(feature = "gpu")]
fn print_report(
    args: &GpuTraceArgs,
    report: &serde_json::Value,
    traced: usize,
) -> Result<(), Failure> {
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(0.0);
    let run_sweeps = report["run_sweeps"].as_u64().unwrap_or(0);
    out!(
        "## trace model of the {} kernel: phantom {}³, r = {}, K = {}, stack depth {}, {run_sweeps} sweeps of a {}-direction run; {traced} traced in {:.1} s",
        report["kernel"].as_str().unwrap_or(""),
        args.size,
        args.radius,
        report["window_k"],
        report["ring_depth"],
        args.directions,
        f(report, "model_seconds"),
    );
    out!("Per voxel and sweep (both senses); sectors are 32 B, grouped per warp of 32 lanes, step and pass (exact under that grouping). DRAM is an estimate.");
    out!("| sweeps | n | global B requested | stack: local B, workgroup requests | requests | sectors/request rank, normal, sum | lanes busy | warps/sweep | DRAM B (estimate) | overflowed walks |");
    out!("|---|---|---|---|---|---|---|---|---|---|");
    for r in report["classes"].as_array().into_iter().flatten() {
        out!(
            "| {} | {} | {:.0} | {:.0}, {:.2} | {:.1} | {:.1}, {:.1}, {:.1} | {:.0}% | {:.0} | {:.0} | {} |",
            r["class"].as_str().unwrap_or(""),
            r["sweeps"],
            f(r, "global_bytes"),
            f(r, "local_bytes"),
            f(r, "workgroup_requests"),
            f(r, "requests"),
            f(r, "rank_sectors_per_request"),
            f(r, "normal_sectors_per_request"),
            f(r, "sum_sectors_per_request"),
            100.0 * f(r, "lane_utilisation"),
            f(r, "warps_per_sweep"),
            f(r, "dram_bytes_estimate"),
            r["overflowed_walks"]
        );
    }
    out!("");
    out!("Sites, direction mix, per voxel and sweep:");
    out!("| site | memory | accesses | requests | sectors/request | bytes |");
    out!("|---|---|---|---|---|---|");
    for s in report["sites"].as_array().into_iter().flatten() {
        if f(s, "accesses") == 0.0 {
            continue;
        }
        out!(
            "| {}{} | {} | {:.2} | {:.3} | {:.1} | {:.1} |",
            s["site"].as_str().unwrap_or(""),
            if s["store"].as_bool() == Some(true) {
                " (store)"
            } else {
                ""
            },
            s["memory"].as_str().unwrap_or(""),
            f(s, "accesses"),
            f(s, "requests"),
            f(s, "sectors_per_request"),
            f(s, "bytes")
        );
    }
    out!("");
    let host = &report["host"];
    out!(
        "host, {run_sweeps} sweeps: {} dispatches, {} clears, {} submits, {} blocking waits",
        host["dispatches"],
        host["clears"],
        host["submits"],
        host["waits"]
    );
    let estimate = &report["estimate"];
    out!(
        "estimate: {:.1} GB from DRAM for the run, {:.3} s if DRAM-bound at {} TB/s (an estimate, not a measurement)",
        f(estimate, "dram_bytes_run") / 1e9,
        f(estimate, "dram_bound_seconds"),
        args.bandwidth
    );
    out!("");
    Ok(())
}

#[cfg(not(feature = "gpu"))]
pub fn gpu_trace(_: GpuTraceArgs) -> Result<(), Failure> {
    Err(Failure {
        code: 1,
        message: "built without the `gpu` feature".into(),
    })
}
