//! `vicinity compute`: a light volume from a volume file, written with the input's geometry.

use std::io::IsTerminal;
use std::path::PathBuf;

use clap::Args;
use serde_json::json;

use crate::args::{
    check_output_before_run, read_input_with_sources, EngineArgs, Failure, NeededArgs, RawArgs,
    SelectArgs,
};

#[derive(Args)]
pub struct ComputeArgs {
    /// Volume file (NRRD .nrrd/.nhdr, NIfTI .nii/.nii.gz/.hdr, MetaImage .mha/.mhd), a directory
    /// of DICOM slices, or a headerless file with --raw-dims and --raw-type.
    input: Option<PathBuf>,
    /// Output light volume, float32 with the input's geometry, in the format its name gives:
    /// .nrrd, .nii, .nii.gz, .mha or .mhd.
    #[arg(short, long)]
    output: PathBuf,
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

pub fn compute(args: ComputeArgs) -> Result<(), Failure> {
    // Refuse an unknown output name before spending the run.
    vicinity::io::Format::for_output_gzip(&args.output, args.gzip)?;
    let (volume, input_name, sources) =
        read_input_with_sources(&args.input, &args.select, &args.raw)?;
    // No output file may be one of the files just read (the header, a data file, a slice).
    check_output_before_run(&args.output, args.gzip, &volume, &sources)?;
    let params = args.engine.params(args.needed.needed()?);
    let with_origin = |e: vicinity::Error| match &args.input {
        Some(p) => e.with_origin(p),
        None => e,
    };
    // Bad input is refused before a device is opened (drivers may print on opening).
    vicinity::Engine::check(&volume, &params).map_err(with_origin)?;
    let engine = args.engine.engine()?;
    let bar = progress_bar(args.quiet);
    let mut progress = |done: usize, total: usize| {
        if let Some(bar) = &bar {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        }
    };
    let run = engine.run(&volume, &params, Default::default(), &mut progress);
    let (light, stats) = run.map_err(with_origin)?;
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    if !args.quiet && !args.json {
        for w in &stats.warnings {
            note!("vicinity: warning: {w}");
        }
    }
    vicinity::io::write(&args.output, &light.into_volume()?, args.gzip)?;
    let rate = stats.voxel_directions_per_second();
    let subset = stats.subset.as_ref();
    let gpu = stats.gpu.as_ref();
    if args.json {
        let report = json!({
            "input": input_name,
            "output": args.output.display().to_string(),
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
            args.output.display()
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
