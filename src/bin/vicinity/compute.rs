//! `vicinity compute`: a light volume from a volume file, written with the input's geometry.

use std::io::IsTerminal;
use std::path::PathBuf;

use clap::Args;
use serde_json::json;

use crate::args::{
    check_output_before_run, open_layout, parse_triple_usize, read_input_with_sources, EngineArgs,
    Failure, NeededArgs, RawArgs, SelectArgs,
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
    // Refuse an unknown output name before spending the run.
    vicinity::io::Format::for_output_gzip(&output, args.gzip)?;
    let params = args.engine.params(args.needed.needed()?);
    let with_origin = origin(&args.input);
    // A bricked run of a file whose samples lie uncompressed reads it a brick at a time.
    if args.brick.is_some() || args.memory_limit.is_some() {
        if let Some(layout) = open_layout(&args.input, &args.select, &args.raw)? {
            let size = brick_size(&args, &layout, &params).map_err(with_origin)?;
            if size != layout.dims {
                let input = Input {
                    name: layout.path.display().to_string(),
                    sources: layout.sources(),
                    read_by_brick: true,
                };
                return compute_bricked(&args, &output, &layout, &input, &params, size);
            }
        }
    }
    let (volume, input_name, sources) =
        read_input_with_sources(&args.input, &args.select, &args.raw)?;
    // No output file may be one of the files just read (the header, a data file, a slice).
    check_output_before_run(&output, args.gzip, &volume, &sources)?;
    let brick = brick_size(&args, &volume, &params).map_err(with_origin)?;
    if brick != volume.dims() || args.brick.is_some() {
        volume.check_finite().map_err(with_origin)?;
        let input = Input {
            name: input_name,
            sources,
            read_by_brick: false,
        };
        return compute_bricked(&args, &output, &volume, &input, &params, brick);
    }
    // Bad input is refused before a device is opened (drivers may print on opening).
    vicinity::Engine::check(&volume, &params).map_err(with_origin)?;
    let engine = args.engine.engine()?;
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

/// The brick size `--brick` gives, or the largest within `--memory-limit` (the whole grid when
/// the whole run fits, or neither is given).
fn brick_size(
    args: &ComputeArgs,
    source: &dyn vicinity::brick::BrickSource,
    params: &vicinity::Params,
) -> vicinity::Result<[usize; 3]> {
    match (args.brick, args.memory_limit) {
        (Some(size), _) => Ok(size),
        (None, Some(limit)) => {
            vicinity::brick::brick_size_within(source, params, args.engine.backend, limit)
        }
        (None, None) => Ok(source.dims()),
    }
}

/// The input of a bricked run, as the report names it.
struct Input {
    name: String,
    /// Every file read: what no output may overwrite.
    sources: Vec<PathBuf>,
    /// Whether bricks are read from the file (else from the volume in memory).
    read_by_brick: bool,
}

/// `compute` brick by brick (see [`vicinity::brick`]), from a volume in memory or from a file
/// read a brick at a time, the output written a brick at a time.
fn compute_bricked(
    args: &ComputeArgs,
    output: &std::path::Path,
    source: &dyn vicinity::brick::BrickSource,
    input: &Input,
    params: &vicinity::Params,
    size: [usize; 3],
) -> Result<(), Failure> {
    use vicinity::brick;
    let with_origin = origin(&args.input);
    let dims = source.dims();
    let spacing = source.geometry().spacing;
    // Bad input is refused before a device is opened (the samples are checked brick by brick).
    vicinity::Engine::check_params(params, spacing).map_err(with_origin)?;
    let halo = brick::halo(params, spacing).map_err(with_origin)?;
    let bricks = brick::Brick::plan(dims, size, halo)
        .map_err(with_origin)?
        .len();
    let backend = args.engine.backend;
    let estimate = brick::bricked_memory(source, params, backend, size)?;
    vicinity::io::check_not_input(
        &vicinity::io::output_files(output, args.gzip),
        &input.sources,
    )?;
    let mut out =
        vicinity::io::bricked::BrickedOutput::create(output, dims, source.geometry(), args.gzip)?;
    let engine = args.engine.engine()?;
    let start = std::time::Instant::now();
    let options = vicinity::RunOptions::default();
    with_progress(args.quiet, |progress| {
        brick::compute_bricks(
            engine,
            source,
            params,
            options,
            size,
            progress,
            &mut |core, b| out.write_box(core, b),
        )
    })
    .map_err(with_origin)?;
    out.finish()?;
    let seconds = start.elapsed().as_secs_f64();
    if !args.quiet && !args.json {
        for w in engine.warnings() {
            note!("vicinity: warning: {w}");
        }
    }
    let peak = peak_resident();
    let voxels = dims.iter().map(|&n| n as u64).product::<u64>();
    let (input_name, streamed) = (&input.name, input.read_by_brick);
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
            "warnings": engine.warnings(),
            "voxels": voxels,
            "bricks": bricks,
            "brick_size": size,
            "halo": halo,
            "input_read_by_brick": streamed,
            "memory_estimate_bytes": estimate,
            "memory_limit_bytes": args.memory_limit,
            "peak_resident_bytes": peak,
        });
        out!("{report}");
    } else if !args.quiet {
        let [x, y, z] = dims;
        note!(
            "{input_name}: {x}×{y}×{z} voxels in {bricks} bricks of at most {size:?} (halo {halo:?}{}), {} directions, {} backend: {seconds:.3} s, peak memory {} -> {}",
            if streamed { ", each read from the file" } else { "" },
            params.directions,
            engine.backend(),
            peak.map_or("unknown".into(), brick::human),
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
    use vicinity::brick::{self, BrickSource};
    use vicinity::io::sums;
    if args.memory_limit.is_some() || (args.brick.is_some() && args.part.is_none()) {
        return Err(Failure {
            code: 2,
            message: "partial sums are of one brick at a time: give --brick X,Y,Z with --part I/N \
                      (and --shard J/M to split its directions), not --memory-limit"
                .into(),
        });
    }
    let params = args.engine.params(args.needed.needed()?);
    let with_origin = origin(&args.input);
    let part = args.part.zip(args.brick);
    let layout = match part {
        Some(_) => open_layout(&args.input, &args.select, &args.raw)?,
        None => None,
    };
    let (whole, input_name, sources) = match &layout {
        Some(l) => (None, l.path.display().to_string(), l.sources()),
        None => {
            let (volume, name, sources) =
                read_input_with_sources(&args.input, &args.select, &args.raw)?;
            (Some(volume), name, sources)
        }
    };
    let source: &dyn BrickSource = match (&layout, &whole) {
        (Some(l), _) => l,
        (None, Some(volume)) => volume,
        (None, None) => unreachable!("a volume is read whole without a layout"),
    };
    vicinity::io::check_not_input(&[path.to_path_buf()], &sources)?;
    vicinity::io::probe_output(path)?;
    let dims = source.dims();
    let spacing = source.geometry().spacing;
    // The brick, grown by its halo, read and checked before a device is opened.
    let task = match (part, &whole) {
        (None, Some(volume)) => {
            vicinity::Engine::check(volume, &params).map_err(with_origin)?;
            Task::Whole(volume)
        }
        (None, None) => unreachable!("a whole-grid shard reads its volume whole"),
        (Some(([part, parts], size)), _) => {
            vicinity::Engine::check_params(&params, spacing).map_err(with_origin)?;
            let plan = brick::Brick::plan(dims, size, brick::halo(&params, spacing)?)?;
            if parts != plan.len() || part >= parts {
                return Err(crate::args::usage(format!(
                    "--part {part}/{parts}: --brick {size:?} cuts this grid into {} bricks: give --part I/{} with I from 0 to {}",
                    plan.len(),
                    plan.len(),
                    plan.len() - 1
                )));
            }
            let b = plan[part];
            let grown = source.read_box(b.grown).map_err(with_origin)?;
            grown.check_finite().map_err(with_origin)?;
            let id = sums::BrickPart {
                index: part,
                count: parts,
                size,
                core: b.core,
            };
            Task::Brick(Box::new(BrickTask {
                brick: b,
                grown,
                id,
            }))
        }
    };
    let set = vicinity::DirectionSet::icosphere(params.directions)?;
    let shard = set.shard(index, count)?;
    let engine = args.engine.engine()?;
    let options = vicinity::RunOptions {
        directions: Some(&shard),
        ..Default::default()
    };
    let (values, stats) = with_progress(args.quiet, |progress| match &task {
        Task::Whole(volume) => engine.run_sums(volume, &params, options, progress),
        Task::Brick(brick) => {
            let placement = brick.brick.placement(dims);
            engine.run_brick_sums(&brick.grown, &placement, &params, options, progress)
        }
    })
    .map_err(with_origin)?;
    let backend = stats.backend;
    let file = match &task {
        Task::Whole(volume) => {
            sums::ShardSums::of(volume, &params, &set, [index, count], backend, values)?
        }
        Task::Brick(brick) => sums::ShardSums::of_part(
            &brick.grown,
            dims,
            source.geometry(),
            brick.id,
            &params,
            &set,
            [index, count],
            backend,
            values,
        )?,
    };
    sums::write(path, &file)?;
    let described = match &task {
        Task::Whole(_) => None,
        Task::Brick(brick) => Some((
            format!(
                " brick {}/{} {:?},",
                brick.id.index, brick.id.count, brick.brick.core
            ),
            json!({
                "part": [brick.id.index, brick.id.count],
                "box": brick.brick.core,
                "grown": brick.brick.grown,
            }),
        )),
    };
    if args.json {
        let mut report = json!({
            "input": input_name,
            "sums": path.display().to_string(),
            "shard": [index, count],
            "sweeps": stats.sweeps,
            "directions": params.directions,
            "backend": backend.name(),
            "seconds": stats.seconds,
            "input_read_by_brick": layout.is_some(),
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
            set.pairs().len(),
            stats.seconds,
            path.display()
        );
    }
    Ok(())
}

/// What a `--sums` run computes: a shard of the whole grid, or of one brick.
enum Task<'a> {
    Whole(&'a vicinity::Volume),
    Brick(Box<BrickTask>),
}

/// One brick of a plan, its grown sub-volume, and how its sums file names it.
struct BrickTask {
    brick: vicinity::brick::Brick,
    grown: vicinity::Volume,
    id: vicinity::io::sums::BrickPart,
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
    let headers = args
        .sums
        .iter()
        .map(|p| Ok((p.clone(), sums::read_header(p)?)))
        .collect::<vicinity::Result<Vec<_>>>()?;
    let headers = sums::check_shards(headers)?;
    let first = &headers[0].1;
    if first.part.is_some() {
        // A bricked run's parts: one brick at a time into the output.
        let mut out = vicinity::io::bricked::BrickedOutput::create(
            &args.output,
            first.dims,
            &first.geometry,
            args.gzip,
        )?;
        sums::merge_parts(&headers, &mut out)?;
        out.finish()?;
        note!(
            "merged {} parts -> {}",
            headers.len(),
            args.output.display()
        );
        return Ok(());
    }
    let shards = headers
        .into_iter()
        .map(|(p, _)| Ok((p.clone(), sums::read(&p)?)))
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
