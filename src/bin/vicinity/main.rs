//! `vicinity`: compute light volumes (vicinity shading) from CT and MRI volumes. One module per
//! subcommand; `args` holds what they share.

use std::process::ExitCode;

/// `println!` that returns a [`args::Failure`] instead of panicking when stdout is closed or full
/// (`| head -1`, `> /dev/full`).
macro_rules! out {
    ($($t:tt)*) => {
        $crate::args::stdout_line(format_args!($($t)*))?
    };
}

/// `eprintln!` that never panics: a closed stderr loses the note, not the run.
macro_rules! note {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

mod args;
mod bench;
mod compute;
mod gpu_bench;
mod info;
mod render;
mod report;
mod trace;
#[cfg(feature = "view")]
mod view;

use clap::{Parser, Subcommand};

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
    Compute(Box<compute::ComputeArgs>),
    /// Add the partial sums of every direction shard of one run (`compute --shard I/N --sums
    /// FILE`) and write its light volume.
    Merge(compute::MergeArgs),
    /// Describe a volume file or DICOM directory: format, sizes, type, spacing, orientation,
    /// value range (and for DICOM, the series found).
    Info(info::InfoArgs),
    /// Write INPUT in the format OUTPUT's name gives, samples and geometry unchanged (as ITK,
    /// Slicer and nibabel read them), e.g. a DICOM series or NRRD to NIfTI.
    Convert(info::ConvertArgs),
    /// Time the CPU sweep (per sweep, r-independence, speed-up over the brute-force oracle).
    Bench(bench::BenchArgs),
    /// Time the GPU backend against the CPU and a device-to-device copy (see scripts/gpu-bench.sh).
    GpuBench(gpu_bench::GpuBenchArgs),
    /// What the GPU sweep kernel asks of memory, per site and sweep class, from the trace model
    /// (no GPU needed): sectors per request, bytes per voxel and sweep, lanes busy, host counts.
    GpuTrace(trace::GpuTraceArgs),
    /// Render an isosurface or a volume rendering shaded with the light volume to a PNG (by
    /// default the three panels of the paper's Fig. 2).
    Render(Box<render::RenderArgs>),
    /// Axial, coronal and sagittal mid-slices of a light volume (and of its input) as a PNG.
    Slices(render::SlicesArgs),
    /// Compute and render the built-in CT head's skin and bone in the paper's three panels.
    Demo(Box<render::DemoArgs>),
    /// Open a window on INPUT (the built-in CT head when left out): drag to rotate, wheel to
    /// zoom, a panel for the isovalue, shading model and light; needs a display.
    #[cfg(feature = "view")]
    View(Box<view::ViewCommandArgs>),
    /// Error against run time over directions, occlusion methods, backends and ring depths, on
    /// built-in analytic scenes and real volumes: CSV, Markdown and a log-log plot.
    Report(Box<report::ReportArgs>),
}

fn main() -> ExitCode {
    quiet_wayland_probe();
    // An interrupt removes the temporary files of outputs still being written (a publish in
    // progress finishes first): 130, the shell's code for a run ended by SIGINT.
    let _ = ctrlc::set_handler(|| {
        vicinity::io::remove_temporaries();
        note!("vicinity: interrupted; outputs not yet complete were removed");
        // `_exit`, not `process::exit`: the latter runs the C libraries' exit handlers and
        // static destructors while other threads (Mesa's shader compiler among them) still
        // use what they free, which crashed a lavapipe run now and then (issue 32). The
        // temporaries are gone; nothing else needs flushing.
        // SAFETY: `_exit` ends the process at once; it takes no pointers.
        unsafe { libc::_exit(130) }
    });
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // Help and version (and the help a bare `vicinity` prints) as clap writes them.
        Err(e)
            if !e.use_stderr()
                || e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand =>
        {
            e.exit()
        }
        // A bad flag or value is bad input like any other: one line naming it, exit 2 (clap's
        // first line names the flag and the value; its usage lines follow).
        Err(e) => {
            note!("vicinity: {}", one_line(&e.to_string()));
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Compute(args) => compute::compute(*args),
        Command::Merge(args) => compute::merge(args),
        Command::Info(args) => info::info(args),
        Command::Convert(args) => info::convert(args),
        Command::Bench(args) => bench::bench(args),
        Command::GpuBench(args) => gpu_bench::gpu_bench(args),
        Command::GpuTrace(args) => trace::gpu_trace(args),
        Command::Render(args) => render::render(*args),
        Command::Slices(args) => render::slices(args),
        Command::Demo(args) => render::demo(*args),
        Command::Report(args) => report::report(*args),
        #[cfg(feature = "view")]
        Command::View(args) => view::view(*args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            note!("vicinity: error: {}", f.message.replace('\n', " "));
            ExitCode::from(f.code)
        }
    }
}

/// clap's message in one line: its first line, with the lines that complete it (the missing
/// arguments' names) joined on; the usage and help lines after a blank line are left out.
fn one_line(text: &str) -> String {
    let mut lines = text.lines().take_while(|l| !l.trim().is_empty());
    let first = lines.next().unwrap_or("error: bad arguments").trim_end();
    let rest: Vec<&str> = lines.map(str::trim).collect();
    match rest.is_empty() {
        true => first.to_string(),
        false => format!("{first} {}", rest.join(", ")),
    }
}

/// Mesa's Vulkan drivers (lavapipe among them) connect to Wayland while listing adapters; without a
/// session, libwayland prints "error: XDG_RUNTIME_DIR is invalid or not set in the environment"
/// twice, on runs that succeed. With neither XDG_RUNTIME_DIR nor WAYLAND_DISPLAY set there is no
/// session to find, and an absolute WAYLAND_DISPLAY that does not exist makes the connection fail
/// without a word. Done first thing, while the process has one thread (setting the environment
/// races with other threads reading it).
fn quiet_wayland_probe() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none()
        && std::env::var_os("WAYLAND_DISPLAY").is_none()
    {
        std::env::set_var("WAYLAND_DISPLAY", NO_WAYLAND_SESSION);
    }
}

/// The WAYLAND_DISPLAY [`quiet_wayland_probe`] sets: a socket that does not exist.
const NO_WAYLAND_SESSION: &str = "/nonexistent/vicinity-no-wayland-session";
