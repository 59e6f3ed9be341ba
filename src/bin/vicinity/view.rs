//! `vicinity view`: a window showing a volume ray-cast by the render kernel, with an egui panel
//! beside it. The scene stays on the device (`gpu::render::Renderer`): a change of view or
//! settings is one dispatch into the image buffer, which a fragment shader (`shaders/blit.wgsl`)
//! copies into the window under the panel. A frame shows the bytes `vicinity render` writes to
//! its PNG for the same view.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use clap::Args;
use vicinity::gpu::render::Renderer;
use vicinity::gpu::Gpu;
use vicinity::render::{figure, Mode, RenderOptions, Scene, Shading};
use vicinity::Volume;
use winit::application::ApplicationHandler;
use winit::dpi::PhysicalSize;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

use crate::args::{read_input, usage, EngineArgs, Failure, RawArgs, SelectArgs};
use crate::render::{check_png, compute_in_memory, read_light, transfer_function, ViewArgs};

/// Width of the control panel, in logical pixels.
const PANEL: f32 = 260.0;

/// `--roll` and `--zoom` where the command line leaves them out: the built-in head upright, as
/// `demo` shows it.
const DEFAULT_ROLL: f64 = 180.0;
const DEFAULT_ZOOM: f64 = 1.3;

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelArg {
    Phong,
    Vicinity,
    Modulated,
    Separate,
}

impl ModelArg {
    fn shading(self) -> Shading {
        match self {
            ModelArg::Phong => Shading::Phong,
            ModelArg::Vicinity => Shading::Vicinity,
            ModelArg::Modulated => Shading::Modulated,
            ModelArg::Separate => Shading::Separate,
        }
    }
}

#[derive(Args)]
pub struct ViewCommandArgs {
    /// The volume (any format `compute` reads; the built-in CT head when left out).
    input: Option<PathBuf>,
    /// A light volume of INPUT (from `vicinity compute`); without it one is computed in the
    /// background, coarse direction sets first.
    #[arg(long, value_name = "LIGHT")]
    light: Option<PathBuf>,
    /// Start on the isosurface at this value [default: the middle of the data's range].
    #[arg(
        long,
        value_name = "V",
        allow_hyphen_values = true,
        conflicts_with = "tf"
    )]
    iso: Option<f64>,
    /// Start on a volume rendering through a transfer function: a file (`VALUE OPACITY [R G B]`
    /// per line) or a preset: ct-bone, ct-skin, mri-brain.
    #[arg(long, value_name = "FILE|PRESET")]
    tf: Option<String>,
    #[arg(long, value_enum, default_value_t = ModelArg::Modulated)]
    shading: ModelArg,
    /// After `--after-frames` frames, write the window's contents to this PNG, print the
    /// `vicinity render` command line of the view on stdout, and close.
    #[arg(long, value_name = "PNG")]
    screenshot: Option<PathBuf>,
    /// Frames drawn before `--screenshot` is taken.
    #[arg(long, value_name = "N", default_value_t = 3, requires = "screenshot")]
    after_frames: u32,
    /// Take `--screenshot` when F12 is pressed instead (for scripted input, e.g. xdotool).
    #[arg(long, requires = "screenshot", conflicts_with = "after_frames")]
    on_key: bool,
    /// `--size` is the image's size; the window adds the panel on its left.
    #[command(flatten)]
    view: ViewArgs,
    #[command(flatten)]
    engine: EngineArgs,
    #[command(flatten)]
    select: SelectArgs,
    #[command(flatten)]
    raw: RawArgs,
}

pub fn view(args: ViewCommandArgs) -> Result<(), Failure> {
    if let Some(path) = &args.screenshot {
        check_png(path)?;
        vicinity::io::probe_output(path)?;
    }
    let event_loop = event_loop()?;
    let (volume, name) = read_input(&args.input, &args.select, &args.raw)?;
    let volume = Arc::new(volume);
    let (lo, hi) = volume.samples().range().unwrap_or((0.0, 1.0));
    let mode = match (&args.iso, &args.tf) {
        (Some(v), _) => Mode::Iso(*v),
        (None, Some(tf)) => Mode::Volume(transfer_function(tf, &volume)?),
        (None, None) => Mode::Iso(0.5 * lo + 0.5 * hi),
    };
    let tf_arg = args.tf.clone();
    let mut options = args.view.options(mode, [DEFAULT_ROLL, DEFAULT_ZOOM]);
    options.shading = args.shading.shading();
    options.validate()?;
    // The light volume serves every isovalue and transfer function, so it is made for all
    // voxels: read at once from --light, or computed in the background, coarse direction sets
    // first, while the window shows phong shading until the first arrives.
    let wanted = options.shading;
    let light = match &args.light {
        Some(path) => {
            let light = read_light(&volume, path)?;
            note!("{name}: light volume read {}", path.display());
            Some(light)
        }
        None => {
            options.shading = Shading::Phong;
            None
        }
    };
    let scene = Scene::new(&volume, light.as_deref()).map_err(|e| match &args.input {
        Some(p) => Failure::from(e.with_origin(p)),
        None => e.into(),
    })?;
    let background = match light {
        Some(_) => None,
        None => Some(Background::start(
            volume.clone(),
            args.engine.params(vicinity::Needed::All),
            args.engine.engine()?,
            event_loop.create_proxy(),
        )),
    };
    let mut app = App {
        setup: Some(Setup {
            scene,
            info: info_lines(&name, &volume),
            range: [lo, hi],
        }),
        command: CommandLine {
            input: args.input.clone(),
            light: args.light.clone(),
            tf: tf_arg,
        },
        wanted: background.as_ref().map(|_| wanted),
        status: match &background {
            Some(b) => format!("light: computing {} directions…", b.levels[0]),
            None => "light: read from --light".into(),
        },
        background,
        queued: Vec::new(),
        options,
        screenshot: args.screenshot.map(|path| Shot {
            path,
            after: (!args.on_key).then_some(args.after_frames.max(1)),
            asked: false,
        }),
        running: None,
        failure: None,
    };
    let ran = event_loop
        .run_app(&mut app)
        .map_err(|e| Failure::from(vicinity::Error::BackendUnavailable(e.to_string())));
    // A window closed during a computation stops it before its next sweep.
    if let Some(b) = app.background.take() {
        b.stop();
        note!(
            "vicinity: view: closed while the light volume was computed; the computation stopped"
        );
    }
    ran?;
    match app.failure {
        Some(f) => Err(f),
        None => Ok(()),
    }
}

/// The event loop on the session's X11 display (on Wayland, XWayland's). No display is a
/// one-line error, before the volume is read.
fn event_loop() -> Result<EventLoop<Light>, Failure> {
    use winit::platform::x11::EventLoopBuilderExtX11;
    if std::env::var_os("DISPLAY").is_none_or(|v| v.is_empty()) {
        return Err(usage(
            "view needs a display: DISPLAY is not set (an X11 display; on Wayland, XWayland \
             provides one; on a machine without a display, run it under xvfb-run)",
        ));
    }
    EventLoop::with_user_event()
        .with_x11()
        .build()
        .map_err(|e| {
            Failure::from(vicinity::Error::BackendUnavailable(format!(
                "view: cannot open the display: {e}"
            )))
        })
}

/// What the window needs before it exists.
struct Setup {
    scene: Scene,
    info: Vec<String>,
    range: [f64; 2],
}

struct App {
    setup: Option<Setup>,
    /// The computation of the light volume, while it runs.
    background: Option<Background>,
    /// The shading asked for, shown once the first light volume arrives.
    wanted: Option<Shading>,
    /// The light volume's state, for the panel.
    status: String,
    /// Light volumes that arrived before the window opened.
    queued: Vec<Light>,
    /// What `vicinity render` needs besides the options to draw the same view.
    command: CommandLine,
    options: RenderOptions,
    /// The scripted screenshot, after which the window closes.
    screenshot: Option<Shot>,
    running: Option<Running>,
    failure: Option<Failure>,
}

/// `--screenshot`: where, and when.
struct Shot {
    path: PathBuf,
    /// After this many frames; None: when F12 is pressed.
    after: Option<u32>,
    /// F12 was pressed.
    asked: bool,
}

/// The window and everything drawn on it.
struct Running {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    gpu: Gpu,
    scene: Scene,
    renderer: Renderer,
    blit: Blit,
    egui: egui::Context,
    egui_state: egui_winit::State,
    egui_renderer: egui_wgpu::Renderer,
    info: Vec<String>,
    range: [f64; 2],
    /// The options, the image rectangle (physical pixels: x, y, width, height) and the light
    /// volume's directions of the image in the pixel buffer; None until the first draw.
    drawn: Option<(RenderOptions, [u32; 4], usize)>,
    drag: Option<(f64, f64)>,
    cursor: (f64, f64),
    frames: u32,
    /// Directions of the light volume shown (0: none yet, or read from a file).
    light_directions: usize,
    modifiers: winit::keyboard::ModifiersState,
    /// Where the panel's "Save screenshot" asked the next frame to go.
    save: Option<PathBuf>,
    /// The panel asked for the `render` command line of the view.
    print_command: bool,
}

impl App {
    /// Whether a light volume that arrives now can replace the one shown.
    fn can_show_light(&self) -> bool {
        let Some(r) = &self.running else {
            return false;
        };
        let scripted = self.screenshot.as_ref().is_some_and(|s| s.after.is_some());
        let shown = r.drawn.as_ref().map(|d| d.2) == Some(r.light_directions);
        !scripted || shown
    }
}

impl ApplicationHandler<Light> for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        let Some(setup) = self.setup.take() else {
            return;
        };
        match Running::open(event_loop, setup, &self.options) {
            Ok(r) => {
                r.window.request_redraw();
                self.running = Some(r);
                if !self.queued.is_empty() && self.can_show_light() {
                    let event = self.queued.remove(0);
                    self.user_event(event_loop, event);
                }
            }
            Err(f) => {
                self.failure = Some(f);
                event_loop.exit();
            }
        }
    }

    fn user_event(&mut self, event_loop: &ActiveEventLoop, event: Light) {
        match event {
            Light::Progress {
                directions,
                done,
                total,
            } => self.status = format!("light: {directions} directions, sweep {done}/{total}"),
            // Before the window opens, and in a scripted run while the last light volume has
            // not been drawn yet (so that each is shown in at least one frame): kept for later.
            Light::Ready { .. } if !self.can_show_light() => self.queued.push(event),
            Light::Ready {
                directions,
                values,
                seconds,
                last,
            } => {
                let Some(r) = self.running.as_mut() else {
                    return;
                };
                if let Err(e) = r.renderer.set_light(&r.gpu, &values) {
                    self.failure = Some(e.into());
                    event_loop.exit();
                    return;
                }
                r.scene.light = values;
                if let Some(shading) = self.wanted.take() {
                    self.options.shading = shading;
                }
                self.status = format!("light: {directions} directions ({seconds:.2} s)");
                if !last {
                    self.status += ", computing more…";
                } else if let Some(b) = self.background.take() {
                    b.stop();
                }
                note!("vicinity: view: light volume of {directions} directions in {seconds:.2} s");
                r.light_directions = directions;
            }
            Light::Failed(message) => {
                self.failure = Some(Failure {
                    code: 1,
                    message: format!("view: computing the light volume: {message}"),
                });
                event_loop.exit();
            }
        }
        if let Some(r) = &self.running {
            r.window.request_redraw();
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _: WindowId, event: WindowEvent) {
        let Some(r) = self.running.as_mut() else {
            return;
        };
        let response = r.egui_state.on_window_event(&r.window, &event);
        if response.repaint {
            r.window.request_redraw();
        }
        match event {
            WindowEvent::CloseRequested | WindowEvent::Destroyed => event_loop.exit(),
            WindowEvent::Resized(size) => {
                r.config.width = size.width.max(1);
                r.config.height = size.height.max(1);
                r.surface.configure(&r.gpu.device, &r.config);
                r.window.request_redraw();
            }
            // Ctrl+Q closes the window, as the window manager's close button does.
            WindowEvent::KeyboardInput { event, .. }
                if event.state == ElementState::Pressed
                    && r.modifiers.control_key()
                    && event.logical_key == Key::Character("q".into()) =>
            {
                event_loop.exit()
            }
            WindowEvent::ModifiersChanged(m) => r.modifiers = m.state(),
            WindowEvent::KeyboardInput { event, .. }
                if event.state == ElementState::Pressed
                    && event.logical_key == Key::Named(NamedKey::F12) =>
            {
                if let Some(s) = self.screenshot.as_mut().filter(|s| s.after.is_none()) {
                    s.asked = true;
                } else {
                    r.save = Some(free_name());
                }
                r.window.request_redraw();
            }
            WindowEvent::CursorMoved { position, .. } => {
                r.cursor = (position.x, position.y);
                if let Some((x, y)) = r.drag {
                    let v = &mut self.options.view;
                    v.azimuth = (v.azimuth - 0.4 * (position.x - x)).rem_euclid(360.0);
                    v.elevation = (v.elevation + 0.4 * (position.y - y)).clamp(-89.0, 89.0);
                    r.drag = Some((position.x, position.y));
                    r.window.request_redraw();
                }
            }
            WindowEvent::MouseInput {
                state,
                button: MouseButton::Left,
                ..
            } => {
                r.drag = match state {
                    ElementState::Pressed if !response.consumed && r.in_image() => Some(r.cursor),
                    _ => None,
                };
            }
            WindowEvent::MouseWheel { delta, .. } if !response.consumed && r.in_image() => {
                let lines = match delta {
                    MouseScrollDelta::LineDelta(_, y) => y as f64,
                    MouseScrollDelta::PixelDelta(p) => p.y / 40.0,
                };
                let v = &mut self.options.view;
                v.zoom = (v.zoom * 1.1f64.powf(lines)).clamp(0.1, 50.0);
                r.window.request_redraw();
            }
            WindowEvent::RedrawRequested => {
                let shot = self.screenshot.as_ref().and_then(|s| {
                    // A scripted frame count waits for the last light volume too.
                    let due = match s.after {
                        Some(after) => {
                            r.frames + 1 >= after
                                && self.background.is_none()
                                && self.queued.is_empty()
                        }
                        None => s.asked,
                    };
                    due.then(|| s.path.clone())
                });
                let scripted = shot.is_some();
                let shot = shot.or_else(|| r.save.take());
                let describe = self.screenshot.is_some();
                match r.frame(&mut self.options, &self.status, shot.as_deref(), describe) {
                    Ok(()) if scripted => {
                        print_line(&self.command.render(&self.options));
                        event_loop.exit()
                    }
                    Ok(()) => {
                        if std::mem::take(&mut r.print_command) {
                            print_line(&self.command.render(&self.options));
                        }
                        if !self.queued.is_empty() && self.can_show_light() {
                            let event = self.queued.remove(0);
                            self.user_event(event_loop, event);
                            return;
                        }
                        let r = self.running.as_mut().expect("running");
                        if self.screenshot.as_ref().is_some_and(|s| s.after.is_some()) {
                            r.window.request_redraw();
                        }
                    }
                    Err(f) => {
                        self.failure = Some(f);
                        event_loop.exit();
                    }
                }
            }
            _ => {}
        }
    }
}

impl Running {
    fn open(
        event_loop: &ActiveEventLoop,
        setup: Setup,
        options: &RenderOptions,
    ) -> Result<Running, Failure> {
        let v = &options.view;
        let attributes = Window::default_attributes()
            .with_title("vicinity")
            .with_inner_size(PhysicalSize::new(PANEL as u32 + v.width, v.height));
        let window = Arc::new(event_loop.create_window(attributes).map_err(|e| {
            Failure::from(vicinity::Error::BackendUnavailable(format!(
                "view: cannot open a window: {e}"
            )))
        })?);
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_with_display_handle(
            Box::new(event_loop.owned_display_handle()),
        ));
        let surface = instance.create_surface(window.clone()).map_err(|e| {
            Failure::from(vicinity::Error::BackendUnavailable(format!(
                "view: no surface for the window: {e}"
            )))
        })?;
        let (gpu, adapter) = Gpu::for_surface(&instance, &surface)?;
        let caps = surface.get_capabilities(&adapter);
        let format = egui_wgpu::preferred_framebuffer_format(&caps.formats).map_err(|e| {
            Failure::from(vicinity::Error::BackendUnavailable(format!("view: {e}")))
        })?;
        if format.is_srgb() {
            note!("vicinity: view: the window has only sRGB formats ({format:?}); its colours are gamma-encoded twice");
        }
        let size = window.inner_size();
        let config = wgpu::SurfaceConfiguration {
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            format,
            color_space: wgpu::SurfaceColorSpace::Auto,
            width: size.width.max(1),
            height: size.height.max(1),
            desired_maximum_frame_latency: 2,
            present_mode: wgpu::PresentMode::AutoVsync,
            alpha_mode: wgpu::CompositeAlphaMode::Auto,
            view_formats: vec![],
        };
        surface.configure(&gpu.device, &config);
        let renderer = Renderer::new(&gpu, &setup.scene)?;
        let blit = Blit::new(&gpu.device, format);
        let egui = egui::Context::default();
        let egui_state = egui_winit::State::new(
            egui.clone(),
            egui::ViewportId::ROOT,
            &window,
            Some(window.scale_factor() as f32),
            None,
            Some(gpu.device.limits().max_texture_dimension_2d as usize),
        );
        let egui_renderer =
            egui_wgpu::Renderer::new(&gpu.device, format, egui_wgpu::RendererOptions::PREDICTABLE);
        note!("vicinity: view on {}", gpu.adapter_description());
        Ok(Running {
            window,
            surface,
            config,
            gpu,
            scene: setup.scene,
            renderer,
            blit,
            egui,
            egui_state,
            egui_renderer,
            info: setup.info,
            range: setup.range,
            drawn: None,
            drag: None,
            cursor: (0.0, 0.0),
            frames: 0,
            save: None,
            print_command: false,
            light_directions: 0,
            modifiers: Default::default(),
        })
    }

    /// Whether the cursor is over the image (not the panel).
    fn in_image(&self) -> bool {
        let Some((_, rect, _)) = &self.drawn else {
            return false;
        };
        let (x, y) = self.cursor;
        x >= rect[0] as f64
            && y >= rect[1] as f64
            && x < (rect[0] + rect[2]) as f64
            && y < (rect[1] + rect[3]) as f64
    }

    /// Runs the panel, redraws the image if its options or rectangle changed, and presents;
    /// with `shot`, also writes the frame to that PNG.
    fn frame(
        &mut self,
        options: &mut RenderOptions,
        status: &str,
        shot: Option<&std::path::Path>,
        describe: bool,
    ) -> Result<(), Failure> {
        let input = self.egui_state.take_egui_input(&self.window);
        let ppp = self.egui.pixels_per_point();
        let mut image_rect = egui::Rect::NOTHING;
        let has_light = self.renderer.has_light();
        let (info, range) = (&self.info, self.range);
        let mut asked = Asked::default();
        let output = self.egui.run_ui(input, |ui| {
            egui::Panel::left("controls")
                .exact_size(PANEL / ui.ctx().pixels_per_point())
                .resizable(false)
                .show(ui, |ui| {
                    egui::ScrollArea::vertical().show(ui, |ui| {
                        asked = controls(ui, options, info, status, range, has_light)
                    })
                });
            image_rect = ui.available_rect_before_wrap();
        });
        // For scripted input (tests/view.rs): where the slider is, in physical pixels.
        if self.frames == 0 && describe {
            if let Some(r) = asked.slider {
                let [x, y, w, h] = [r.min.x, r.min.y, r.width(), r.height()].map(|v| v * ppp);
                note!("vicinity: view: isovalue slider at {x:.0},{y:.0} {w:.0}×{h:.0}");
            }
        }
        if asked.save {
            self.save = Some(free_name());
            self.window.request_redraw();
        }
        self.print_command |= asked.command;
        self.egui_state
            .handle_platform_output(&self.window, output.platform_output);

        // The image's rectangle in physical pixels, inside the surface.
        let (sw, sh) = (self.config.width, self.config.height);
        let x0 = ((image_rect.min.x * ppp).round().max(0.0) as u32).min(sw - 1);
        let y0 = ((image_rect.min.y * ppp).round().max(0.0) as u32).min(sh - 1);
        let rect = [x0, y0, (sw - x0).max(1), (sh - y0).max(1)];
        options.view.width = rect[2];
        options.view.height = rect[3];
        let light = self.light_directions;
        if self.drawn.as_ref() != Some(&(options.clone(), rect, light)) {
            let frame = vicinity::render::Frame::new(&self.scene, options)?;
            self.renderer.draw(&self.gpu, &frame)?;
            if self.drawn.as_ref().map(|d| d.2) != Some(light) && options.shading.needs_light() {
                note!(
                    "vicinity: view: frame {} shows the light volume of {light} directions",
                    self.frames + 1
                );
            }
            self.drawn = Some((options.clone(), rect, light));
        }

        let texture = match self.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(t)
            | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
            wgpu::CurrentSurfaceTexture::Lost | wgpu::CurrentSurfaceTexture::Outdated => {
                self.surface.configure(&self.gpu.device, &self.config);
                self.window.request_redraw();
                return Ok(());
            }
            _ => {
                self.window.request_redraw();
                return Ok(());
            }
        };
        let device = &self.gpu.device;
        let queue = &self.gpu.queue;
        let screen = egui_wgpu::ScreenDescriptor {
            size_in_pixels: [sw, sh],
            pixels_per_point: ppp,
        };
        for (id, deltas) in &output.textures_delta.set {
            for delta in deltas {
                self.egui_renderer.update_texture(device, queue, *id, delta);
            }
        }
        let jobs = self.egui.tessellate(output.shapes, ppp);
        let mut encoder =
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        let mut extra =
            self.egui_renderer
                .update_buffers(device, queue, &mut encoder, &jobs, &screen);
        let pixels = self.renderer.pixels().expect("drawn above");
        let group = self.blit.bind(device, queue, pixels, rect);
        let shot_texture = shot.map(|_| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some("vicinity.view_screenshot"),
                size: wgpu::Extent3d {
                    width: sw,
                    height: sh,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: self.config.format,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
                view_formats: &[],
            })
        });
        // The frame, once into the window and, for a screenshot, once more into a texture that
        // can be read back (a surface texture need not allow copies): the same commands.
        let window_view = texture.texture.create_view(&Default::default());
        let shot_view = shot_texture
            .as_ref()
            .map(|t| t.create_view(&Default::default()));
        for view in std::iter::once(&window_view).chain(shot_view.as_ref()) {
            let mut pass = encoder
                .begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("vicinity.view"),
                    color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                        view,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                            store: wgpu::StoreOp::Store,
                        },
                        depth_slice: None,
                    })],
                    depth_stencil_attachment: None,
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                })
                .forget_lifetime();
            self.blit.draw(&mut pass, &group, rect);
            pass.set_viewport(0.0, 0.0, sw as f32, sh as f32, 0.0, 1.0);
            pass.set_scissor_rect(0, 0, sw, sh);
            self.egui_renderer.render(&mut pass, &jobs, &screen);
        }
        let readback = shot_texture
            .as_ref()
            .map(|t| Readback::record(device, &mut encoder, t));
        extra.push(encoder.finish());
        queue.submit(extra);
        for id in &output.textures_delta.free {
            self.egui_renderer.free_texture(id);
        }
        self.window.pre_present_notify();
        queue.present(texture);
        self.frames += 1;
        if let (Some(path), Some(readback)) = (shot, readback) {
            let rgb = readback.read(&self.gpu, self.config.format)?;
            figure::write_png(path, &rgb)?;
            note!(
                "vicinity: view: frame {} ({sw}×{sh}, image at {},{} {}×{}, light of {} directions) -> {}",
                self.frames,
                rect[0],
                rect[1],
                rect[2],
                rect[3],
                self.light_directions,
                path.display()
            );
        }
        Ok(())
    }
}

/// What the panel's buttons asked for in one frame.
#[derive(Default)]
struct Asked {
    /// Where the isovalue slider is, in points (None in a volume rendering).
    slider: Option<egui::Rect>,
    save: bool,
    command: bool,
}

/// The panel: what the volume is, the surface or transfer function, the shading and the light.
fn controls(
    ui: &mut egui::Ui,
    options: &mut RenderOptions,
    info: &[String],
    status: &str,
    [lo, hi]: [f64; 2],
    has_light: bool,
) -> Asked {
    ui.heading("vicinity");
    for line in info {
        ui.label(line);
    }
    ui.label(status);
    let mut slider = None;
    ui.separator();
    if let Mode::Iso(value) = &mut options.mode {
        ui.label("Isovalue");
        slider = Some(ui.add(egui::Slider::new(value, lo..=hi)).rect);
    } else {
        ui.label("Volume rendering (transfer function from --tf)");
    }
    ui.separator();
    ui.label("Shading");
    let models: &[Shading] = if has_light {
        &[
            Shading::Modulated,
            Shading::Vicinity,
            Shading::Phong,
            Shading::Separate,
        ]
    } else {
        &[Shading::Phong]
    };
    for &model in models {
        ui.radio_value(&mut options.shading, model, model.label());
    }
    ui.separator();
    let l = &mut options.lighting;
    ui.label("Light (degrees from the view)");
    ui.add(egui::Slider::new(&mut l.azimuth, -180.0..=180.0).text("azimuth"));
    ui.add(egui::Slider::new(&mut l.elevation, -90.0..=90.0).text("elevation"));
    ui.add(egui::Slider::new(&mut l.k_e, 0.0..=2.0).text("ke"));
    ui.add(egui::Slider::new(&mut l.k_d, 0.0..=2.0).text("kd"));
    ui.add(egui::Slider::new(&mut l.k_s, 0.0..=2.0).text("ks"));
    ui.separator();
    let v = &options.view;
    ui.label(format!(
        "view {:.0},{:.0}  zoom {:.2}",
        v.azimuth, v.elevation, v.zoom
    ));
    ui.label("drag: rotate, wheel: zoom, F12: screenshot, Ctrl+Q: quit");
    ui.separator();
    Asked {
        slider,
        save: ui.button("Save screenshot").clicked(),
        command: ui.button("Print render command").clicked(),
    }
}

/// A line on stdout; a closed stdout loses it, not the session.
fn print_line(line: &str) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stdout(), "{line}");
}

/// `vicinity-view-NNN.png`, the first such name not taken in the working directory.
fn free_name() -> PathBuf {
    (1..)
        .map(|n| PathBuf::from(format!("vicinity-view-{n:03}.png")))
        .find(|p| !p.exists())
        .expect("some number is free")
}

/// The parts of a `vicinity render` command line the options do not hold.
struct CommandLine {
    input: Option<PathBuf>,
    light: Option<PathBuf>,
    tf: Option<String>,
}

impl CommandLine {
    /// The `vicinity render` command that writes this view's image to `view.png`.
    fn render(&self, o: &RenderOptions) -> String {
        let quote = |s: &str| {
            if s.chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_./,=+".contains(c))
            {
                s.to_string()
            } else {
                format!("'{}'", s.replace('\'', "'\\''"))
            }
        };
        let mut words = vec!["vicinity".to_string(), "render".into()];
        if let Some(p) = &self.input {
            words.push(quote(&p.to_string_lossy()));
        }
        if let Some(p) = &self.light {
            words.extend(["--light".into(), quote(&p.to_string_lossy())]);
        }
        match (&o.mode, &self.tf) {
            (Mode::Iso(v), _) => words.extend(["--iso".into(), format!("{v}")]),
            (Mode::Volume(_), Some(tf)) => words.extend(["--tf".into(), quote(tf)]),
            (Mode::Volume(_), None) => {}
        }
        let shading = match o.shading {
            Shading::Phong => "phong",
            Shading::Vicinity => "vicinity",
            Shading::Modulated => "modulated",
            Shading::Separate => "separate",
        };
        let (v, l) = (&o.view, &o.lighting);
        words.extend([
            "--shading".into(),
            shading.into(),
            format!("--view={},{}", v.azimuth, v.elevation),
            format!("--roll={}", v.roll),
            format!("--zoom={}", v.zoom),
            format!("--size={}x{}", v.width, v.height),
            format!("--light-dir={},{}", l.azimuth, l.elevation),
            format!("--ke={}", l.k_e),
            format!("--kd={}", l.k_d),
            format!("--ks={}", l.k_s),
            format!("--shininess={}", l.shininess),
            format!("--step={}", o.step),
            "-o".into(),
            "view.png".into(),
        ]);
        words.join(" ")
    }
}

/// The volume's sizes, spacing and range, for the panel.
fn info_lines(name: &str, volume: &Volume) -> Vec<String> {
    let [nx, ny, nz] = volume.dims();
    let s = volume.spacing();
    let (lo, hi) = volume.samples().range().unwrap_or((0.0, 0.0));
    vec![
        name.to_string(),
        format!("{nx}×{ny}×{nz} voxels"),
        format!("spacing {:.3}×{:.3}×{:.3}", s[0], s[1], s[2]),
        format!("range {lo} .. {hi}"),
    ]
}

/// The pipeline that copies the image buffer into the window (`shaders/blit.wgsl`).
struct Blit {
    pipeline: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    uniform: wgpu::Buffer,
}

impl Blit {
    fn new(device: &wgpu::Device, format: wgpu::TextureFormat) -> Blit {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("vicinity.blit"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../../../shaders/blit.wgsl").into()),
        });
        let entry = |binding, ty| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("vicinity.blit"),
            entries: &[
                entry(0, wgpu::BufferBindingType::Uniform),
                entry(1, wgpu::BufferBindingType::Storage { read_only: true }),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("vicinity.blit"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("vicinity.blit"),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vertex"),
                buffers: &[],
                compilation_options: Default::default(),
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fragment"),
                targets: &[Some(wgpu::ColorTargetState {
                    format,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
                compilation_options: Default::default(),
            }),
            multiview_mask: None,
            cache: None,
        });
        let uniform = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("vicinity.blit"),
            size: 16,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Blit {
            pipeline,
            layout,
            uniform,
        }
    }

    fn bind(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        pixels: &wgpu::Buffer,
        rect: [u32; 4],
    ) -> wgpu::BindGroup {
        let words: Vec<u8> = rect.iter().flat_map(|w| w.to_le_bytes()).collect();
        queue.write_buffer(&self.uniform, 0, &words);
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("vicinity.blit"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: self.uniform.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: pixels.as_entire_binding(),
                },
            ],
        })
    }

    fn draw(&self, pass: &mut wgpu::RenderPass<'static>, group: &wgpu::BindGroup, rect: [u32; 4]) {
        let [x, y, w, h] = rect.map(|v| v as f32);
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, group, &[]);
        pass.set_viewport(x, y, w, h, 0.0, 1.0);
        pass.draw(0..3, 0..1);
    }
}

/// A texture copied into a mappable buffer, rows padded to wgpu's 256-byte alignment.
struct Readback {
    buffer: wgpu::Buffer,
    width: u32,
    height: u32,
    row: u32,
}

impl Readback {
    fn record(
        device: &wgpu::Device,
        encoder: &mut wgpu::CommandEncoder,
        texture: &wgpu::Texture,
    ) -> Readback {
        let (width, height) = (texture.width(), texture.height());
        let row = (4 * width).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("vicinity.view_readback"),
            size: row as u64 * height as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        encoder.copy_texture_to_buffer(
            texture.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(row),
                    rows_per_image: None,
                },
            },
            texture.size(),
        );
        Readback {
            buffer,
            width,
            height,
            row,
        }
    }

    /// The texture as RGB (BGRA formats swapped).
    fn read(&self, gpu: &Gpu, format: wgpu::TextureFormat) -> Result<image::RgbImage, Failure> {
        let bytes = vicinity::gpu::read_mapped(gpu, &self.buffer)?;
        let bgra = matches!(
            format,
            wgpu::TextureFormat::Bgra8Unorm | wgpu::TextureFormat::Bgra8UnormSrgb
        );
        let mut rgb = Vec::with_capacity(3 * (self.width * self.height) as usize);
        for y in 0..self.height as usize {
            let line = &bytes[y * self.row as usize..][..4 * self.width as usize];
            for p in line.chunks_exact(4) {
                match bgra {
                    true => rgb.extend([p[2], p[1], p[0]]),
                    false => rgb.extend([p[0], p[1], p[2]]),
                }
            }
        }
        Ok(image::RgbImage::from_raw(self.width, self.height, rgb).expect("sized above"))
    }
}

/// What the background computation tells the window.
pub enum Light {
    /// A sweep of the set being computed is done.
    Progress {
        directions: usize,
        done: usize,
        total: usize,
    },
    /// The light volume of one direction set; `last` for the set the options asked for.
    Ready {
        directions: usize,
        values: Vec<f32>,
        seconds: f64,
        last: bool,
    },
    Failed(String),
}

/// The light volume computed on a thread, a coarse direction set first.
struct Background {
    /// The direction counts, coarse to fine: 42, 162, … up to the one asked for.
    levels: Vec<usize>,
    cancel: vicinity::Cancel,
    thread: std::thread::JoinHandle<()>,
}

impl Background {
    fn start(
        volume: Arc<Volume>,
        params: vicinity::Params,
        engine: &'static vicinity::Engine,
        proxy: winit::event_loop::EventLoopProxy<Light>,
    ) -> Background {
        let levels = levels(params.directions);
        let cancel = vicinity::Cancel::new();
        let (steps, stop) = (levels.clone(), cancel.clone());
        let thread = std::thread::spawn(move || {
            for (i, &directions) in steps.iter().enumerate() {
                let params = vicinity::Params {
                    directions,
                    ..params.clone()
                };
                let start = Instant::now();
                let mut last_note = Instant::now();
                let mut progress = |done: usize, total: usize| {
                    if last_note.elapsed().as_millis() >= 100 {
                        last_note = Instant::now();
                        let _ = proxy.send_event(Light::Progress {
                            directions,
                            done,
                            total,
                        });
                    }
                };
                match compute_in_memory(&volume, &params, engine, Some(stop.clone()), &mut progress)
                {
                    Ok((light, _)) => {
                        let ready = Light::Ready {
                            directions,
                            values: light.values,
                            seconds: start.elapsed().as_secs_f64(),
                            last: i + 1 == steps.len(),
                        };
                        if proxy.send_event(ready).is_err() {
                            return;
                        }
                    }
                    Err(vicinity::Error::Cancelled) => return,
                    Err(e) => {
                        let _ = proxy.send_event(Light::Failed(e.to_string()));
                        return;
                    }
                }
            }
        });
        Background {
            levels,
            cancel,
            thread,
        }
    }

    /// Stops the computation before its next sweep and waits for the thread.
    fn stop(self) {
        self.cancel.cancel();
        let _ = self.thread.join();
    }
}

/// The icosphere sizes from 42 up to `directions` (just `directions` when it is 42 or fewer).
fn levels(directions: usize) -> Vec<usize> {
    let mut out: Vec<usize> = [42, 162, 642, 2562]
        .into_iter()
        .filter(|&d| d < directions)
        .collect();
    out.push(directions);
    out
}

#[cfg(test)]
mod tests {
    use super::levels;

    #[test]
    fn light_levels_go_coarse_to_the_set_asked_for() {
        assert_eq!(levels(642), [42, 162, 642]);
        assert_eq!(levels(2562), [42, 162, 642, 2562]);
        assert_eq!(levels(10242), [42, 162, 642, 2562, 10242]);
        assert_eq!(levels(162), [42, 162]);
        assert_eq!(levels(42), [42]);
        assert_eq!(levels(12), [12]);
    }
}
