//! `vicinity report`: error against run time over a matrix of settings (`vicinity::report`).

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use vicinity::report::{self, scenes, RealInput, ReportOptions};
use vicinity::{Backend, Engine, Occlusion, Params, Radius};

use crate::args::{
    backend_parser, occlusion_parser, output_failure, parse_radius, read_input, usage, Failure,
    RawArgs, SelectArgs,
};

#[derive(Args)]
pub struct ReportArgs {
    /// Real volumes to measure (the built-in CT head when none is given and --no-volumes is not).
    inputs: Vec<PathBuf>,
    /// Folder for report.csv, report.md and report.png (created when missing).
    #[arg(short, long, default_value = "vicinity-report")]
    output: PathBuf,
    /// Isovalue whose surface voxels are measured, one for all inputs or one per input
    /// [default for the built-in CT head: 1150].
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    iso: Vec<f64>,
    /// Direction counts of the matrix.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "12,42,162,642,2562,10242"
    )]
    directions: Vec<usize>,
    /// Directions of the CPU reference for real volumes.
    #[arg(long, default_value_t = 10242)]
    reference: usize,
    /// Occlusion methods for real volumes.
    #[arg(long, value_delimiter = ',', default_value = "partial,binary", value_parser = occlusion_parser())]
    occlusion: Vec<Occlusion>,
    /// Backends: cpu, gpu, or auto (the CPU, and the GPU when any adapter is found, lavapipe
    /// included: the report measures every backend there is).
    #[arg(long, value_delimiter = ',', default_value = "auto", value_parser = backend_parser())]
    backends: Vec<Backend>,
    /// GPU ring depths to time besides the default (a speed option: overflowing walks are
    /// redone exactly).
    #[arg(long, value_delimiter = ',')]
    ring_depths: Vec<u32>,
    /// Direction counts the GPU runs [default: all of --directions].
    #[arg(long, value_delimiter = ',')]
    gpu_directions: Vec<usize>,
    /// Vicinity radius for real volumes (voxel widths, or mm).
    #[arg(long, default_value = "100", value_parser = parse_radius, allow_hyphen_values = true)]
    radius: Radius,
    /// Leave out the built-in analytic scenes.
    #[arg(long)]
    no_scenes: bool,
    /// Leave out real volumes (the built-in CT head included).
    #[arg(long)]
    no_volumes: bool,
    /// Run nothing: redraw report.md and report.png in the output folder from a report.csv.
    #[arg(long, value_name = "CSV")]
    replot: Option<PathBuf>,
}

fn replot(csv: &std::path::Path, output: &std::path::Path) -> Result<(), Failure> {
    let text = String::from_utf8(vicinity::io::read_file(csv)?)
        .map_err(|_| usage(format!("{}: is not a text file (not UTF-8)", csv.display())))?;
    let rows = report::parse_csv(&text).map_err(|e| usage(format!("{}: {e}", csv.display())))?;
    std::fs::create_dir_all(output).map_err(|e| output_failure(output, e))?;
    let header = format!("# vicinity report\n\nRedrawn from `{}`.", csv.display());
    let md = output.join("report.md");
    vicinity::io::write_atomic(&md, |w| {
        w.write_all(report::markdown(&rows, &header).as_bytes())
    })?;
    let png = output.join("report.png");
    vicinity::render::figure::write_png(&png, &report::plot::draw(&rows))?;
    out!("{}\n{}", md.display(), png.display());
    Ok(())
}

/// The backends to run, and the GPU adapter's description. `auto` is the CPU and, when any
/// adapter opens, the GPU.
fn backends(args: &ReportArgs) -> Result<(Vec<Backend>, String), Failure> {
    let mut out = Vec::new();
    let mut adapter = String::from("none");
    for &b in &args.backends {
        let gpu = match b {
            Backend::Cpu => {
                out.push(Backend::Cpu);
                continue;
            }
            Backend::Auto => {
                out.push(Backend::Cpu);
                match Engine::shared(Backend::Gpu) {
                    Ok(engine) => engine,
                    Err(_) => continue,
                }
            }
            Backend::Gpu => Engine::shared(Backend::Gpu)?,
        };
        adapter = gpu.adapter().unwrap_or_default();
        out.push(Backend::Gpu);
    }
    out.dedup();
    Ok((out, adapter))
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

pub fn report(args: ReportArgs) -> Result<(), Failure> {
    if let Some(csv) = &args.replot {
        return replot(csv, &args.output);
    }
    let start = Instant::now();
    for &n in &args.directions {
        vicinity::DirectionSet::icosphere(n)?;
    }
    if !vicinity::directions::ICOSPHERE_COUNTS.contains(&args.reference) {
        return Err(usage(format!(
            "--reference {}: not an icosphere size; use one of {:?}",
            args.reference,
            vicinity::directions::ICOSPHERE_COUNTS
        )));
    }
    let occlusions = args.occlusion.clone();
    let (backends, adapter) = backends(&args)?;
    let params = Params {
        radius: args.radius,
        ..Params::default()
    };
    let real = real_inputs(&args, &params)?;
    let analytic = if args.no_scenes {
        Vec::new()
    } else {
        scenes::all()
    };
    let options = ReportOptions {
        directions: args.directions.clone(),
        reference: args.reference,
        occlusions,
        backends,
        ring_depths: args.ring_depths.clone(),
        gpu_directions: (!args.gpu_directions.is_empty()).then(|| args.gpu_directions.clone()),
    };
    std::fs::create_dir_all(&args.output).map_err(|e| output_failure(&args.output, e))?;
    let rows = report::run(&analytic, &real, &options, &mut |r| {
        note!(
            "{:<28} {:<4} {:<7} {:<8} {:>6} dirs {:>9.3} s  rms {:.2e}  max {:.2e}",
            r.scene,
            r.backend,
            r.occlusion.name(),
            r.variant,
            r.directions,
            r.seconds,
            r.rms,
            r.max
        );
    })?;
    let header = format!(
        "# vicinity report\n\nMachine: {} ({} threads); GPU adapter: {adapter}. Reference: the continuum \
         closed form for the analytic scenes, the CPU at {} directions for real volumes (r = {} \
         for those). Errors are |ΔẼ| over the surface voxels (real volumes: every corner of a cell \
         spanning the isovalue) or the probes (analytic scenes); see `src/report/mod.rs`. Command: \
         `vicinity {}`.",
        cpu_model(),
        rayon::current_num_threads(),
        args.reference,
        args.radius,
        std::env::args().skip(1).collect::<Vec<_>>().join(" ")
    );
    let mut header = header + "\n";
    for scene in &analytic {
        header += &format!(
            "\n- {}: {} = {:.4} at {} probes",
            scene.name,
            scene.formula,
            scene.probes.first().map_or(f64::NAN, |p| p.1),
            scene.probes.len()
        );
    }
    let write = |name: &str, bytes: &[u8]| {
        let path = args.output.join(name);
        vicinity::io::write_atomic(&path, |w| w.write_all(bytes))?;
        out!("{}", path.display());
        Ok::<(), Failure>(())
    };
    write("report.csv", report::csv(&rows).as_bytes())?;
    write("report.md", report::markdown(&rows, &header).as_bytes())?;
    let png = args.output.join("report.png");
    vicinity::render::figure::write_png(&png, &report::plot::draw(&rows))?;
    out!("{}", png.display());
    note!(
        "{} rows in {:.1} s",
        rows.len(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The real volumes to measure, each with its isovalue (the built-in CT head when none is given).
fn real_inputs(args: &ReportArgs, params: &Params) -> Result<Vec<RealInput>, Failure> {
    let mut real = Vec::new();
    if args.no_volumes {
        return Ok(real);
    }
    let inputs: Vec<Option<PathBuf>> = if args.inputs.is_empty() {
        vec![None]
    } else {
        args.inputs.iter().cloned().map(Some).collect()
    };
    if args.iso.len() > 1 && args.iso.len() != inputs.len() {
        return Err(usage(format!(
            "--iso: {} values for {} inputs (give one, or one per input)",
            args.iso.len(),
            inputs.len()
        )));
    }
    for (k, input) in inputs.iter().enumerate() {
        let iso = match (args.iso.get(k).or(args.iso.first()), input) {
            (Some(&v), _) => v,
            (None, None) => 1150.0,
            (None, Some(p)) => {
                return Err(usage(format!(
                    "{}: give --iso V, the surface whose voxels are measured",
                    p.display()
                )))
            }
        };
        let (volume, name) = read_input(input, &SelectArgs::default(), &RawArgs::default())?;
        let name = match input {
            Some(p) => p
                .file_name()
                .map_or(name, |f| f.to_string_lossy().into_owned()),
            None => "headsq".into(),
        };
        if report::surface_voxels(&volume, iso).is_empty() {
            return Err(usage(format!("{name}: no surface at iso {iso}")));
        }
        real.push(RealInput {
            name,
            volume,
            iso,
            params: params.clone(),
        });
    }
    Ok(real)
}
