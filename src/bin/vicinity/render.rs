//! `vicinity render`, `vicinity slices` and `vicinity demo`: images of a volume and its light
//! volume (`vicinity::render`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, ValueEnum};
use vicinity::render::{
    figure, presets, Image, Lighting, Mode, RenderOptions, Scene, Shading, View,
};
use vicinity::tf::TransferFunction;
use vicinity::{Backend, Engine, LightVolume, Needed, Params, Volume};

use crate::args::{
    output_failure, parse_angles, parse_size, read_input, usage, EngineArgs, Failure, RawArgs,
    SelectArgs,
};

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ShadingArg {
    Phong,
    Vicinity,
    Modulated,
    Separate,
    /// The three panels of the paper's Fig. 2: vicinity values, diffuse + specular, and
    /// vicinity shading (modulated).
    Figure,
}

/// Camera, lighting and renderer choices shared by `render` and `demo`.
#[derive(Args)]
pub(crate) struct ViewArgs {
    /// Camera azimuth about the volume's z axis from +x, and elevation from the xy-plane towards
    /// +z, in degrees (`0,90` looks down −z from above).
    #[arg(
        long,
        value_name = "AZ,EL",
        default_value = "-90,10",
        allow_hyphen_values = true,
        value_parser = parse_angles
    )]
    view: [f64; 2],
    /// Degrees the image turns clockwise about the view direction (180 turns a volume whose z
    /// axis points down upright) [default: 0; demo: 180].
    #[arg(long, allow_hyphen_values = true)]
    roll: Option<f64>,
    /// 1 frames the whole volume; larger values magnify [default: 1; demo: 1.3].
    #[arg(long)]
    zoom: Option<f64>,
    /// Size of each panel in pixels.
    #[arg(long, value_name = "WxH", default_value = "400x400", value_parser = parse_size)]
    size: [u32; 2],
    /// Light direction relative to the view, in degrees to the right of and above it
    /// (`0,0`: a headlight from the camera).
    #[arg(
        long,
        value_name = "AZ,EL",
        default_value = "-25,25",
        allow_hyphen_values = true,
        value_parser = parse_angles
    )]
    light_dir: [f64; 2],
    /// Weight of Ẽ in the separate model.
    #[arg(long, default_value_t = 0.5)]
    ke: f64,
    /// Diffuse coefficient.
    #[arg(long, default_value_t = 0.8)]
    kd: f64,
    /// Specular coefficient.
    #[arg(long, default_value_t = 0.3)]
    ks: f64,
    /// Specular exponent n.
    #[arg(long, default_value_t = 24.0)]
    shininess: f64,
    /// Sample spacing along a ray, in voxel widths.
    #[arg(long, default_value_t = 0.5)]
    step: f64,
}

impl ViewArgs {
    /// The options for `mode`, with `roll` and `zoom` where the command line leaves them out.
    pub(crate) fn options(&self, mode: Mode, [roll, zoom]: [f64; 2]) -> RenderOptions {
        let [azimuth, elevation] = self.view;
        let [light_az, light_el] = self.light_dir;
        let [width, height] = self.size;
        RenderOptions {
            mode,
            view: View {
                azimuth,
                elevation,
                roll: self.roll.unwrap_or(roll),
                zoom: self.zoom.unwrap_or(zoom),
                width,
                height,
            },
            lighting: Lighting {
                azimuth: light_az,
                elevation: light_el,
                k_e: self.ke,
                k_d: self.kd,
                k_s: self.ks,
                shininess: self.shininess,
            },
            step: self.step,
            ..RenderOptions::default()
        }
    }
}

#[derive(Args)]
pub struct RenderArgs {
    /// The volume (any format `compute` reads; the built-in CT head when left out).
    input: Option<PathBuf>,
    /// Output PNG.
    #[arg(short, long)]
    output: PathBuf,
    /// A light volume of INPUT (from `vicinity compute`: its sizes, spacing, origin and axes must
    /// be INPUT's); without it, what the view needs is computed first.
    #[arg(long, value_name = "LIGHT")]
    light: Option<PathBuf>,
    /// Render the isosurface at this value.
    #[arg(
        long,
        value_name = "V",
        allow_hyphen_values = true,
        conflicts_with = "tf"
    )]
    iso: Option<f64>,
    /// Volume-render through a transfer function: a file (`VALUE OPACITY [R G B]` per line) or a
    /// preset: ct-bone, ct-skin, mri-brain.
    #[arg(long, value_name = "FILE|PRESET")]
    tf: Option<String>,
    #[arg(long, value_enum, default_value_t = ShadingArg::Figure)]
    shading: ShadingArg,
    #[command(flatten)]
    view: ViewArgs,
    #[command(flatten)]
    engine: EngineArgs,
    #[command(flatten)]
    select: SelectArgs,
    #[command(flatten)]
    raw: RawArgs,
}

/// `--tf`: a file if one exists by that name, else a preset resolved for `volume`.
pub(crate) fn transfer_function(arg: &str, volume: &Volume) -> Result<TransferFunction, Failure> {
    let path = Path::new(arg);
    if path.exists() {
        return Ok(TransferFunction::read(path)?);
    }
    let tf = presets::for_volume(arg, volume).ok_or_else(|| {
        usage(format!(
            "--tf {arg:?}: no such file, and not a preset ({})",
            presets::NAMES.join(", ")
        ))
    })?;
    let points: Vec<String> = tf
        .points
        .iter()
        .map(|p| format!("{} {}", p.value, p.opacity))
        .collect();
    note!("vicinity: --tf {arg}: {}", points.join(", "));
    Ok(tf)
}

/// Refuses a light volume (read from `path`) placed elsewhere than the volume it is to shade:
/// spacing, origin or axes that differ in one frame (LPS), beyond what a format's float32
/// header rounds (24 bits; 1e-4 mm and 1e-6 of the origin's size for the origin).
fn check_same_place(
    volume: &vicinity::Geometry,
    light: &vicinity::Geometry,
    path: &Path,
) -> Result<(), Failure> {
    let lps = "left-posterior-superior";
    let (v, l) = (
        vicinity::io::geometry_in(volume, lps),
        vicinity::io::geometry_in(light, lps),
    );
    let near = |a: f64, b: f64, tol: f64| (a - b).abs() <= tol;
    let reach = v.origin.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let what = if !(0..3).all(|a| near(v.spacing[a], l.spacing[a], 1e-5 * v.spacing[a])) {
        Some((
            "spacing",
            format!("{:?}", l.spacing),
            format!("{:?}", v.spacing),
        ))
    } else if !(0..3).all(|a| near(v.origin[a], l.origin[a], 1e-4 + 1e-6 * reach)) {
        Some((
            "origin",
            format!("{:?}", l.origin),
            format!("{:?}", v.origin),
        ))
    } else if !(0..3).all(|a| (0..3).all(|c| near(v.axes[a][c], l.axes[a][c], 1e-5))) {
        Some(("axes", format!("{:?}", l.axes), format!("{:?}", v.axes)))
    } else {
        None
    };
    match what {
        None => Ok(()),
        Some((field, got, want)) => Err(vicinity::Error::Format {
            path: path.to_path_buf(),
            message: format!(
                "light volume's {field} {got} is not the volume's {want} (LPS): computed from \
                 another scan?"
            ),
        }
        .into()),
    }
}

/// The light volume for `volume`: read from `path` (checked against the volume), or computed
/// with `params` (which say what the view needs) on `engine`.
pub(crate) fn light_for(
    volume: &Volume,
    path: Option<&Path>,
    params: &Params,
    engine: &Engine,
) -> Result<(Vec<f32>, String), Failure> {
    if let Some(path) = path {
        return Ok((
            read_light(volume, path)?,
            format!("read {}", path.display()),
        ));
    }
    let (light, stats) = compute_with_stats(volume, params, engine)?;
    Ok((
        light.values,
        format!(
            "computed on {} in {:.2} s ({} directions)",
            stats.backend, stats.seconds, stats.directions
        ),
    ))
}

/// The light volume of `volume` read from `path`, checked to be placed where the volume is.
pub(crate) fn read_light(volume: &Volume, path: &Path) -> Result<Vec<f32>, Failure> {
    let light = LightVolume::from_volume(vicinity::io::read(path)?, path, volume.dims())?;
    check_same_place(&volume.geometry, &light.geometry, path)?;
    Ok(light.values)
}

/// The light volume a view needs, by the library's run plan, kept in memory (the volume is
/// lent, as the renderer shows it afterwards).
fn compute_with_stats(
    volume: &Volume,
    params: &Params,
    engine: &Engine,
) -> Result<(LightVolume, vicinity::RunStats), Failure> {
    Ok(compute_in_memory(
        volume,
        params,
        engine,
        None,
        &mut |_, _| {},
    )?)
}

/// [`compute_with_stats`] for callers that stop it (`cancel`, checked before each sweep) or show
/// its progress (sweeps done, of all).
pub(crate) fn compute_in_memory(
    volume: &Volume,
    params: &Params,
    engine: &Engine,
    cancel: Option<vicinity::Cancel>,
    progress: &mut dyn FnMut(usize, usize),
) -> vicinity::Result<(LightVolume, vicinity::RunStats)> {
    use vicinity::run::{Input, Limits, Output, Plan};
    let input = Input::Borrowed {
        volume,
        name: String::new(),
        sources: Vec::new(),
    };
    let mut plan = Plan::new(
        input,
        params,
        engine.backend(),
        Limits::default(),
        Output::Memory,
    )?;
    if let Some(cancel) = cancel {
        plan = plan.with_cancel(cancel);
    }
    let outcome = plan.run(engine, progress)?;
    let light = outcome.light.expect("a run to memory returns its light");
    Ok((
        light,
        outcome.stats.expect("a whole run reports its statistics"),
    ))
}

/// Captioned images.
type Panels = Vec<(String, Image)>;

/// The panels `shading` asks for, rendered; and the renderer that drew them.
fn panels(
    scene: &Scene,
    options: &RenderOptions,
    shading: ShadingArg,
    engine: &Engine,
) -> Result<(Panels, Backend), Failure> {
    let models: &[Shading] = match shading {
        ShadingArg::Phong => &[Shading::Phong],
        ShadingArg::Vicinity => &[Shading::Vicinity],
        ShadingArg::Modulated => &[Shading::Modulated],
        ShadingArg::Separate => &[Shading::Separate],
        ShadingArg::Figure => &[Shading::Vicinity, Shading::Phong, Shading::Modulated],
    };
    let mut out = Vec::new();
    for &model in models {
        let options = RenderOptions {
            shading: model,
            ..options.clone()
        };
        out.push((model.label().to_string(), engine.render(scene, &options)?));
    }
    Ok((out, engine.backend()))
}

fn write_panels(path: &Path, panels: &[(String, Image)], captions: bool) -> Result<(), Failure> {
    let image = if captions {
        figure::compose(panels)
    } else {
        figure::to_rgb_image(&panels[0].1)
    };
    Ok(figure::write_png(path, &image)?)
}

pub fn render(args: RenderArgs) -> Result<(), Failure> {
    check_png(&args.output)?;
    let (volume, name) = read_input(&args.input, &args.select, &args.raw)?;
    let mode = match (&args.iso, &args.tf) {
        (Some(v), None) => Mode::Iso(*v),
        (None, Some(tf)) => Mode::Volume(transfer_function(tf, &volume)?),
        _ => return Err(usage("give --iso V or --tf FILE|PRESET")),
    };
    let options = args.view.options(mode.clone(), [0.0, 1.0]);
    // Bad options and an unwritable output are found before the light volume is computed.
    options.validate()?;
    vicinity::io::probe_output(&args.output)?;
    let engine = args.engine.engine()?;
    let start = Instant::now();
    let needs_light = args.shading != ShadingArg::Phong;
    let (light, how) = if needs_light {
        let params = args.engine.params(mode.needed());
        let (light, how) = light_for(&volume, args.light.as_deref(), &params, engine)?;
        (Some(light), how)
    } else {
        (None, "not needed".into())
    };
    let light_seconds = start.elapsed().as_secs_f64();
    let scene = Scene::new(&volume, light.as_deref()).map_err(|e| match &args.input {
        Some(p) => Failure::from(e.with_origin(p)),
        None => e.into(),
    })?;
    let start = Instant::now();
    let (panels, by) = panels(&scene, &options, args.shading, engine)?;
    let render_seconds = start.elapsed().as_secs_f64();
    write_panels(&args.output, &panels, args.shading == ShadingArg::Figure)?;
    note!(
        "{name}: light volume {how} ({light_seconds:.2} s); {} panel(s) rendered on {by} in {render_seconds:.2} s -> {}",
        panels.len(),
        args.output.display()
    );
    Ok(())
}

pub(crate) fn check_png(path: &Path) -> Result<(), Failure> {
    let png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if png {
        Ok(())
    } else {
        Err(usage(format!(
            "{}: the output must be a .png file",
            path.display()
        )))
    }
}

#[derive(Args)]
pub struct SlicesArgs {
    /// A light volume (values in [0, 1]), or any volume.
    light: PathBuf,
    /// Output PNG.
    #[arg(short, long)]
    output: PathBuf,
    /// The volume the light volume was computed from, shown in a second row (its full range).
    #[arg(long, value_name = "VOLUME")]
    input: Option<PathBuf>,
    /// Height of each slice in pixels.
    #[arg(long, default_value_t = 256)]
    height: u32,
}

pub fn slices(args: SlicesArgs) -> Result<(), Failure> {
    check_png(&args.output)?;
    if !(16..=4096).contains(&args.height) {
        return Err(usage(format!(
            "--height {}: expected 16..4096 pixels",
            args.height
        )));
    }
    let light = vicinity::io::read(&args.light)?;
    let mut rows = vec![figure::slices(&light, [0.0, 1.0], args.height)];
    if let Some(path) = &args.input {
        let volume = vicinity::io::read(path)?;
        if volume.dims() != light.dims() {
            return Err(usage(format!(
                "{}: sizes {:?} differ from the light volume's {:?}",
                path.display(),
                volume.dims(),
                light.dims()
            )));
        }
        check_same_place(&volume.geometry, &light.geometry, &args.light)?;
        let (lo, hi) = volume.samples().range().unwrap_or((0.0, 1.0));
        rows.push(figure::slices(&volume, [lo, hi], args.height));
    }
    figure::write_png(&args.output, &figure::stack(&rows))?;
    note!("{} -> {}", args.light.display(), args.output.display());
    Ok(())
}

#[derive(Args)]
pub struct DemoArgs {
    /// Folder for the figures (created when missing).
    #[arg(short, long, default_value = "vicinity-demo")]
    output: PathBuf,
    #[command(flatten)]
    view: ViewArgs,
    #[command(flatten)]
    engine: EngineArgs,
}

/// The demo's surfaces of the built-in CT head: (name, isovalue).
const DEMO_SURFACES: [(&str, f64); 2] = [("skin", 500.0), ("bone", 1150.0)];

pub fn demo(args: DemoArgs) -> Result<(), Failure> {
    let total = Instant::now();
    let (volume, name) = read_input(&None, &SelectArgs::default(), &RawArgs::default())?;
    std::fs::create_dir_all(&args.output).map_err(|e| output_failure(&args.output, e))?;
    let ranges = DEMO_SURFACES.iter().map(|&(_, v)| [v, v]).collect();
    let params = args.engine.params(Needed::Values(ranges));
    args.view
        .options(Mode::Iso(DEMO_SURFACES[0].1), [180.0, 1.3])
        .validate()?;
    let engine = args.engine.engine()?;
    let (light, stats) = compute_with_stats(&volume, &params, engine)?;
    note!(
        "{name}: light volume for skin (500) and bone (1150), {} directions, on {} in {:.2} s",
        stats.directions,
        stats.backend,
        stats.seconds
    );
    let scene = Scene::new(&volume, Some(&light.values))?;
    for (surface, iso) in DEMO_SURFACES {
        let start = Instant::now();
        // headsq's z axis points down, from the crown to the chin.
        let options = args.view.options(Mode::Iso(iso), [180.0, 1.3]);
        let (panels, by) = panels(&scene, &options, ShadingArg::Figure, engine)?;
        let path = args.output.join(format!("headsq-{surface}.png"));
        write_panels(&path, &panels, true)?;
        out!("{}", path.display());
        note!(
            "  {surface} (iso {iso}): rendered on {by} in {:.2} s",
            start.elapsed().as_secs_f64()
        );
    }
    note!("demo done in {:.2} s", total.elapsed().as_secs_f64());
    Ok(())
}
