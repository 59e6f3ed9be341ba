//! What the subcommands share: flags, their value parsers, the input reader, and failures with
//! their exit codes and one-line messages.

use std::path::{Path, PathBuf};

use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::Args;
use vicinity::error::Setting;
use vicinity::io::raw::RawSpec;
use vicinity::{Backend, Error, Occlusion, Params, Radius, ScalarType, StepHeuristic, Volume};

/// The built-in default volume: VTK's quarter-resolution CT head (Apache-2.0, see data/NOTICE).
const HEADSQ: &[u8] = include_bytes!("../../../data/headsq.nrrd");

/// A failure and its exit code: 2 for bad input or parameters, 1 for anything else.
pub struct Failure {
    pub code: u8,
    pub message: String,
}

impl From<Error> for Failure {
    fn from(e: Error) -> Self {
        let code = match &e {
            // An input that cannot be opened is bad input; other I/O failures (a full disk, an
            // unwritable output folder), a missing backend and a failing GPU are not.
            Error::Io { source, .. } => match source.kind() {
                std::io::ErrorKind::NotFound => 2,
                _ => 1,
            },
            Error::BackendUnavailable(_) | Error::Gpu(_) | Error::OutOfMemory { .. } => 1,
            Error::Cancelled => 130,
            _ => 2,
        };
        let hint = match &e {
            Error::Gpu(vicinity::GpuError::Limit(_)) => "; use --backend cpu",
            Error::OutOfMemory { .. } => {
                "; --memory-limit SIZE or --brick X,Y,Z computes it in bricks that fit"
            }
            _ => "",
        };
        Failure {
            code,
            message: e.naming(flag) + hint,
        }
    }
}

/// The flag that makes a library [`Setting`].
fn flag(setting: Setting) -> &'static str {
    match setting {
        Setting::Frame => "--frame",
        Setting::Series => "--series",
        Setting::Directions => "--directions",
        Setting::RawLayout => "--raw-dims and --raw-type",
        Setting::Part => "--part",
        Setting::Brick => "--brick",
        _ => "an option",
    }
}

/// One line on stdout; a closed or full stdout is a failure (exit 1), not a panic.
pub fn stdout_line(line: std::fmt::Arguments) -> Result<(), Failure> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{line}")
        .and_then(|_| out.flush())
        .map_err(|e| Failure {
            code: 1,
            message: format!("stdout: {e}"),
        })
}

pub fn usage(message: impl Into<String>) -> Failure {
    Failure {
        code: 2,
        message: message.into(),
    }
}

/// An I/O failure on an output folder (exit 1).
pub fn output_failure(path: &Path, e: std::io::Error) -> Failure {
    Failure {
        code: 1,
        message: format!("{}: {e}", path.display()),
    }
}

// Value parsers: each flag with structure is parsed by clap into its type, and a bad value is
// a one-line error naming the flag (see `main`).

pub fn backend_parser() -> impl TypedValueParser<Value = Backend> {
    PossibleValuesParser::new(Backend::NAMES).map(|s| s.parse().expect("a listed name"))
}

pub fn occlusion_parser() -> impl TypedValueParser<Value = Occlusion> {
    PossibleValuesParser::new(Occlusion::NAMES).map(|s| s.parse().expect("a listed name"))
}

pub fn parse_radius(s: &str) -> Result<Radius, String> {
    s.parse().map_err(|e: Error| e.to_string())
}

pub fn parse_range(s: &str) -> Result<[f64; 2], String> {
    vicinity::subset::parse_range(s).map_err(|e| e.to_string())
}

/// N comma-separated numbers.
pub fn parse_numbers<T: std::str::FromStr, const N: usize>(s: &str) -> Result<[T; N], String> {
    let parts: Vec<T> = s
        .split(',')
        .map(|p| p.trim().parse::<T>().ok())
        .collect::<Option<_>>()
        .ok_or_else(|| format!("expected {N} comma-separated numbers"))?;
    parts
        .try_into()
        .map_err(|_| format!("expected {N} comma-separated numbers"))
}

pub fn parse_triple_usize(s: &str) -> Result<[usize; 3], String> {
    parse_numbers(s)
}

pub fn parse_triple_f64(s: &str) -> Result<[f64; 3], String> {
    parse_numbers(s)
}

pub fn parse_angles(s: &str) -> Result<[f64; 2], String> {
    parse_numbers(s).map_err(|_| "expected two numbers separated by ','".to_string())
}

/// WxH in pixels.
pub fn parse_size(s: &str) -> Result<[u32; 2], String> {
    let bad = || "expected two numbers separated by 'x'".to_string();
    let (a, b) = s.split_once('x').ok_or_else(bad)?;
    Ok([
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    ])
}

/// The edge of a synthetic cube: 2 to 1024 (1024³ is the largest volume accepted).
pub fn parse_edge(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if (2..=1024).contains(&n) => Ok(n),
        _ => Err("expected an edge of 2 to 1024 voxels".into()),
    }
}

pub fn parse_scalar_type(s: &str) -> Result<ScalarType, String> {
    ScalarType::from_name(s)
        .ok_or_else(|| "expected u8, i8, u16, i16, u32, i32, f32 or f64".to_string())
}

/// Compute only what a view of some values needs (every other voxel holds Ẽ = 1).
#[derive(Args)]
pub struct NeededArgs {
    /// Value ranges a view shows, LO..HI (comma-separated for several).
    #[arg(
        long,
        value_name = "LO..HI",
        value_delimiter = ',',
        allow_hyphen_values = true,
        value_parser = parse_range
    )]
    range: Vec<[f64; 2]>,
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
    pub fn needed(&self) -> Result<vicinity::Needed, Failure> {
        let mut visible = Vec::new();
        if let Some(path) = &self.tf {
            visible = vicinity::tf::TransferFunction::read(path)?.visible_ranges();
            if visible.is_empty() {
                return Err(usage(format!(
                    "{}: the transfer function is transparent everywhere",
                    path.display()
                )));
            }
        }
        Ok(vicinity::Needed::of_views(&self.range, &self.iso, &visible))
    }
}

/// Choices a file cannot make itself.
#[derive(Args, Default)]
pub struct SelectArgs {
    /// Frame of a 4-D NIfTI, MetaImage or NRRD series to read (from 0).
    #[arg(long, value_name = "K")]
    pub frame: Option<usize>,
    /// SeriesInstanceUID of the DICOM series to read from a directory holding several (or its
    /// start or end, where one series' alone).
    #[arg(long, value_name = "UID")]
    pub series: Option<String>,
}

impl SelectArgs {
    pub fn options(&self) -> vicinity::io::ReadOptions {
        vicinity::io::ReadOptions {
            frame: self.frame,
            series: self.series.clone(),
        }
    }
}

/// How the light volume is computed.
#[derive(Args)]
pub struct EngineArgs {
    /// Number of icosphere directions: 12, 42, 162, 642, 2562 or 10242.
    #[arg(long, default_value_t = 642)]
    directions: usize,
    /// Vicinity radius: in voxel widths (e.g. 100), or physical with a unit suffix (e.g. 40mm).
    #[arg(long, default_value = "100", value_parser = parse_radius, allow_hyphen_values = true)]
    radius: Radius,
    #[arg(long, default_value = "partial", value_parser = occlusion_parser())]
    occlusion: Occlusion,
    /// Switch off the step heuristic of §3.3.2.
    #[arg(long)]
    no_step_heuristic: bool,
    /// Step heuristic: largest distance of an excused voxel, in voxel widths.
    #[arg(long, default_value_t = 3.0)]
    step_distance: f64,
    /// Step heuristic: largest distance from the tangent plane, in voxel widths.
    #[arg(long, default_value_t = 1.5)]
    step_tangent: f64,
    /// auto: a hardware GPU when there is one, else the CPU; gpu: any adapter (lavapipe too).
    /// Picks the renderer as well.
    #[arg(long, default_value = "auto", value_parser = backend_parser())]
    pub backend: Backend,
}

impl EngineArgs {
    pub fn params(&self, needed: vicinity::Needed) -> Params {
        Params {
            directions: self.directions,
            radius: self.radius,
            occlusion: self.occlusion,
            step_heuristic: (!self.no_step_heuristic).then_some(StepHeuristic {
                distance: self.step_distance,
                tangent: self.step_tangent,
            }),
            backend: self.backend,
            needed,
        }
    }

    /// The process's engine for `--backend`.
    pub fn engine(&self) -> Result<&'static vicinity::Engine, Failure> {
        Ok(vicinity::Engine::shared(self.backend)?)
    }
}

#[derive(Clone, Copy, Default, clap::ValueEnum)]
pub enum EndianArg {
    #[default]
    Little,
    Big,
}

#[derive(Args, Default)]
pub struct RawArgs {
    /// Sizes of a headerless input, X,Y,Z.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_triple_usize)]
    raw_dims: Option<[usize; 3]>,
    /// Sample type of a headerless input.
    #[arg(long, value_name = "TYPE", value_parser = parse_scalar_type)]
    raw_type: Option<ScalarType>,
    /// Spacing of a headerless input, a,b,c (default 1,1,1).
    #[arg(long, value_name = "A,B,C", value_parser = parse_triple_f64)]
    raw_spacing: Option<[f64; 3]>,
    /// Byte order of a headerless input.
    #[arg(long, value_enum, default_value_t = EndianArg::Little)]
    raw_endian: EndianArg,
}

/// What is checked of an output once its input is read, before any work: none of its files is
/// one of `sources` (the files read), and it can hold `volume` (format, sizes, geometry, and
/// every file it writes can be created; see [`vicinity::io::check_output`]).
pub fn check_output_before_run(
    output: &Path,
    gzip: bool,
    volume: &Volume,
    sources: &[PathBuf],
) -> Result<(), Failure> {
    vicinity::io::check_not_input(&vicinity::io::output_files(output), sources)?;
    vicinity::io::check_output(output, volume.dims(), &volume.geometry, gzip)?;
    Ok(())
}

/// Reads INPUT (the built-in CT head when there is none); returns the volume and its name.
pub fn read_input(
    input: &Option<PathBuf>,
    select: &SelectArgs,
    raw: &RawArgs,
) -> Result<(Volume, String), Failure> {
    read_input_with_sources(input, select, raw).map(|(v, name, _)| (v, name))
}

/// As [`read_input`], also returning every file read (what no output may overwrite).
pub fn read_input_with_sources(
    input: &Option<PathBuf>,
    select: &SelectArgs,
    raw: &RawArgs,
) -> Result<(Volume, String, Vec<PathBuf>), Failure> {
    let Some(path) = input else {
        if raw.raw_dims.is_some() || raw.raw_type.is_some() {
            return Err(usage("--raw-dims and --raw-type need an INPUT file"));
        }
        if select.frame.is_some() || select.series.is_some() {
            return Err(usage("--frame and --series need an INPUT"));
        }
        let volume = vicinity::io::nrrd::read_bytes(Path::new("<built-in headsq>"), HEADSQ)?;
        let name = "built-in headsq (VTK CT head, 64×64×93)".into();
        return Ok((volume, name, Vec::new()));
    };
    let (volume, sources) = match raw.spec()? {
        None => vicinity::io::read_with_sources(path, &select.options())?,
        Some(spec) => vicinity::io::read_raw_with_sources(path, &spec)?,
    };
    Ok((volume, path.display().to_string(), sources))
}

/// INPUT as a run plan takes it: the built-in CT head, read now, or the file with its options.
pub fn run_input(
    input: &Option<PathBuf>,
    select: &SelectArgs,
    raw: &RawArgs,
) -> Result<vicinity::run::Input<'static>, Failure> {
    Ok(match input {
        None => {
            let (volume, name, sources) = read_input_with_sources(input, select, raw)?;
            vicinity::run::Input::Volume {
                volume,
                name,
                sources,
            }
        }
        Some(path) => vicinity::run::Input::File {
            path: path.clone(),
            options: select.options(),
            raw: raw.spec()?,
        },
    })
}

impl RawArgs {
    /// The layout of a headerless input, when one is described.
    fn spec(&self) -> Result<Option<RawSpec>, Failure> {
        match (self.raw_dims, self.raw_type) {
            (None, None) => Ok(None),
            (Some(dims), Some(scalar_type)) => Ok(Some(RawSpec {
                dims,
                scalar_type,
                spacing: self.raw_spacing.unwrap_or([1.0; 3]),
                big_endian: matches!(self.raw_endian, EndianArg::Big),
            })),
            _ => Err(usage(
                "headerless input needs both --raw-dims and --raw-type",
            )),
        }
    }
}
