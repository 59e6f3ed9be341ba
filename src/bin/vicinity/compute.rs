//! `vicinity compute`: a light volume from a volume file, written with the input's geometry.

use std::io::IsTerminal;
use std::path::PathBuf;

use clap::Args;
use serde_json::json;

use vicinity::run::{Limits, Output, Part, Plan, Shape};

use crate::args::{
    parse_triple_usize, run_input, EngineArgs, Failure, NeededArgs, RawArgs, SelectArgs,
};

#[derive(Args)]
pub struct ComputeArgs {
    /// Volume file (NRRD .nrrd/.nhdr, NIfTI .nii/.nii.gz/.hdr, MetaImage .mha/.mhd), a directory
    /// of DICOM slices, or a headerless file with --raw-dims and --raw-type.
    input: Option<PathBuf>,
    /// Output light volume, float32 with the input's geometry, in the format its name gives:
    /// .nrrd, .nii, .nii.gz, .mha or .mhd.
    #[arg(short, long, required_unless_present = "sums", conflicts_with = "sums")]
    output: Option<PathBuf>,
    /// Compute only direction shard I of N (I from 0: Slurm's --array=0-7 with
    /// --shard $SLURM_ARRAY_TASK_ID/8) and write its partial sums to --sums, for
    /// `vicinity merge`.
    #[arg(long, value_parser = parse_shard, value_name = "I/N", requires = "sums")]
    shard: Option<[usize; 2]>,
    /// Where a shard's or a brick's partial sums go (see --shard and --part).
    #[arg(long, value_name = "FILE.sums")]
    sums: Option<PathBuf>,
    /// Compute only brick I of the N that --brick X,Y,Z cuts the grid into (I from 0, in x-fastest
    /// order; a job array's task) and write its partial sums to --sums, for `vicinity merge`.
    /// With --shard, only that shard of the brick's directions.
    #[arg(long, value_parser = parse_shard, value_name = "I/N", requires_all = ["sums", "brick"])]
    part: Option<[usize; 2]>,
    #[command(flatten)]
    select: SelectArgs,
    #[command(flatten)]
    needed: NeededArgs,
    #[command(flatten)]
    engine: EngineArgs,
    /// Compress the output's data with gzip (NRRD, MetaImage; a NIfTI is compressed by its
    /// .nii.gz name).
    #[arg(long)]
    gzip: bool,
    /// Print one JSON object describing the run on stdout.
    #[arg(long)]
    json: bool,
    /// No progress bar and no summary line.
    #[arg(long, short)]
    quiet: bool,
    #[command(flatten)]
    raw: RawArgs,
    /// Compute brick by brick, bricks of at most X,Y,Z voxels (each read with a halo of r / spacing
    /// voxels around it); the light volume is the same at every voxel.
    #[arg(long, value_parser = parse_triple_usize, value_name = "X,Y,Z")]
    brick: Option<[usize; 3]>,
    /// Keep the run's memory under this (e.g. 8GiB, 500MiB): when the whole run would not fit,
    /// it is computed in bricks small enough that it does.
    #[arg(long, value_parser = parse_bytes, value_name = "SIZE")]
    memory_limit: Option<u64>,
}

/// `I/N`.
fn parse_shard(s: &str) -> Result<[usize; 2], String> {
    s.split_once('/')
        .and_then(|(i, n)| Some([i.trim().parse().ok()?, n.trim().parse().ok()?]))
        .ok_or_else(|| format!("{s:?}: expected I/N, e.g. 0/8 for the first of 8 shards"))
}

/// A byte count: a number with an optional unit (B, KiB, MiB, GiB, TiB; K, M, G, T and KB, MB,
/// GB, TB are taken as the binary units too).
fn parse_bytes(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (number, unit) = t.split_at(split);
    let shift = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 0,
        "k" | "kb" | "kib" => 10,
        "m" | "mb" | "mib" => 20,
        "g" | "gb" | "gib" => 30,
        "t" | "tb" | "tib" => 40,
        _ => return Err(format!("{s:?}: expected a size such as 8GiB or 500MiB")),
    };
    match number.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v * ((1u64 << shift) as f64) < 1.8e19 => {
            Ok((v * (1u64 << shift) as f64) as u64)
        }
        _ => Err(format!(
            "{s:?}: expected a positive size such as 8GiB or 500MiB"
        )),
    }
}

/// The process's peak resident memory so far (Linux VmHWM), in bytes.
fn peak_resident() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb << 10)
}

/// A progress bar drawn with `template` on stderr where it is a terminal (none when `quiet`).
pub(crate) fn progress_bar(quiet: bool, template: &str) -> Option<indicatif::ProgressBar> {
    (!quiet && std::io::stderr().is_terminal()).then(|| {
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(indicatif::ProgressStyle::with_template(template).expect("valid template"));
        bar
    })
}

/// Runs `run` with a progress callback that drives a bar of sweeps on a terminal (none when
/// `quiet`), cleared when it returns.
fn with_progress<T>(quiet: bool, run: impl FnOnce(&mut dyn FnMut(usize, usize)) -> T) -> T {
    let bar = progress_bar(quiet, "{spinner} sweeps {pos}/{len} {wide_bar} {eta}");
    let out = run(&mut |done, total| {
        if let Some(bar) = &bar {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        }
    });
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    out
}

pub fn compute(args: ComputeArgs) -> Result<(), Failure> {
    // A job array's task that forgot --sums would compute the whole run, once per task.
    if args.sums.is_none() && (args.shard.is_some() || args.part.is_some()) {
        let flag = if args.shard.is_some() {
            "--shard"
        } else {
            "--part"
        };
        return Err(crate::args::usage(format!(
            "{flag} computes partial sums for `vicinity merge`: give --sums FILE.sums (not -o)"
        )));
    }
    if let Some(sums) = args.sums.clone() {
        if args.shard.is_none() && args.part.is_none() {
            return Err(crate::args::usage(
                "--sums needs --shard I/N or --part I/N (with --brick)",
            ));
        }
        return compute_shard(&args, args.shard.unwrap_or([0, 1]), &sums);
    }
    let output = args
        .output
        .clone()
        .expect("clap requires -o without --sums");
    // Refuse an unknown output name before `--tf` or the built-in volume is read (the plan
    // checks it again, for library callers).
    vicinity::io::Format::for_output_gzip(&output, args.gzip)?;
    let params = args.engine.params(args.needed.needed()?);
    let input = run_input(&args.input, &args.select, &args.raw)?;
    let limits = Limits {
        memory_limit: args.memory_limit,
        brick: args.brick,
    };
    let target = Output::Light {
        path: output,
        gzip: args.gzip,
    };
    let plan = Plan::new(input, &params, args.engine.backend, limits, target)?;
    let engine = args.engine.engine()?;
    let outcome = with_progress(args.quiet, |progress| plan.run(engine, progress))?;
    if !args.quiet && !args.json {
        for w in &outcome.warnings {
            note!("vicinity: warning: {w}");
        }
    }
    let peak = peak_resident();
    match (&outcome.stats, plan.shape()) {
        (Some(stats), _) => report_whole(&args, &plan, stats, peak)?,
        (None, Shape::Bricked { .. }) => report_bricked(&args, &plan, &outcome, engine, peak)?,
        (None, _) => unreachable!("a whole run reports its statistics"),
    }
    Ok(())
}

/// The report of a whole run: one JSON object, or a line on stderr.
fn report_whole(
    args: &ComputeArgs,
    plan: &Plan,
    stats: &vicinity::RunStats,
    peak: Option<u64>,
) -> Result<(), Failure> {
    let params = plan.params();
    let (input_name, output, voxels) = (
        plan.input_name(),
        plan.output().expect("compute writes a file"),
        plan.voxels(),
    );
    let rate = stats.voxel_directions_per_second();
    let subset = stats.subset.as_ref();
    let gpu = stats.gpu.as_ref();
    if args.json {
        let report = json!({
            "input": input_name,
            "output": output.display().to_string(),
            "backend": stats.backend.name(),
            "adapter": gpu.map(|g| &g.adapter),
            "dims": stats.dims,
            "spacing": plan.spacing(),
            "directions": stats.directions,
            "sweeps": stats.sweeps,
            "radius": stats.radius,
            "radius_voxels": stats.radius_voxels,
            "occlusion": params.occlusion.name(),
            "step_heuristic": params.step_heuristic.is_some(),
            "threads": rayon::current_num_threads(),
            "seconds": stats.seconds,
            "voxel_directions_per_second": rate,
            "overflowed_lines": gpu.map(|g| g.overflowed_lines),
            "ring_depth": gpu.map(|g| g.ring_depth),
            "warnings": stats.warnings,
            "voxels": voxels,
            "voxels_computed": subset.map_or(voxels as usize, |s| s.computed),
            "voxels_skipped": subset.map_or(0, |s| s.skipped),
            "crop_box": subset.map(|s| s.bounds),
            "crop_box_voxels": subset.map(|s| s.box_voxels),
            "lowest_needed_value": subset.and_then(|s| s.lowest),
            "bricks": 1,
            "peak_resident_bytes": peak,
        });
        out!("{report}");
    } else if !args.quiet {
        let [x, y, z] = stats.dims;
        note!(
            "{input_name}: {x}×{y}×{z} voxels, {} directions ({} sweeps), r = {:.4} ({} voxel widths), {} backend: {:.3} s ({rate:.3e} voxel-directions/s) -> {}",
            stats.directions,
            stats.sweeps,
            stats.radius,
            stats.radius_voxels,
            stats.backend,
            stats.seconds,
            output.display()
        );
        if let Some(sub) = subset {
            note!(
                "  computed {} of {} voxels ({:.1}%; the rest hold 1), sweeps cropped to {} voxels",
                sub.computed,
                voxels,
                100.0 * sub.computed as f64 / voxels as f64,
                sub.box_voxels
            );
        }
    }
    Ok(())
}

/// The report of a bricked run (see [`vicinity::brick`]): one JSON object, or a line on stderr.
fn report_bricked(
    args: &ComputeArgs,
    plan: &Plan,
    outcome: &vicinity::run::Outcome,
    engine: &vicinity::Engine,
    peak: Option<u64>,
) -> Result<(), Failure> {
    let Shape::Bricked {
        size,
        halo,
        bricks,
        read_by_brick,
        memory_estimate,
    } = plan.shape()
    else {
        unreachable!("a bricked plan")
    };
    let params = plan.params();
    let (input_name, output, dims, spacing) = (
        plan.input_name(),
        plan.output().expect("compute writes a file"),
        plan.dims(),
        plan.spacing(),
    );
    let seconds = outcome.seconds;
    if args.json {
        let report = json!({
            "input": input_name,
            "output": output.display().to_string(),
            "backend": engine.backend().name(),
            "adapter": engine.adapter(),
            "dims": dims,
            "spacing": spacing,
            "directions": params.directions,
            "radius": params.resolve(spacing)?.radius,
            "occlusion": params.occlusion.name(),
            "step_heuristic": params.step_heuristic.is_some(),
            "threads": rayon::current_num_threads(),
            "seconds": seconds,
            "warnings": outcome.warnings,
            "voxels": plan.voxels(),
            "bricks": bricks,
            "brick_size": size,
            "halo": halo,
            "input_read_by_brick": read_by_brick,
            "memory_estimate_bytes": memory_estimate,
            "memory_limit_bytes": args.memory_limit,
            "peak_resident_bytes": peak,
        });
        out!("{report}");
    } else if !args.quiet {
        let [x, y, z] = dims;
        note!(
            "{input_name}: {x}×{y}×{z} voxels in {bricks} bricks of at most {size:?} (halo {halo:?}{}), {} directions, {} backend: {seconds:.3} s, peak memory {} -> {}",
            if read_by_brick { ", each read from the file" } else { "" },
            params.directions,
            engine.backend(),
            peak.map_or("unknown".into(), vicinity::brick::human),
            output.display()
        );
    }
    Ok(())
}

/// `compute --shard I/N --sums FILE`: the partial sums of one direction shard; with `--brick
/// X,Y,Z --part I/N`, of one brick only (read from the file by itself where the input's layout
/// allows: see [`vicinity::io::layout`]).
fn compute_shard(
    args: &ComputeArgs,
    [index, count]: [usize; 2],
    path: &std::path::Path,
) -> Result<(), Failure> {
    if args.memory_limit.is_some() || (args.brick.is_some() && args.part.is_none()) {
        return Err(Failure {
            code: 2,
            message: "partial sums are of one brick at a time: give --brick X,Y,Z with --part I/N \
                      (and --shard J/M to split its directions), not --memory-limit"
                .into(),
        });
    }
    let params = args.engine.params(args.needed.needed()?);
    let part = args
        .part
        .zip(args.brick)
        .map(|([index, count], size)| Part { index, count, size });
    let target = Output::Sums {
        path: path.to_path_buf(),
        shard: [index, count],
        part,
    };
    let input = run_input(&args.input, &args.select, &args.raw)?;
    let plan = Plan::new(
        input,
        &params,
        args.engine.backend,
        Limits::default(),
        target,
    )?;
    let engine = args.engine.engine()?;
    let outcome = with_progress(args.quiet, |progress| plan.run(engine, progress))?;
    let stats = outcome
        .stats
        .as_ref()
        .expect("a shard reports its statistics");
    let backend = stats.backend;
    let (described, read_by_brick) = match plan.shape() {
        Shape::Part {
            part,
            brick,
            read_by_brick,
        } => (
            Some((
                format!(" brick {}/{} {:?},", part.index, part.count, brick.core),
                json!({
                    "part": [part.index, part.count],
                    "box": brick.core,
                    "grown": brick.grown,
                }),
            )),
            read_by_brick,
        ),
        _ => (None, false),
    };
    let input_name = plan.input_name();
    if args.json {
        let mut report = json!({
            "input": input_name,
            "sums": path.display().to_string(),
            "shard": [index, count],
            "sweeps": stats.sweeps,
            "directions": params.directions,
            "backend": backend.name(),
            "seconds": stats.seconds,
            "input_read_by_brick": read_by_brick,
            "peak_resident_bytes": peak_resident(),
        });
        if let (Some((_, extra)), Some(obj)) = (&described, report.as_object_mut()) {
            obj.extend(extra.as_object().expect("an object").clone());
        }
        out!("{report}");
    } else if !args.quiet {
        note!(
            "{input_name}:{} shard {index}/{count} ({} of {} sweeps), {backend} backend: {:.3} s -> {}",
            described.as_ref().map_or("", |(text, _)| text.as_str()),
            stats.sweeps,
            params.directions / 2,
            stats.seconds,
            path.display()
        );
    }
    Ok(())
}

#[derive(Args)]
pub struct MergeArgs {
    /// The sums files of every shard of one run (`compute --shard I/N --sums FILE`), in any
    /// order.
    #[arg(required = true)]
    sums: Vec<PathBuf>,
    /// Output light volume, in the format its name gives (.nrrd, .nii, .nii.gz, .mha, .mhd).
    #[arg(short, long)]
    output: PathBuf,
    /// Compress the output's data with gzip (NRRD, MetaImage).
    #[arg(long)]
    gzip: bool,
}

/// `vicinity merge`: checks that the shards are those of one run, each once, adds them in shard
/// order and writes the light volume ([`vicinity::run::Merge`]).
pub fn merge(args: MergeArgs) -> Result<(), Failure> {
    let output = Output::Light {
        path: args.output.clone(),
        gzip: args.gzip,
    };
    let merge = vicinity::run::Merge::new(args.sums, output)?;
    merge.run()?;
    let what = if merge.is_bricked() {
        "parts"
    } else {
        "shards"
    };
    note!(
        "merged {} {what} -> {}",
        merge.files(),
        args.output.display()
    );
    Ok(())
}
