//! `vicinity info`: what a volume file or DICOM directory holds; `vicinity convert`: the same
//! volume in another format.

use std::path::{Path, PathBuf};

use clap::Args;
use serde_json::json;
use vicinity::Volume;

use crate::args::{check_output_before_run, read_input_with_sources, Failure, RawArgs, SelectArgs};

#[derive(Args)]
pub struct InfoArgs {
    /// A volume file (NRRD, NIfTI, MetaImage) or a directory of DICOM slices.
    input: PathBuf,
    #[command(flatten)]
    select: SelectArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// No progress bar (drawn only on a terminal, while a file too large to read whole is
    /// scanned for its range).
    #[arg(short, long)]
    quiet: bool,
}

pub fn info(args: InfoArgs) -> Result<(), Failure> {
    use vicinity::io::Format;
    let path = &args.input;
    let format = Format::detect(path)?;
    let mut series_json = serde_json::Value::Null;
    let mut skipped_json = serde_json::Value::Null;
    let mut unreadable_json = serde_json::Value::Null;
    let mut lines: Vec<String> = vec![format!("file: {}", path.display())];
    let volume = if format == Format::Dicom {
        dicom_listing(
            path,
            &args,
            &mut lines,
            [&mut series_json, &mut skipped_json, &mut unreadable_json],
        )?
        .as_ref()
        .map(Summary::of)
    } else {
        lines.push(format!("format: {}", format.name()));
        Some(Summary::of_file(
            path,
            &args.select.options(),
            args.quiet,
            &mut lines,
        )?)
    };
    let mut report = json!({
        "file": path.display().to_string(),
        "format": format.name(),
        "series": series_json,
        "skipped": skipped_json,
        "unreadable": unreadable_json,
    });
    if let Some(summary) = volume {
        let g = &summary.geometry;
        let d = summary.dims;
        let range = summary.range;
        let code = vicinity::io::orientation_code(g);
        lines.push(format!(
            "sizes: {}×{}×{} ({} voxels)",
            d[0],
            d[1],
            d[2],
            d.iter().map(|&n| n as u64).product::<u64>()
        ));
        lines.push(format!("type: {}", summary.ty.name()));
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
        let assumed = if vicinity::io::is_anatomical(g.space.as_deref()) {
            ""
        } else {
            ", taken as left-posterior-superior as ITK does"
        };
        lines.push(format!(
            "space: {}{assumed} (index axes point {code})",
            g.space.as_deref().unwrap_or("none declared"),
        ));
        if let Some((lo, hi)) = range {
            lines.push(format!("range: {lo} .. {hi}"));
        }
        let obj = report.as_object_mut().expect("an object");
        obj.insert("dims".into(), json!(d));
        obj.insert("type".into(), json!(summary.ty.name()));
        obj.insert("spacing".into(), json!(g.spacing));
        obj.insert("origin".into(), json!(g.origin));
        obj.insert("axes".into(), json!(g.axes));
        obj.insert("space".into(), json!(g.space));
        obj.insert("orientation".into(), json!(code));
        obj.insert("range".into(), json!(range.map(|(a, b)| [a, b])));
    }
    if args.json {
        out!("{report}");
    } else {
        out!("{}", lines.join("\n"));
    }
    Ok(())
}

/// What `info` shows of a volume.
struct Summary {
    dims: [usize; 3],
    ty: vicinity::ScalarType,
    geometry: vicinity::Geometry,
    range: Option<(f64, f64)>,
}

impl Summary {
    fn of(volume: &Volume) -> Summary {
        Summary {
            dims: volume.dims(),
            ty: volume.samples().scalar_type(),
            geometry: volume.geometry.clone(),
            range: volume.samples().range(),
        }
    }

    /// The file read whole; or, past the whole-read limit of 2³⁰ voxels, read a slab at a time
    /// through its layout (as a bricked run reads it), which `lines` then says.
    fn of_file(
        path: &Path,
        options: &vicinity::io::ReadOptions,
        quiet: bool,
        lines: &mut Vec<String>,
    ) -> Result<Summary, Failure> {
        let whole_error = match vicinity::io::read_with(path, options) {
            Ok(volume) => return Ok(Summary::of(&volume)),
            Err(e) => e,
        };
        let layout = match vicinity::io::layout::open(path, options) {
            Ok(Some(l)) if l.voxels() > vicinity::volume::MAX_VOXELS => l,
            _ => return Err(whole_error.into()),
        };
        let [nx, ny, nz] = layout.dims;
        let slab = ((1usize << 24) / (nx * ny)).clamp(1, nz);
        let mut range: Option<(f64, f64)> = None;
        // A scan of up to 2⁴⁰ voxels (a TiB or more) takes minutes: its progress, by voxels.
        let template =
            "{spinner} scanning for the range: {human_pos}/{human_len} voxels {wide_bar} {eta}";
        let bar = crate::compute::progress_bar(quiet, template);
        if let Some(bar) = &bar {
            bar.set_length(layout.voxels() as u64);
        }
        for z0 in (0..nz).step_by(slab) {
            let z1 = (z0 + slab).min(nz) - 1;
            let part = layout.read_box([[0, nx - 1], [0, ny - 1], [z0, z1]])?;
            if let Some((lo, hi)) = part.samples().range() {
                range = Some(range.map_or((lo, hi), |(a, b)| (a.min(lo), b.max(hi))));
            }
            if let Some(bar) = &bar {
                bar.set_position(((z1 + 1) * nx * ny) as u64);
            }
        }
        if let Some(bar) = bar {
            bar.finish_and_clear();
        }
        lines.push(format!(
            "read: by brick only (past the {} voxels of a whole read; `compute --memory-limit` or \
             `--brick` runs it)",
            vicinity::volume::MAX_VOXELS
        ));
        Ok(Summary {
            dims: layout.dims,
            ty: layout.sample_type(),
            geometry: layout.geometry,
            range,
        })
    }
}

#[derive(Args)]
pub struct ConvertArgs {
    /// A volume file (NRRD, NIfTI, MetaImage), a directory of DICOM slices, or a headerless file
    /// with --raw-dims and --raw-type.
    input: PathBuf,
    /// The file to write: .nrrd, .nii, .nii.gz, .mha or .mhd.
    #[arg(short, long)]
    output: PathBuf,
    #[command(flatten)]
    select: SelectArgs,
    #[command(flatten)]
    raw: RawArgs,
    /// Compress the output's data with gzip (NRRD, MetaImage; a NIfTI is compressed by its
    /// .nii.gz name).
    #[arg(long)]
    gzip: bool,
}

pub fn convert(args: ConvertArgs) -> Result<(), Failure> {
    vicinity::io::Format::for_output_gzip(&args.output, args.gzip)?;
    let input = Some(args.input.clone());
    let (volume, _, sources) = read_input_with_sources(&input, &args.select, &args.raw)?;
    check_output_before_run(&args.output, args.gzip, &volume, &sources)?;
    vicinity::io::write(&args.output, &volume, args.gzip)?;
    Ok(())
}

/// Lists a DICOM directory's series; reads the one chosen (or the only one).
#[cfg(feature = "dicom")]
fn dicom_listing(
    path: &Path,
    args: &InfoArgs,
    lines: &mut Vec<String>,
    [series_json, skipped_json, unreadable_json]: [&mut serde_json::Value; 3],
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
    for (kind, n) in &directory.others {
        lines.push(format!(
            "skipped DICOM {kind}: {}",
            vicinity::io::dicom::files(*n)
        ));
    }
    *skipped_json = json!(directory.others);
    // Unreadable files are named: each fails its own series' read, and only that.
    if !directory.unreadable.is_empty() {
        let n = directory.unreadable.len();
        lines.push(format!(
            "unreadable: {n} DICOM file{} (each fails only the read of the series it names)",
            if n == 1 { "" } else { "s" }
        ));
    }
    for u in &directory.unreadable {
        let series = u.series.as_deref().unwrap_or("no series found in it");
        lines.push(format!("  {} [{series}]", u.error));
    }
    *unreadable_json = json!(directory
        .unreadable
        .iter()
        .map(
            |u| json!({"file": u.path.display().to_string(), "series": u.series,
            "error": u.error.to_string()})
        )
        .collect::<Vec<_>>());
    for s in &series {
        let inverted = match s.inverted {
            true => ", MONOCHROME1 (read inverted, as ITK reads it)",
            false => "",
        };
        let plural = if s.slices == 1 { "" } else { "s" };
        let uid = if s.uid.is_empty() {
            "(no SeriesInstanceUID)"
        } else {
            &s.uid
        };
        lines.push(format!(
            "series {uid}: {} slice{plural} of {}×{}, {} {:?}{inverted}",
            s.slices, s.size[0], s.size[1], s.modality, s.description
        ));
    }
    *series_json = json!(series
        .iter()
        .map(|s| json!({"uid": s.uid, "slices": s.slices, "size": s.size,
            "modality": s.modality, "description": s.description,
            "monochrome1_inverted": s.inverted}))
        .collect::<Vec<_>>());
    let volumes = series.iter().filter(|s| s.slices > 1).count();
    if series.len() > 1 && volumes != 1 && args.select.series.is_none() {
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
    _: [&mut serde_json::Value; 3],
) -> Result<Option<Volume>, Failure> {
    Ok(Some(vicinity::io::read(path)?))
}
