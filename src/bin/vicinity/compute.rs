//! `vicinity compute`: a light volume from a volume file, written with the input's geometry.

use std::io::IsTerminal;
use std::path::PathBuf;

use clap::Args;
use serde_json::json;

use crate::args::{
    check_output_before_run, parse_triple_usize, read_input_with_sources, EngineArgs, Failure,
    NeededArgs, RawArgs, SelectArgs,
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
    /// Where a shard's partial sums go (see --shard).
    #[arg(long, value_name = "FILE.sums", requires = "shard")]
    sums: Option<PathBuf>,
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

fn progress_bar(quiet: bool) -> Option<indicatif::ProgressBar> {
    (!quiet && std::io::stderr().is_terminal()).then(|| {
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} sweeps {pos}/{len} {wide_bar} {eta}",
            )
            .expect("valid template"),
        );
        bar
    })
}

/// Runs `run` with a progress callback that drives a bar of sweeps on a terminal (none when
/// `quiet`), cleared when it returns.
fn with_progress<T>(quiet: bool, run: impl FnOnce(&mut dyn FnMut(usize, usize)) -> T) -> T {
    let bar = progress_bar(quiet);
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

/// Names the input file in a library error that lacks it (non-finite samples).
fn origin(input: &Option<PathBuf>) -> impl Fn(vicinity::Error) -> vicinity::Error + Copy + '_ {
    move |e| match input {
        Some(p) => e.with_origin(p),
        None => e,
    }
}

pub fn compute(args: ComputeArgs) -> Result<(), Failure> {
    if let (Some(shard), Some(sums)) = (args.shard, args.sums.clone()) {
        return compute_shard(&args, shard, &sums);
    }
    let output = args
        .output
        .clone()
        .expect("clap requires -o without --sums");
    // Refuse an unknown output name before spending the run.
    vicinity::io::Format::for_output_gzip(&output, args.gzip)?;
    let (volume, input_name, sources) =
        read_input_with_sources(&args.input, &args.select, &args.raw)?;
    // No output file may be one of the files just read (the header, a data file, a slice).
    check_output_before_run(&output, args.gzip, &volume, &sources)?;
    let params = args.engine.params(args.needed.needed()?);
    let with_origin = origin(&args.input);
    let brick = match (args.brick, args.memory_limit) {
        (Some(size), _) => Some(size),
        (None, Some(limit)) => {
            let backend = args.engine.backend;
            let size = vicinity::brick::brick_size_within(&volume, &params, backend, limit)
                .map_err(with_origin)?;
            (size != volume.dims()).then_some(size)
        }
        (None, None) => None,
    };
    // Bad input is refused before a device is opened (drivers may print on opening).
    match brick {
        None => vicinity::Engine::check(&volume, &params).map_err(with_origin)?,
        Some(_) => vicinity::Engine::check_inputs(&volume, &params).map_err(with_origin)?,
    }
    let engine = args.engine.engine()?;
    if let Some(size) = brick {
        return compute_bricked(&args, &output, &volume, &input_name, &params, engine, size);
    }
    let run = with_progress(args.quiet, |progress| {
        engine.run(&volume, &params, Default::default(), progress)
    });
    let (light, stats) = run.map_err(with_origin)?;
    if !args.quiet && !args.json {
        for w in &stats.warnings {
            note!("vicinity: warning: {w}");
        }
    }
    vicinity::io::write(&output, &light.into_volume()?, args.gzip)?;
    let rate = stats.voxel_directions_per_second();
    let peak = peak_resident();
    let subset = stats.subset.as_ref();
    let gpu = stats.gpu.as_ref();
    if args.json {
        let report = json!({
            "input": input_name,
            "output": output.display().to_string(),
            "backend": stats.backend.name(),
            "adapter": gpu.map(|g| &g.adapter),
            "dims": stats.dims,
            "spacing": volume.spacing(),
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
            "voxels": volume.len(),
            "voxels_computed": subset.map_or(volume.len(), |s| s.computed),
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
                volume.len(),
                100.0 * sub.computed as f64 / volume.len() as f64,
                sub.box_voxels
            );
        }
    }
    Ok(())
}

/// `compute` brick by brick (see [`vicinity::brick`]).
fn compute_bricked(
    args: &ComputeArgs,
    output: &std::path::Path,
    volume: &vicinity::Volume,
    input_name: &str,
    params: &vicinity::Params,
    engine: &vicinity::Engine,
    size: [usize; 3],
) -> Result<(), Failure> {
    use vicinity::brick;
    let with_origin = origin(&args.input);
    let halo = brick::halo(params, volume.spacing()).map_err(with_origin)?;
    let bricks = brick::Brick::plan(volume.dims(), size, halo).map_err(with_origin)?;
    let estimate = brick::bricked_memory(volume, params, engine.backend(), size)?;
    let start = std::time::Instant::now();
    let options = vicinity::RunOptions::default();
    let light = with_progress(args.quiet, |progress| {
        brick::compute_bricked(engine, volume, params, options, size, progress)
    })
    .map_err(with_origin)?;
    let seconds = start.elapsed().as_secs_f64();
    if !args.quiet && !args.json {
        for w in engine.warnings() {
            note!("vicinity: warning: {w}");
        }
    }
    vicinity::io::write(output, &light.into_volume()?, args.gzip)?;
    let peak = peak_resident();
    if args.json {
        let report = json!({
            "input": input_name,
            "output": output.display().to_string(),
            "backend": engine.backend().name(),
            "adapter": engine.adapter(),
            "dims": volume.dims(),
            "spacing": volume.spacing(),
            "directions": params.directions,
            "radius": params.resolve(volume.spacing())?.radius,
            "occlusion": params.occlusion.name(),
            "step_heuristic": params.step_heuristic.is_some(),
            "threads": rayon::current_num_threads(),
            "seconds": seconds,
            "warnings": engine.warnings(),
            "voxels": volume.len(),
            "bricks": bricks.len(),
            "brick_size": size,
            "halo": halo,
            "memory_estimate_bytes": estimate,
            "memory_limit_bytes": args.memory_limit,
            "peak_resident_bytes": peak,
        });
        out!("{report}");
    } else if !args.quiet {
        let [x, y, z] = volume.dims();
        note!(
            "{input_name}: {x}×{y}×{z} voxels in {} bricks of at most {size:?} (halo {halo:?}), {} directions, {} backend: {seconds:.3} s, peak memory {} -> {}",
            bricks.len(),
            params.directions,
            engine.backend(),
            peak.map_or("unknown".into(), brick::human),
            output.display()
        );
    }
    Ok(())
}

/// `compute --shard I/N --sums FILE`: the partial sums of one direction shard.
fn compute_shard(
    args: &ComputeArgs,
    [index, count]: [usize; 2],
    path: &std::path::Path,
) -> Result<(), Failure> {
    use vicinity::io::sums;
    if args.brick.is_some() || args.memory_limit.is_some() {
        return Err(Failure {
            code: 2,
            message: "--shard with --brick or --memory-limit is not supported (yet): run the \
                      shards whole, or the bricks with all directions"
                .into(),
        });
    }
    let (volume, input_name, sources) =
        read_input_with_sources(&args.input, &args.select, &args.raw)?;
    vicinity::io::check_not_input(&[path.to_path_buf()], &sources)?;
    vicinity::io::probe_output(path)?;
    let params = args.engine.params(args.needed.needed()?);
    let with_origin = origin(&args.input);
    vicinity::Engine::check(&volume, &params).map_err(with_origin)?;
    let set = vicinity::DirectionSet::icosphere(params.directions)?;
    let shard = set.shard(index, count)?;
    let engine = args.engine.engine()?;
    let options = vicinity::RunOptions {
        directions: Some(&shard),
        ..Default::default()
    };
    let (values, stats) = with_progress(args.quiet, |progress| {
        engine.run_sums(&volume, &params, options, progress)
    })
    .map_err(with_origin)?;
    let file = sums::ShardSums::of(
        &volume,
        &params,
        &set,
        [index, count],
        stats.backend,
        values,
    )?;
    sums::write(path, &file)?;
    if args.json {
        out!(
            "{}",
            json!({
                "input": input_name,
                "sums": path.display().to_string(),
                "shard": [index, count],
                "sweeps": stats.sweeps,
                "directions": params.directions,
                "backend": stats.backend.name(),
                "seconds": stats.seconds,
            })
        );
    } else if !args.quiet {
        note!(
            "{input_name}: shard {index}/{count} ({} of {} sweeps), {} backend: {:.3} s -> {}",
            stats.sweeps,
            set.pairs().len(),
            stats.backend,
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
/// order and writes the light volume.
pub fn merge(args: MergeArgs) -> Result<(), Failure> {
    use vicinity::io::sums;
    vicinity::io::Format::for_output_gzip(&args.output, args.gzip)?;
    let outputs = vicinity::io::output_files(&args.output, args.gzip);
    vicinity::io::check_not_input(&outputs, &args.sums)?;
    let shards = args
        .sums
        .iter()
        .map(|p| Ok((p.clone(), sums::read(p)?)))
        .collect::<vicinity::Result<Vec<_>>>()?;
    let shards = sums::check_shards(shards)?;
    let light = sums::merge(&shards);
    vicinity::io::check_output(&args.output, light.dims, &light.geometry, args.gzip)?;
    vicinity::io::write(&args.output, &light.into_volume()?, args.gzip)?;
    note!(
        "merged {} shards -> {}",
        shards.len(),
        args.output.display()
    );
    Ok(())
}
