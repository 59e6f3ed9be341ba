//! `vicinity`: compute light volumes (vicinity shading) from CT and MRI volumes.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod render;
mod report;

use clap::{Args, Parser, Subcommand, ValueEnum};
use serde_json::json;
use vicinity::io::raw::RawSpec;
use vicinity::{Backend, Error, Occlusion, Params, Radius, ScalarType, StepHeuristic, Volume};

/// The built-in default volume: VTK's quarter-resolution CT head (Apache-2.0, see data/NOTICE).
const HEADSQ: &[u8] = include_bytes!("../../../data/headsq.nrrd");

#[derive(Parser)]
#[command(
    name = "vicinity",
    version,
    about = "Vicinity shading (Stewart 2003) light volumes for CT and MRI"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Compute the light volume Ẽ of INPUT (the built-in CT head when INPUT is left out).
    Compute(Box<ComputeArgs>),
    /// Describe a volume file or DICOM directory: format, sizes, type, spacing, orientation,
    /// value range (and for DICOM, the series found).
    Info(InfoArgs),
    /// Time the CPU sweep (per sweep, r-independence, speed-up over the brute-force oracle).
    Bench(BenchArgs),
    /// Time the GPU backend against the CPU and a device-to-device copy (see scripts/gpu-bench.sh).
    GpuBench(GpuBenchArgs),
    /// Render an isosurface or a volume rendering shaded with the light volume to a PNG (by
    /// default the three panels of the paper's Fig. 2).
    Render(Box<render::RenderArgs>),
    /// Axial, coronal and sagittal mid-slices of a light volume (and of its input) as a PNG.
    Slices(render::SlicesArgs),
    /// Compute and render the built-in CT head's skin and bone in the paper's three panels.
    Demo(Box<render::DemoArgs>),
    /// Error against run time over directions, occlusion methods, backends and ring depths, on
    /// built-in analytic scenes and real volumes: CSV, Markdown and a log-log plot.
    Report(Box<report::ReportArgs>),
}

#[derive(Args)]
struct GpuBenchArgs {
    /// Edge of the synthetic CT phantom (256 gives 256³).
    #[arg(long, default_value_t = 256)]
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

#[derive(Args)]
struct InfoArgs {
    /// A volume file (NRRD, NIfTI, MetaImage) or a directory of DICOM slices.
    input: PathBuf,
    #[command(flatten)]
    select: SelectArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Compute only what a view of some values needs (every other voxel holds Ẽ = 1).
#[derive(Args)]
struct NeededArgs {
    /// Value ranges a view shows, LO..HI (comma-separated for several).
    #[arg(
        long,
        value_name = "LO..HI",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    range: Vec<String>,
    /// Isovalues a view shows (comma-separated for several).
    #[arg(
        long,
        value_name = "V",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    iso: Vec<f64>,
    /// A transfer function file (see `vicinity::tf`): the values where its opacity is positive.
    #[arg(long, value_name = "FILE")]
    tf: Option<PathBuf>,
}

impl NeededArgs {
    fn needed(&self) -> Result<vicinity::Needed, Failure> {
        let mut ranges: Vec<[f64; 2]> = Vec::new();
        for r in &self.range {
            let parsed = r
                .split_once("..")
                .and_then(|(lo, hi)| Some([lo.trim().parse().ok()?, hi.trim().parse().ok()?]));
            match parsed {
                Some([lo, hi]) if lo <= hi => ranges.push([lo, hi]),
                _ => {
                    return Err(usage(format!(
                        "--range {r:?}: expected LO..HI with LO ≤ HI (e.g. 300..3000)"
                    )))
                }
            }
        }
        ranges.extend(self.iso.iter().map(|&v| [v, v]));
        if let Some(path) = &self.tf {
            let tf = vicinity::tf::TransferFunction::read(path)?;
            let visible = tf.visible_ranges();
            if visible.is_empty() {
                return Err(usage(format!(
                    "{}: the transfer function is transparent everywhere",
                    path.display()
                )));
            }
            ranges.extend(visible);
        }
        Ok(if ranges.is_empty() {
            vicinity::Needed::All
        } else {
            vicinity::Needed::Values(ranges)
        })
    }
}

/// Choices a file cannot make itself.
#[derive(Args)]
struct SelectArgs {
    /// Frame of a 4-D NIfTI or MetaImage series to read (from 0).
    #[arg(long, value_name = "K")]
    frame: Option<usize>,
    /// SeriesInstanceUID of the DICOM series to read from a directory holding several.
    #[arg(long, value_name = "UID")]
    series: Option<String>,
}

impl SelectArgs {
    fn none() -> SelectArgs {
        SelectArgs {
            frame: None,
            series: None,
        }
    }

    fn options(&self) -> vicinity::io::ReadOptions {
        vicinity::io::ReadOptions {
            frame: self.frame,
            series: self.series.clone(),
        }
    }
}

#[derive(Args)]
struct ComputeArgs {
    /// Volume file (NRRD .nrrd/.nhdr, NIfTI .nii/.nii.gz/.hdr, MetaImage .mha/.mhd), a directory
    /// of DICOM slices, or a headerless file with --raw-dims and --raw-type.
    input: Option<PathBuf>,
    /// Output light volume, float32 with the input's geometry, in the format its name gives:
    /// .nrrd, .nrrd.gz, .nii, .nii.gz, .mha or .mhd.
    #[arg(short, long)]
    output: PathBuf,
    #[command(flatten)]
    select: SelectArgs,
    #[command(flatten)]
    needed: NeededArgs,
    #[command(flatten)]
    engine: EngineArgs,
    /// Compress the output with gzip.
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
}

/// How the light volume is computed.
#[derive(Args)]
struct EngineArgs {
    /// Number of icosphere directions: 12, 42, 162, 642, 2562 or 10242.
    #[arg(long, default_value_t = 642)]
    directions: usize,
    /// Vicinity radius: in voxel widths (e.g. 100), or physical with a unit suffix (e.g. 40mm).
    #[arg(long, default_value = "100")]
    radius: String,
    #[arg(long, value_enum, default_value_t = OcclusionArg::Partial)]
    occlusion: OcclusionArg,
    /// Switch off the step heuristic of §3.3.2.
    #[arg(long)]
    no_step_heuristic: bool,
    /// Step heuristic: largest distance of an excused voxel, in voxel widths.
    #[arg(long, default_value_t = 3.0)]
    step_distance: f64,
    /// Step heuristic: largest distance from the tangent plane, in voxel widths.
    #[arg(long, default_value_t = 1.5)]
    step_tangent: f64,
    #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
    backend: BackendArg,
}

impl EngineArgs {
    fn params(&self, needed: vicinity::Needed) -> Result<Params, Failure> {
        Ok(Params {
            directions: self.directions,
            radius: parse_radius(&self.radius)?,
            occlusion: match self.occlusion {
                OcclusionArg::Partial => Occlusion::Partial,
                OcclusionArg::Binary => Occlusion::Binary,
            },
            step_heuristic: (!self.no_step_heuristic).then_some(StepHeuristic {
                distance: self.step_distance,
                tangent: self.step_tangent,
            }),
            backend: match self.backend {
                BackendArg::Auto => Backend::Auto,
                BackendArg::Cpu => Backend::Cpu,
                BackendArg::Gpu => Backend::Gpu,
            },
            needed,
        })
    }
}

#[derive(Args)]
struct RawArgs {
    /// Sizes of a headerless input, X,Y,Z.
    #[arg(long, value_name = "X,Y,Z")]
    raw_dims: Option<String>,
    /// Sample type of a headerless input.
    #[arg(long, value_name = "TYPE")]
    raw_type: Option<String>,
    /// Spacing of a headerless input, a,b,c (default 1,1,1).
    #[arg(long, value_name = "A,B,C")]
    raw_spacing: Option<String>,
    /// Byte order of a headerless input.
    #[arg(long, value_enum, default_value_t = EndianArg::Little)]
    raw_endian: EndianArg,
}

impl RawArgs {
    fn none() -> RawArgs {
        RawArgs {
            raw_dims: None,
            raw_type: None,
            raw_spacing: None,
            raw_endian: EndianArg::Little,
        }
    }
}

#[derive(Args)]
struct BenchArgs {
    /// Sweeps timed per measurement (spread over the sphere).
    #[arg(long, default_value_t = 8)]
    sweeps: usize,
    /// A real CT to include (skipped with a message when absent).
    #[arg(long, default_value = "../shared/data/cthead.nrrd")]
    cthead: PathBuf,
    /// Largest synthetic phantom edge (128 and this are timed).
    #[arg(long, default_value_t = 256)]
    size: usize,
    /// Voxels sampled for the brute-force oracle's rate.
    #[arg(long, default_value_t = 2000)]
    oracle_voxels: usize,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum OcclusionArg {
    Partial,
    Binary,
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendArg {
    Auto,
    Cpu,
    Gpu,
}

#[derive(Clone, Copy, ValueEnum)]
enum EndianArg {
    Little,
    Big,
}

/// A failure and its exit code: 2 for bad input or parameters, 1 for anything else.
struct Failure {
    code: u8,
    message: String,
}

impl From<Error> for Failure {
    fn from(e: Error) -> Self {
        let code = match &e {
            // An input that cannot be opened is bad input; other I/O failures (a full disk, an
            // unwritable output folder) and a missing backend are not.
            Error::Io { source, .. } => match source.kind() {
                std::io::ErrorKind::NotFound => 2,
                _ => 1,
            },
            Error::BackendUnavailable(_) => 1,
            _ => 2,
        };
        Failure {
            code,
            message: e.to_string(),
        }
    }
}

fn usage(message: impl Into<String>) -> Failure {
    Failure {
        code: 2,
        message: message.into(),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Compute(args) => compute(*args),
        Command::Info(args) => info(args),
        Command::Bench(args) => bench(args),
        Command::GpuBench(args) => gpu_bench(args),
        Command::Render(args) => render::render(*args),
        Command::Slices(args) => render::slices(args),
        Command::Demo(args) => render::demo(*args),
        Command::Report(args) => report::report(*args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("vicinity: error: {}", f.message.replace('\n', " "));
            ExitCode::from(f.code)
        }
    }
}

fn parse_list<T: std::str::FromStr>(flag: &str, s: &str) -> Result<[T; 3], Failure> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let bad = || {
        usage(format!(
            "{flag} {s:?}: expected three comma-separated numbers"
        ))
    };
    if parts.len() != 3 {
        return Err(bad());
    }
    let v: Vec<T> = parts
        .iter()
        .map(|p| p.parse().map_err(|_| bad()))
        .collect::<Result<_, _>>()?;
    let mut it = v.into_iter();
    Ok([it.next().unwrap(), it.next().unwrap(), it.next().unwrap()])
}

fn parse_radius(s: &str) -> Result<Radius, Failure> {
    let s = s.trim();
    let (number, physical) = match s.strip_suffix("mm") {
        Some(n) => (n.trim(), true),
        None => (s, false),
    };
    let v: f64 = number.parse().map_err(|_| {
        usage(format!(
            "--radius {s:?}: expected a number of voxel widths (100) or a length in mm (40mm)"
        ))
    })?;
    Ok(if physical {
        Radius::Physical(v)
    } else {
        Radius::Voxels(v)
    })
}

fn read_input(
    input: &Option<PathBuf>,
    select: &SelectArgs,
    raw: &RawArgs,
) -> Result<(Volume, String), Failure> {
    let Some(path) = input else {
        if raw.raw_dims.is_some() || raw.raw_type.is_some() {
            return Err(usage("--raw-dims and --raw-type need an INPUT file"));
        }
        if select.frame.is_some() || select.series.is_some() {
            return Err(usage("--frame and --series need an INPUT"));
        }
        let volume = vicinity::io::nrrd::read_bytes(Path::new("<built-in headsq>"), HEADSQ)?;
        return Ok((volume, "built-in headsq (VTK CT head, 64×64×93)".into()));
    };
    let volume = match (&raw.raw_dims, &raw.raw_type) {
        (None, None) => vicinity::io::read_with(path, &select.options())?,
        (Some(dims), Some(ty)) => {
            let dims: [usize; 3] = parse_list("--raw-dims", dims)?;
            let scalar_type = ScalarType::from_name(ty).ok_or_else(|| {
                usage(format!(
                    "--raw-type {ty:?}: expected u8, i8, u16, i16, u32, i32, f32 or f64"
                ))
            })?;
            let spacing = match &raw.raw_spacing {
                Some(s) => parse_list("--raw-spacing", s)?,
                None => [1.0; 3],
            };
            let spec = RawSpec {
                dims,
                scalar_type,
                spacing,
                big_endian: matches!(raw.raw_endian, EndianArg::Big),
            };
            vicinity::io::raw::read(path, &spec)?
        }
        _ => {
            return Err(usage(
                "headerless input needs both --raw-dims and --raw-type",
            ))
        }
    };
    Ok((volume, path.display().to_string()))
}

fn compute(args: ComputeArgs) -> Result<(), Failure> {
    // Refuse an unknown output name before spending the run.
    vicinity::io::Format::for_output(&args.output)?;
    let (volume, input_name) = read_input(&args.input, &args.select, &args.raw)?;
    let params = args.engine.params(args.needed.needed()?)?;
    let show_progress = !args.quiet && std::io::stderr().is_terminal();
    let bar = show_progress.then(|| {
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} sweeps {pos}/{len} {wide_bar} {eta}",
            )
            .expect("valid template"),
        );
        bar
    });
    let mut progress = |done: usize, total: usize| {
        if let Some(bar) = &bar {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        }
    };
    let origin = args.input.clone();
    let (light, stats) = vicinity::compute_with_progress(&volume, &params, &mut progress).map_err(
        |e| match &origin {
            Some(p) => e.with_origin(p),
            None => e,
        },
    )?;
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    for w in &stats.warnings {
        eprintln!("vicinity: warning: {w}");
    }
    vicinity::io::write(&args.output, &light.into_volume()?, args.gzip)?;
    let rate = stats.voxel_directions_per_second();
    if args.json {
        let report = json!({
            "input": input_name,
            "output": args.output.display().to_string(),
            "backend": stats.backend,
            "adapter": stats.adapter,
            "dims": stats.dims,
            "spacing": volume.spacing(),
            "directions": stats.directions,
            "sweeps": stats.sweeps,
            "radius": stats.radius,
            "radius_voxels": stats.radius_voxels,
            "occlusion": format!("{:?}", params.occlusion).to_lowercase(),
            "step_heuristic": params.step_heuristic.is_some(),
            "threads": rayon::current_num_threads(),
            "seconds": stats.seconds,
            "voxel_directions_per_second": rate,
            "overflowed_lines": stats.overflowed_lines,
            "ring_depth": stats.ring_depth,
            "warnings": stats.warnings,
            "voxels": volume.len(),
            "voxels_computed": stats.subset.as_ref().map_or(volume.len(), |s| s.computed),
            "voxels_skipped": stats.subset.as_ref().map_or(0, |s| s.skipped),
            "crop_box": stats.subset.as_ref().map(|s| s.bounds),
            "crop_box_voxels": stats.subset.as_ref().map(|s| s.box_voxels),
            "lowest_needed_value": stats.subset.as_ref().and_then(|s| s.lowest),
        });
        println!("{report}");
    } else if !args.quiet {
        eprintln!(
            "{}: {}×{}×{} voxels, {} directions ({} sweeps), r = {:.4} ({} voxel widths), {} backend: {:.3} s ({:.3e} voxel-directions/s) -> {}",
            input_name,
            stats.dims[0],
            stats.dims[1],
            stats.dims[2],
            stats.directions,
            stats.sweeps,
            stats.radius,
            stats.radius_voxels,
            stats.backend,
            stats.seconds,
            rate,
            args.output.display()
        );
        if let Some(sub) = &stats.subset {
            eprintln!(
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

fn info(args: InfoArgs) -> Result<(), Failure> {
    use vicinity::io::Format;
    let path = &args.input;
    let format = Format::detect(path)?;
    let mut series_json = serde_json::Value::Null;
    let mut lines: Vec<String> = vec![format!("file: {}", path.display())];
    let volume = if format == Format::Dicom {
        dicom_listing(path, &args, &mut lines, &mut series_json)?
    } else {
        lines.push(format!("format: {}", format.name()));
        Some(vicinity::io::read_with(path, &args.select.options())?)
    };
    let mut report = json!({
        "file": path.display().to_string(),
        "format": format.name(),
        "series": series_json,
    });
    if let Some(volume) = volume {
        let g = &volume.geometry;
        let d = volume.dims();
        let range = volume.samples().range();
        let code = vicinity::io::orientation_code(g);
        lines.push(format!(
            "sizes: {}×{}×{} ({} voxels)",
            d[0],
            d[1],
            d[2],
            volume.len()
        ));
        lines.push(format!("type: {}", volume.samples().scalar_type().name()));
        lines.push(format!(
            "spacing: {} × {} × {}",
            g.spacing[0], g.spacing[1], g.spacing[2]
        ));
        lines.push(format!(
            "origin: ({}, {}, {})",
            g.origin[0], g.origin[1], g.origin[2]
        ));
        for (name, a) in ["i", "j", "k"].iter().zip(&g.axes) {
            // + 0.0 turns −0 into 0 for display.
            let a = a.map(|x| x + 0.0);
            lines.push(format!(
                "axis {name}: ({:.6}, {:.6}, {:.6})",
                a[0], a[1], a[2]
            ));
        }
        lines.push(format!(
            "space: {}{}",
            g.space.as_deref().unwrap_or("none declared"),
            code.as_deref()
                .map(|c| format!(" (index axes point {c})"))
                .unwrap_or_default()
        ));
        if let Some((lo, hi)) = range {
            lines.push(format!("range: {lo} .. {hi}"));
        }
        let obj = report.as_object_mut().expect("an object");
        obj.insert("dims".into(), json!(d));
        obj.insert("type".into(), json!(volume.samples().scalar_type().name()));
        obj.insert("spacing".into(), json!(g.spacing));
        obj.insert("origin".into(), json!(g.origin));
        obj.insert("axes".into(), json!(g.axes));
        obj.insert("space".into(), json!(g.space));
        obj.insert("orientation".into(), json!(code));
        obj.insert("range".into(), json!(range.map(|(a, b)| [a, b])));
    }
    if args.json {
        println!("{report}");
    } else {
        println!("{}", lines.join("\n"));
    }
    Ok(())
}

/// Lists a DICOM directory's series; reads the one chosen (or the only one).
#[cfg(feature = "dicom")]
fn dicom_listing(
    path: &Path,
    args: &InfoArgs,
    lines: &mut Vec<String>,
    series_json: &mut serde_json::Value,
) -> Result<Option<Volume>, Failure> {
    let directory = vicinity::io::dicom::Directory::scan(path)?;
    let (series, skipped) = (directory.series(), directory.skipped);
    lines.push(format!(
        "format: DICOM directory, {} series{}",
        series.len(),
        if skipped > 0 {
            format!(" ({skipped} other files skipped)")
        } else {
            String::new()
        }
    ));
    for s in &series {
        lines.push(format!(
            "series {}: {} slices of {}×{}, {} {:?}",
            s.uid, s.slices, s.size[0], s.size[1], s.modality, s.description
        ));
    }
    *series_json = json!(series
        .iter()
        .map(|s| json!({"uid": s.uid, "slices": s.slices, "size": s.size,
            "modality": s.modality, "description": s.description}))
        .collect::<Vec<_>>());
    if series.len() > 1 && args.select.series.is_none() {
        lines.push("choose one with --series UID to describe its volume".into());
        return Ok(None);
    }
    let (volume, _) = directory.read(args.select.series.as_deref())?;
    Ok(Some(volume))
}

#[cfg(not(feature = "dicom"))]
fn dicom_listing(
    path: &Path,
    _: &InfoArgs,
    _: &mut Vec<String>,
    _: &mut serde_json::Value,
) -> Result<Option<Volume>, Failure> {
    Ok(Some(vicinity::io::read(path)?))
}

fn bench(args: BenchArgs) -> Result<(), Failure> {
    use vicinity::bench::{oracle_seconds_per_update, seconds_per_sweep, spread_pairs};
    use vicinity::field::Field;
    let pairs = spread_pairs(args.sweeps.max(1));
    let params = |r: f64| Params {
        radius: Radius::Voxels(r),
        ..Params::default()
    };
    let mut volumes: Vec<(String, Volume)> = vec![
        ("phantom 128³".into(), vicinity::synthetic::phantom(128)),
        (
            format!("phantom {0}³", args.size),
            vicinity::synthetic::phantom(args.size),
        ),
    ];
    match vicinity::io::read(&args.cthead) {
        Ok(v) => volumes.insert(1, (args.cthead.display().to_string(), v)),
        Err(e) => eprintln!("skipping cthead: {e}"),
    }
    let mut rows = Vec::new();
    if !args.json {
        println!(
            "CPU sweep, {} threads, r in voxel widths, {} sweeps timed per row (directions spread over the 2562-sphere)",
            rayon::current_num_threads(),
            pairs.len()
        );
        println!(
            "| volume | dims | ms/sweep r=100 | updates/s | ms/sweep r=8 | ms/sweep r=200 | r200/r8 | 1281 sweeps (s) |"
        );
        println!("|---|---|---|---|---|---|---|---|");
    }
    for (name, volume) in &volumes {
        let field = Field::new(volume)?;
        let n = volume.len() as f64;
        let t100 = seconds_per_sweep(&field, &params(100.0), &pairs)?;
        let t8 = seconds_per_sweep(&field, &params(8.0), &pairs)?;
        let t200 = seconds_per_sweep(&field, &params(200.0), &pairs)?;
        let d = volume.dims();
        if !args.json {
            println!(
                "| {name} | {}×{}×{} | {:.1} | {:.3e} | {:.1} | {:.1} | {:.2} | {:.1} |",
                d[0],
                d[1],
                d[2],
                t100 * 1e3,
                2.0 * n / t100,
                t8 * 1e3,
                t200 * 1e3,
                t200 / t8,
                t100 * 1281.0
            );
        }
        rows.push(
            json!({"volume": name, "dims": d, "seconds_per_sweep_r100": t100,
            "updates_per_second": 2.0 * n / t100, "seconds_per_sweep_r8": t8,
            "seconds_per_sweep_r200": t200, "ratio_r200_r8": t200 / t8}),
        );
    }
    // Speed-up over the oracle, on the 128³ phantom.
    let (name, volume) = &volumes[0];
    let field = Field::new(volume)?;
    let dirs = vicinity::DirectionSet::from_pairs(&pairs)?;
    let mut speedups = Vec::new();
    for r in [32.0, 100.0] {
        let sweep = seconds_per_sweep(&field, &params(r), &pairs)? / (2.0 * volume.len() as f64);
        let oracle =
            oracle_seconds_per_update(volume, &field, &params(r), &dirs, args.oracle_voxels)?;
        if !args.json {
            println!(
                "sweep vs brute-force oracle on {name}, r = {r}: {:.2} ns vs {:.1} ns per voxel-direction: {:.0}× faster",
                sweep * 1e9,
                oracle * 1e9,
                oracle / sweep
            );
        }
        speedups.push(json!({"radius": r, "sweep_ns": sweep * 1e9, "oracle_ns": oracle * 1e9, "speedup": oracle / sweep}));
    }
    if args.json {
        println!(
            "{}",
            json!({"threads": rayon::current_num_threads(), "rows": rows, "oracle": speedups})
        );
    }
    Ok(())
}

#[cfg(feature = "gpu")]
fn gpu_bench(args: GpuBenchArgs) -> Result<(), Failure> {
    use std::time::Instant;
    use vicinity::field::Field;
    use vicinity::gpu::{compute_light, Gpu, GpuOptions};
    let gpu = Gpu::new(!args.any_adapter)?;
    let volume = vicinity::synthetic::phantom(args.size);
    let field = Field::new(&volume)?;
    let n = volume.len() as f64;
    let params = Params::default();
    let radius = params.validate(field.voxel_width)?;
    let copy = gpu_copy_bandwidth(&gpu, 1 << 30);
    let size = args.size;
    println!("adapter: {}", gpu.adapter_description());
    println!(
        "device-to-device copy: {:.1} GB/s (1 GiB buffer, read + write)",
        copy / 1e9
    );
    println!("| volume | directions | backend | seconds | voxel-directions/s | sweep bytes/s | of copy |");
    println!("|---|---|---|---|---|---|---|");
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
            // Warm-up: pipeline compilation and first-touch allocation are not part of the figure.
            let twelve = vicinity::DirectionSet::icosphere(12)?;
            compute_light(&gpu, &field, &twelve, &params, radius, options)?;
            let start = Instant::now();
            let light = compute_light(&gpu, &field, &dirs, &params, radius, options)?;
            gpu.device
                .poll(wgpu::PollType::wait_indefinitely())
                .map_err(|e| usage(format!("GPU: {e}")))?;
            let t = start.elapsed().as_secs_f64();
            // Bytes the sweep kernel must move per voxel and sweep at the least: rank (2 or 4),
            // normal (12), the two f32 sums read and written (16).
            let bytes = 30.0 * n * dirs.pairs().len() as f64;
            println!(
                "| phantom {size}³ | {count} | {label} | {t:.3} | {:.3e} | {:.1} GB/s | {:.0}% |",
                n * count as f64 / t,
                bytes / t / 1e9,
                100.0 * bytes / t / copy
            );
            drop(light);
        }
        if args.with_cpu {
            let cpu = Params {
                backend: vicinity::Backend::Cpu,
                directions: count,
                ..params.clone()
            };
            let start = Instant::now();
            vicinity::compute(&volume, &cpu)?;
            let t = start.elapsed().as_secs_f64();
            println!(
                "| phantom {size}³ | {count} | cpu ({} threads) | {t:.3} | {:.3e} | | |",
                rayon::current_num_threads(),
                n * count as f64 / t
            );
        }
    }
    Ok(())
}

#[cfg(feature = "gpu")]
fn gpu_copy_bandwidth(gpu: &vicinity::gpu::Gpu, size: u64) -> f64 {
    let size =
        size.min(gpu.device.limits().max_buffer_size / 2) & !(wgpu::COPY_BUFFER_ALIGNMENT - 1);
    let make = |usage| {
        gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("vicinity.copy_bench"),
            size,
            usage,
            mapped_at_creation: false,
        })
    };
    let src = make(wgpu::BufferUsages::COPY_SRC);
    let dst = make(wgpu::BufferUsages::COPY_DST);
    let run = |reps: u32| {
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        for _ in 0..reps {
            enc.copy_buffer_to_buffer(&src, 0, &dst, 0, size);
        }
        let start = std::time::Instant::now();
        gpu.queue.submit([enc.finish()]);
        let _ = gpu.device.poll(wgpu::PollType::wait_indefinitely());
        start.elapsed().as_secs_f64()
    };
    run(1);
    let reps = 8;
    2.0 * size as f64 * reps as f64 / run(reps)
}

#[cfg(not(feature = "gpu"))]
fn gpu_bench(_: GpuBenchArgs) -> Result<(), Failure> {
    Err(Failure {
        code: 1,
        message: "built without the `gpu` feature".into(),
    })
}
