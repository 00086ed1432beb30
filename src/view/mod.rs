//! `tricast view`: a window with the GPU render and an egui panel. The render runs
//! asynchronously (its fence is polled, never waited on in the event loop) with progressive
//! refinement; loading and preprocessing run on background threads, the fast field is shown
//! first and the smooth one swapped in when ready.
//!
//! Parts: `present` (swapchain, one frame in flight, window capture), `display` (the render as
//! an egui texture, copied on the GPU), `controls` (orbit / fly camera), `refine` (which mode
//! and resolution to draw next), `jobs` (background loading and preprocessing), `panel` (the
//! egui side panel), `watch` (the file followed on disk).

pub mod clip_panel;
pub mod controls;
mod display;
pub mod jobs;
pub mod panel;
mod present;
pub mod refine;
mod surface;
mod watch;

use crate::field::Field;
use crate::field::FieldLabels;
use crate::gpu::{GpuContext, GpuOptions, GpuRenderer, WindowHandles};
use crate::render::{write_png, Camera, RenderSettings, Renderer};
use crate::volume::{LabelSet, Mask, MaskRule, VolumeInfo};
use anyhow::{anyhow, Context, Result};
use controls::{Motion, Navigation, ViewCamera};
use display::DisplayImage;
use glam::DVec3;
use jobs::{Event, Jobs};
use panel::{Controls, FieldChoice, Readout};
use present::{NotReady, Presenter};
use raw_window_handle::{HasDisplayHandle, HasWindowHandle};
use refine::{Quality, Refinement};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
pub use surface::surface_distance;
use surface::voxel_size;
use winit::application::ApplicationHandler;
use winit::event::WindowEvent;
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::window::{Window, WindowId};

/// How the viewer starts.
#[derive(Debug, Clone)]
pub struct ViewOptions {
    pub path: PathBuf,
    pub rule: MaskRule,
    /// Show these labels of a label map, each in its colour (`None`: the mask of `rule`).
    pub labels: Option<LabelSet>,
    pub controls: Controls,
    pub gpu: GpuOptions,
    /// Initial window size in physical pixels.
    pub size: (u32, u32),
    /// Automated run: draw this many frames once the final field is on the GPU, then exit.
    pub frames: Option<u64>,
    /// Save the window's contents (panel included) after the last automated frame.
    pub screenshot: Option<PathBuf>,
    /// Degrees of orbit per automated frame.
    pub orbit_per_frame: f64,
    /// Automated run: resize, shrink to a tiny size, minimize and restore the window while
    /// drawing (the robustness check).
    pub exercise_window: bool,
    /// Read the file again when it changes on disk (`watch`).
    pub watch: bool,
}

/// Open the window and run until it is closed (or the automated frames are done).
pub fn run(opts: ViewOptions) -> Result<()> {
    let event_loop = EventLoop::new().map_err(|e| {
        anyhow!(
            "cannot open a window: {e} (is there a display? DISPLAY={:?}; under CI use Xvfb)",
            std::env::var("DISPLAY").unwrap_or_default()
        )
    })?;
    let mut app = App {
        opts,
        running: None,
        result: Ok(()),
    };
    event_loop
        .run_app(&mut app)
        .map_err(|e| anyhow!("window event loop: {e}"))?;
    // GPU objects go before the window.
    app.running = None;
    app.result
}

struct App {
    opts: ViewOptions,
    running: Option<Running>,
    result: Result<()>,
}

impl ApplicationHandler for App {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.running.is_some() {
            return;
        }
        match Running::new(el, &self.opts) {
            Ok(r) => self.running = Some(r),
            Err(e) => {
                self.result = Err(e);
                el.exit();
            }
        }
    }

    fn window_event(&mut self, el: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let Some(r) = self.running.as_mut() else {
            return;
        };
        match r.window_event(event) {
            Ok(true) => {}
            Ok(false) => {
                r.jobs.cancel();
                el.exit();
            }
            Err(e) => {
                r.jobs.cancel();
                self.result = Err(e);
                el.exit();
            }
        }
    }

    fn about_to_wait(&mut self, el: &ActiveEventLoop) {
        let Some(r) = self.running.as_mut() else {
            return;
        };
        r.follow_file();
        if r.wants_frame() {
            r.window.request_redraw();
            // Poll again soon: a render or a background job may finish without any event.
            el.set_control_flow(ControlFlow::WaitUntil(
                Instant::now() + Duration::from_millis(4),
            ));
        } else if let Some(w) = &r.watch {
            el.set_control_flow(ControlFlow::WaitUntil(w.next_poll()));
        } else {
            el.set_control_flow(ControlFlow::Wait);
        }
    }

    fn exiting(&mut self, _el: &ActiveEventLoop) {
        if let Some(r) = self.running.as_ref() {
            r.jobs.cancel();
        }
        self.running = None;
    }
}

/// A render submitted or finished: what it shows.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FrameKey {
    version: u64,
    quality: Quality,
    size: (u32, u32),
}

/// The open volume.
struct Scene {
    path: Option<PathBuf>,
    info: Option<Box<VolumeInfo>>,
    mask: Option<Arc<Mask>>,
    /// The label map and colours of a labelled view.
    labels: Option<Arc<FieldLabels>>,
    /// The labels shown (None: the mask rule).
    label_set: Option<LabelSet>,
    rule: MaskRule,
    /// The field on the GPU (for the fly speed), its kind and preprocessing time.
    field: Option<(Arc<Field>, crate::field::FieldKind, f64)>,
    /// A better field is still being computed.
    improving: bool,
    /// World bounds of the mask's inside voxels (what the clipping sliders span).
    bounds: Option<(DVec3, DVec3)>,
}

struct Running {
    // Declared in drop order: everything on the device before the context, the window last.
    egui_renderer: egui_ash_renderer::Renderer<egui_ash_renderer::allocator::DefaultAllocator>,
    display: DisplayImage,
    display_texture: egui::TextureId,
    presenter: Presenter,
    renderer: Option<GpuRenderer>,
    ctx: Arc<GpuContext>,
    egui_ctx: egui::Context,
    egui_state: egui_winit::State,
    textures_to_free: Vec<egui::TextureId>,

    jobs: Jobs,
    scene: Scene,
    controls: Controls,
    camera: ViewCamera,
    home: Option<ViewCamera>,
    refinement: Refinement,
    /// Bumped by every change that alters the image.
    version: u64,
    last_change: Instant,
    motion_last: Instant,
    submitted: Option<FrameKey>,
    /// A finished render waiting to be copied into the display image.
    pending_upload: Option<FrameKey>,
    on_screen: Option<FrameKey>,
    pass_ms: Vec<(&'static str, f64)>,
    submit_time: Option<Instant>,
    /// The image area of the last frame, in physical pixels.
    view_px: (u32, u32),
    presents: VecDeque<Instant>,
    /// A redraw was skipped because the GPU was busy: try again soon.
    skipped: bool,
    error: Option<String>,
    last_screenshot: Option<String>,
    device_name: String,
    /// `--watch`: the open file followed on disk.
    watch: Option<watch::FileWatch>,

    // Automation.
    frames_left: Option<u64>,
    frames_total: u64,
    screenshot: Option<PathBuf>,
    orbit_per_frame: f64,
    exercise_window: bool,
    initial_size: (u32, u32),
    /// Resident memory after the first tenth of the automated frames, in bytes.
    rss_early: Option<u64>,

    window: Arc<Window>,
}

fn clear_colour(s: &crate::render::Shading) -> [f32; 4] {
    [
        s.background[0] as f32,
        s.background[1] as f32,
        s.background[2] as f32,
        1.0,
    ]
}

impl Running {
    fn new(el: &ActiveEventLoop, o: &ViewOptions) -> Result<Running> {
        let attrs = Window::default_attributes()
            .with_title("tricast")
            .with_inner_size(winit::dpi::PhysicalSize::new(o.size.0, o.size.1))
            .with_min_inner_size(winit::dpi::PhysicalSize::new(64, 64));
        let window = Arc::new(
            el.create_window(attrs)
                .map_err(|e| anyhow!("creating the window: {e}"))?,
        );
        let handles = WindowHandles {
            display: window
                .display_handle()
                .map_err(|e| anyhow!("window display handle: {e}"))?
                .as_raw(),
            window: window
                .window_handle()
                .map_err(|e| anyhow!("window handle: {e}"))?
                .as_raw(),
        };
        let ctx = Arc::new(GpuContext::for_window(&o.gpu, handles)?);
        let size = window.inner_size();
        let presenter = Presenter::new(ctx.clone(), size.width, size.height)?;
        let mut egui_renderer = egui_ash_renderer::Renderer::with_default_allocator(
            &ctx.instance,
            ctx.physical,
            ctx.device.clone(),
            egui_ash_renderer::RenderMode::RenderPass(presenter.render_pass),
            egui_ash_renderer::Options {
                in_flight_frames: 1,
                srgb_framebuffer: false,
                ..Default::default()
            },
        )
        .map_err(|e| anyhow!("egui renderer: {e}"))?;
        let display = DisplayImage::new(ctx.clone(), size.width, size.height)?;
        let display_texture = egui_renderer.add_user_texture(display.set);
        let egui_ctx = egui::Context::default();
        egui_ctx.set_visuals(egui::Visuals::dark());
        let egui_state = egui_winit::State::new(
            egui_ctx.clone(),
            egui::ViewportId::ROOT,
            &window,
            Some(window.scale_factor() as f32),
            None,
            Some(4096),
        );
        let jobs = Jobs::new();
        jobs.open(
            o.path.clone(),
            o.rule,
            o.labels.clone(),
            o.controls.field_kind(),
        );
        let device_name = format!("{} ({})", ctx.info.name, ctx.info.kind_name());
        eprintln!("device: {device_name}");
        let placeholder = Camera {
            eye: DVec3::new(0.0, -1.0, 0.0),
            target: DVec3::ZERO,
            up: DVec3::Z,
            fov_y_deg: o.controls.fov,
        };
        let now = Instant::now();
        Ok(Running {
            egui_renderer,
            display,
            display_texture,
            presenter,
            renderer: None,
            ctx,
            egui_ctx,
            egui_state,
            textures_to_free: Vec::new(),
            jobs,
            scene: Scene {
                path: Some(o.path.clone()),
                info: None,
                mask: None,
                labels: None,
                label_set: o.labels.clone(),
                rule: o.rule,
                field: None,
                improving: true,
                bounds: None,
            },
            controls: o.controls.clone(),
            camera: ViewCamera::from_camera(&placeholder),
            home: None,
            refinement: Refinement::default(),
            version: 0,
            last_change: now,
            motion_last: now,
            submitted: None,
            pending_upload: None,
            on_screen: None,
            pass_ms: Vec::new(),
            submit_time: None,
            view_px: (size.width.max(1), size.height.max(1)),
            presents: VecDeque::new(),
            skipped: false,
            error: None,
            last_screenshot: None,
            device_name,
            watch: o.watch.then(|| watch::FileWatch::new(&o.path)),
            frames_left: o.frames,
            frames_total: o.frames.unwrap_or(0),
            screenshot: o.screenshot.clone(),
            orbit_per_frame: o.orbit_per_frame,
            exercise_window: o.exercise_window,
            initial_size: o.size,
            rss_early: None,
            window,
        })
    }

    fn automated(&self) -> bool {
        self.frames_left.is_some()
    }

    /// Is there anything to draw or to wait for?
    fn wants_frame(&self) -> bool {
        let moving = self.last_change.elapsed().as_secs_f64() < 0.5;
        self.automated()
            || self.skipped
            || moving
            || self.jobs.busy()
            || self.renderer.as_ref().is_some_and(|r| r.in_flight())
            || self.pending_upload.is_some()
            || self.needs_render()
    }

    fn changed(&mut self) {
        self.version += 1;
        self.last_change = Instant::now();
    }

    /// The frame the view should show now.
    fn desired(&self) -> Option<FrameKey> {
        self.renderer.as_ref()?;
        let idle = self.last_change.elapsed().as_secs_f64();
        let pixels = (self.view_px.0 * self.view_px.1) as usize;
        let mut quality = if self.controls.progressive {
            self.refinement.next(idle, pixels)
        } else {
            Quality {
                mode: self.controls.resting_mode,
                scale: 1.0,
            }
        };
        if self.automated() && self.frames_left == Some(1) {
            // The last automated frame (the screenshot) is a resting one.
            quality = Quality {
                mode: self.controls.resting_mode,
                scale: 1.0,
            };
        }
        let w = ((self.view_px.0 as f64 * quality.scale).round() as u32).max(1);
        let h = ((self.view_px.1 as f64 * quality.scale).round() as u32).max(1);
        Some(FrameKey {
            version: self.version,
            quality,
            size: (w, h),
        })
    }

    fn needs_render(&self) -> bool {
        match self.desired() {
            Some(d) => self.submitted != Some(d),
            None => false,
        }
    }

    fn settings(&self, key: &FrameKey) -> RenderSettings {
        let c = &self.controls;
        let mut s = RenderSettings::new(
            key.size.0 as usize,
            key.size.1 as usize,
            self.camera.camera(),
        );
        s.filter = c.filter;
        s.mode = key.quality.mode;
        s.normals = c.normals;
        s.shading = c.shading;
        s.clip = clip_panel::planes(&c.clip);
        s.shading.light_dir = if c.headlight {
            None
        } else {
            let fwd = self.camera.forward();
            let right = self.camera.right();
            let up = right.cross(fwd);
            let (az, el) = (c.light_azimuth.to_radians(), c.light_elevation.to_radians());
            Some(right * (el.cos() * az.sin()) + up * el.sin() - fwd * (el.cos() * az.cos()))
        };
        s
    }

    /// Submit the wanted render if it is not the last one submitted, no render is in flight
    /// and none waits to be shown; only one whose size differs from the last (`resized`), or
    /// only one of the same size (its frame buffers are reused while a copy may read them).
    fn submit_wanted(&mut self, resized: bool) -> Result<()> {
        let Some(d) = self.desired() else {
            return Ok(());
        };
        let idle = self.renderer.as_ref().is_some_and(|r| !r.in_flight());
        let same_size = self.submitted.map(|s| s.size) == Some(d.size);
        if idle
            && self.pending_upload.is_none()
            && self.submitted != Some(d)
            && same_size != resized
        {
            self.submit(d)?;
        }
        Ok(())
    }

    fn submit(&mut self, key: FrameKey) -> Result<()> {
        let settings = self.settings(&key);
        if let Some(r) = self.renderer.as_mut() {
            r.submit(&settings)?;
            self.submitted = Some(key);
            self.submit_time = Some(Instant::now());
        }
        Ok(())
    }

    /// Collect a finished render, if one is done (`wait`: block for it).
    fn collect(&mut self, wait: bool) -> Result<()> {
        let Some(r) = self.renderer.as_mut() else {
            return Ok(());
        };
        if !r.in_flight() || (!wait && !r.is_done()?) {
            return Ok(());
        }
        let report = r.finish()?;
        let key = self.submitted.context("a render without a key")?;
        let gpu_ms: f64 = report.pass_ms.iter().map(|(_, ms)| ms).sum();
        let ms = if report.pass_ms.is_empty() {
            self.submit_time
                .map(|t| t.elapsed().as_secs_f64() * 1e3)
                .unwrap_or(0.0)
        } else {
            gpu_ms
        };
        self.refinement
            .measured(key.quality, (key.size.0 * key.size.1) as usize, ms);
        self.pass_ms = report.pass_ms;
        self.pending_upload = Some(key);
        Ok(())
    }

    fn apply_job_events(&mut self) -> Result<()> {
        for e in self.jobs.poll() {
            match e {
                Event::Opened {
                    path,
                    info,
                    mask,
                    labels,
                    reloaded,
                } => {
                    if let Some(w) = self.watch.as_mut().filter(|w| w.path() != path) {
                        // Another file was opened: follow that one.
                        *w = watch::FileWatch::new(&path);
                    }
                    // The selection (rule, label set) stays: it is what was asked for.
                    let sc = &mut self.scene;
                    sc.path = Some(path);
                    sc.info = Some(info);
                    sc.mask = Some(mask);
                    sc.labels = labels;
                    sc.improving = true;
                    if !reloaded {
                        // A file changed on disk keeps the field on screen until the new
                        // one arrives, and the camera.
                        sc.field = None;
                        self.home = None;
                    }
                    self.error = None;
                }
                Event::Field {
                    kind,
                    prepared,
                    last,
                } => {
                    let labels = self.scene.labels.as_deref();
                    match self.renderer.as_mut() {
                        Some(r) => r.replace_field(&prepared.field, &prepared.layout, labels)?,
                        None => {
                            self.renderer = Some(GpuRenderer::with_layout_and_labels(
                                self.ctx.clone(),
                                &prepared.field,
                                &prepared.layout,
                                labels,
                            )?)
                        }
                    }
                    // The replaced field's frame buffers are gone: nothing in flight remains.
                    self.submitted = None;
                    self.pending_upload = None;
                    if self.home.is_none() {
                        self.home_camera(&prepared.field);
                    }
                    self.scene.bounds = prepared.field.inside_bounds_world();
                    self.scene.field = Some((prepared.field, kind, prepared.seconds));
                    self.scene.improving = !last;
                    self.refinement.reset();
                    self.changed();
                }
                Event::Failed(msg) => {
                    if self.automated() {
                        // Nothing will ever be drawn: fail instead of waiting.
                        return Err(anyhow!(msg));
                    }
                    eprintln!("tricast: error: {msg}");
                    self.error = Some(msg);
                    self.scene.improving = false;
                }
            }
        }
        Ok(())
    }

    fn home_camera(&mut self, field: &Field) {
        let Some((lo, hi)) = field.inside_bounds_world() else {
            return;
        };
        let aspect = self.view_px.0 as f64 / self.view_px.1.max(1) as f64;
        let up = self.controls.up;
        let cam = Camera::framing_from(
            lo,
            hi,
            aspect,
            up.home_view(),
            up.vector(),
            self.controls.fov,
        );
        let mut v = ViewCamera::from_camera(&cam);
        v.navigation = self.controls.navigation;
        self.home = Some(v);
        self.camera = v;
    }

    fn preset(&mut self, i: usize) {
        let Some((field, _, _)) = self.scene.field.as_ref() else {
            return;
        };
        let Some((lo, hi)) = field.inside_bounds_world() else {
            return;
        };
        let dir = DVec3::from_array(panel::PRESETS[i].1);
        let mut up = self.controls.up.vector();
        if dir.cross(up).length() < 1e-6 {
            up = if up.z.abs() > 0.5 { DVec3::Y } else { DVec3::Z };
        }
        let aspect = self.view_px.0 as f64 / self.view_px.1.max(1) as f64;
        let cam = Camera::framing_from(lo, hi, aspect, dir, up, self.controls.fov);
        let mut v = ViewCamera::from_camera(&cam);
        v.navigation = self.controls.navigation;
        self.camera = v;
        self.changed();
    }

    fn refield(&mut self) {
        if let Some(mask) = self.scene.mask.clone() {
            let kind = self.controls.field_kind();
            // The smooth field takes seconds: show the fast one meanwhile unless it is on screen.
            let preview = matches!(self.controls.field, FieldChoice::Smooth)
                && !matches!(
                    self.scene.field.as_ref().map(|f| f.1),
                    Some(crate::field::FieldKind::Gray { .. })
                );
            self.scene.improving = true;
            self.jobs.field(mask, kind, preview);
        }
    }

    /// `--watch`: read the open file again when it changed on disk (not while a job runs: a
    /// change during one is seen at the next poll after it).
    fn follow_file(&mut self) {
        if self.jobs.busy() {
            return;
        }
        let Some(w) = self.watch.as_mut() else {
            return;
        };
        if !w.changed(Instant::now()) {
            return;
        }
        let path = w.path().to_path_buf();
        eprintln!(
            "tricast: {} changed on disk: reading it again",
            path.display()
        );
        let shown = match (&self.scene.mask, &self.scene.field, self.scene.improving) {
            (Some(mask), Some((field, _, _)), false) => Some((mask.clone(), field.clone())),
            _ => None,
        };
        self.scene.improving = true;
        self.jobs.reload(
            path,
            self.scene.rule,
            self.scene.label_set.clone(),
            self.controls.field_kind(),
            shown,
        );
    }

    /// Open a file: a label map (more than one nonzero value) shows all its labels.
    fn open(&mut self, path: PathBuf) {
        self.error = None;
        self.scene.improving = true;
        self.scene.rule = MaskRule::NonZero;
        self.scene.label_set = None;
        self.jobs
            .open(path, MaskRule::NonZero, None, self.controls.field_kind());
    }

    /// Show another selection of labels of the open file (re-reads it in the background).
    fn show_labels(&mut self, set: Option<LabelSet>) {
        let Some(path) = self.scene.path.clone() else {
            return;
        };
        self.error = None;
        self.scene.improving = true;
        self.scene.label_set = set.clone();
        self.jobs
            .open(path, self.scene.rule, set, self.controls.field_kind());
    }

    /// Save a full-quality render of the current view at the panel's screenshot size, under a
    /// new name in the working directory (never replacing a file).
    fn save_screenshot(&mut self) -> Result<()> {
        let (w, h) = self.controls.screenshot_size;
        let key = FrameKey {
            version: self.version,
            quality: Quality {
                mode: self.controls.resting_mode,
                scale: 1.0,
            },
            size: (w, h),
        };
        let mut settings = self.settings(&key);
        // The panel's size may have another aspect than the view: keep the vertical field of
        // view, as the renders do.
        settings.width = w as usize;
        settings.height = h as usize;
        let path = free_name("tricast-view", "png");
        let Some(r) = self.renderer.as_mut() else {
            return Ok(());
        };
        let frame = r.render(&settings)?;
        // The frame buffers were resized for the screenshot: the next view frame re-renders.
        self.submitted = None;
        self.pending_upload = None;
        write_png(&path, frame.width, frame.height, &frame.rgba)?;
        self.last_screenshot = Some(format!("saved {}", path.display()));
        eprintln!("wrote {}", path.display());
        Ok(())
    }

    /// Keyboard and timing: fly motion, shortcuts.
    fn keys(&mut self, ctx: &egui::Context) -> panel::Requests {
        let mut q = panel::Requests::default();
        if ctx.egui_wants_keyboard_input() {
            return q;
        }
        use egui::Key;
        let (m, pressed) = ctx.input(|i| {
            let axis = |a: Key, b: Key| (i.key_down(a) as i32 - i.key_down(b) as i32) as f64;
            let m = Motion {
                right: axis(Key::D, Key::A),
                up: axis(Key::E, Key::Q),
                forward: axis(Key::W, Key::S),
                fast: i.modifiers.shift,
            };
            let pressed: Vec<Key> = [
                Key::F,
                Key::R,
                Key::P,
                Key::Num1,
                Key::Num2,
                Key::Num3,
                Key::Num4,
                Key::Num5,
                Key::Num6,
            ]
            .into_iter()
            .filter(|k| i.key_pressed(*k))
            .collect();
            (m, pressed)
        });
        for k in pressed {
            match k {
                Key::F => {
                    self.controls.navigation = match self.controls.navigation {
                        Navigation::Orbit => Navigation::Fly,
                        Navigation::Fly => Navigation::Orbit,
                    }
                }
                Key::R => q.reset_camera = true,
                Key::P => q.screenshot = true,
                Key::Num1 => q.preset = Some(0),
                Key::Num2 => q.preset = Some(1),
                Key::Num3 => q.preset = Some(2),
                Key::Num4 => q.preset = Some(3),
                Key::Num5 => q.preset = Some(4),
                Key::Num6 => q.preset = Some(5),
                _ => {}
            }
        }
        let dt = self.motion_last.elapsed().as_secs_f64().min(0.1);
        self.motion_last = Instant::now();
        if !m.is_idle() {
            if let Some((field, _, _)) = self.scene.field.as_ref() {
                let d = surface_distance(field, self.camera.eye);
                self.camera.navigation = Navigation::Fly;
                self.controls.navigation = Navigation::Fly;
                self.camera.fly(&m, dt, d, 0.5 * voxel_size(field));
                self.changed();
            }
        }
        q
    }

    /// One pass of egui: the panel on the left, the render in the rest, camera input on it.
    fn run_ui(&mut self) -> (egui::FullOutput, panel::Requests) {
        let raw = self.egui_state.take_egui_input(&self.window);
        let ctx = self.egui_ctx.clone();
        let status = self.jobs.status();
        let working = status.stage.clone().map(|stage| {
            let secs = status
                .since
                .map(|t| t.elapsed().as_secs_f64())
                .unwrap_or(0.0);
            (stage, secs, status.fraction())
        });
        let file = self.scene.path.as_ref().map(|p| p.display().to_string());
        let fps = if self.presents.len() > 1 {
            let span = self
                .presents
                .back()
                .zip(self.presents.front())
                .map(|(b, f)| b.duration_since(*f).as_secs_f64())
                .unwrap_or(0.0);
            if span > 0.0 {
                (self.presents.len() - 1) as f64 / span
            } else {
                0.0
            }
        } else {
            0.0
        };
        let field_on_gpu = self.scene.field.as_ref().map(|(_, k, s)| {
            (
                *k,
                *s,
                self.renderer.as_ref().map(|r| r.field_bytes).unwrap_or(0),
            )
        });
        let on_screen = self.on_screen.map(|k| (k.quality, k.size));
        let view_size = self.view_px;
        let mut requests = panel::Requests::default();
        let mut controls = self.controls.clone();
        let improving = self.scene.improving;
        let texture = self.display_texture;
        let uv = self.display.uv();
        let has_image = self.on_screen.is_some();
        let mut view_rect = egui::Rect::NOTHING;
        let mut drag = (egui::Vec2::ZERO, egui::Vec2::ZERO, 0.0f32);
        let output = ctx.run_ui(raw, |ui| {
            // The panel reads the state in place (only `controls` is edited, as a copy).
            let readout = Readout {
                file: file.as_deref(),
                info: self.scene.info.as_deref(),
                device: &self.device_name,
                field_on_gpu,
                working: working.clone(),
                error: self.error.as_deref(),
                on_screen,
                pass_ms: &self.pass_ms,
                fps,
                last_screenshot: self.last_screenshot.as_deref(),
                view_size,
                shown_labels: self.scene.label_set.as_ref(),
                labels: self.scene.labels.as_deref(),
                bounds: self.scene.bounds,
                forward: self.camera.forward(),
            };
            egui::Panel::left("panel")
                .default_size(300.0)
                .show(ui, |ui| {
                    requests = panel::panel(ui, &mut controls, &readout);
                });
            egui::CentralPanel::no_frame().show(ui, |ui| {
                let rect = ui.max_rect();
                view_rect = rect;
                let response = ui.allocate_rect(rect, egui::Sense::click_and_drag());
                if has_image {
                    egui::Image::from_texture(egui::load::SizedTexture::new(texture, rect.size()))
                        .uv(uv)
                        .paint_at(ui, rect);
                } else {
                    ui.painter().text(
                        rect.center(),
                        egui::Align2::CENTER_CENTER,
                        "preparing the volume …",
                        egui::FontId::proportional(18.0),
                        egui::Color32::GRAY,
                    );
                }
                if improving && has_image {
                    ui.painter().text(
                        rect.left_top() + egui::vec2(10.0, 10.0),
                        egui::Align2::LEFT_TOP,
                        "smooth field on its way …",
                        egui::FontId::proportional(14.0),
                        egui::Color32::LIGHT_GRAY,
                    );
                }
                if response.dragged_by(egui::PointerButton::Primary) {
                    drag.0 += response.drag_delta();
                }
                if response.dragged_by(egui::PointerButton::Secondary)
                    || response.dragged_by(egui::PointerButton::Middle)
                {
                    drag.1 += response.drag_delta();
                }
                if response.hovered() {
                    drag.2 += ui.input(|i| i.smooth_scroll_delta.y);
                }
            });
        });
        // The panel's edits, then the keyboard (which may toggle the navigation or fly).
        self.controls = controls;
        let keys = self.keys(&ctx);
        requests.reset_camera |= keys.reset_camera;
        requests.screenshot |= keys.screenshot;
        requests.preset = requests.preset.or(keys.preset);
        self.camera.navigation = self.controls.navigation;
        self.camera.fov_y_deg = self.controls.fov;
        let ppp = ctx.pixels_per_point();
        if view_rect.is_positive() {
            self.view_px = (
                ((view_rect.width() * ppp).round() as u32).max(1),
                ((view_rect.height() * ppp).round() as u32).max(1),
            );
        }
        let surface = self
            .scene
            .field
            .as_ref()
            .map(|(f, _, _)| surface_distance(f, self.camera.eye))
            .unwrap_or(1.0);
        if drag.0 != egui::Vec2::ZERO {
            self.camera.drag(drag.0.x as f64, drag.0.y as f64);
            self.changed();
        }
        if drag.1 != egui::Vec2::ZERO {
            self.camera
                .pan(drag.1.x as f64, drag.1.y as f64, view_rect.height() as f64);
            self.changed();
        }
        if drag.2 != 0.0 {
            self.camera.zoom(drag.2 as f64 / 50.0, surface);
            self.changed();
        }
        (output, requests)
    }

    fn handle_requests(&mut self, q: panel::Requests) -> Result<()> {
        if q.changed {
            self.changed();
        }
        if q.refield {
            self.refield();
        }
        if q.reset_camera {
            // Re-framed, as the up axis or the field of view may have changed.
            if let Some(field) = self.scene.field.as_ref().map(|f| f.0.clone()) {
                self.home_camera(&field);
                self.changed();
            }
        }
        if let Some(i) = q.preset {
            self.preset(i);
        }
        if let Some(p) = q.open {
            self.open(PathBuf::from(p));
        }
        if let Some(set) = q.labels {
            self.show_labels(set);
        }
        if q.screenshot {
            if let Err(e) = self.save_screenshot() {
                self.last_screenshot = Some(format!("screenshot failed: {e}"));
            }
        }
        Ok(())
    }

    fn window_event(&mut self, event: WindowEvent) -> Result<bool> {
        let response = self.egui_state.on_window_event(&self.window, &event);
        if response.repaint {
            self.window.request_redraw();
        }
        match event {
            WindowEvent::CloseRequested => return Ok(false),
            WindowEvent::Resized(_) | WindowEvent::ScaleFactorChanged { .. } => {
                self.presenter.invalidate();
                self.changed();
            }
            WindowEvent::DroppedFile(path) => self.open(path),
            WindowEvent::RedrawRequested => return self.redraw(),
            _ => {}
        }
        Ok(true)
    }

    /// Draw one window frame if the GPU is ready for one; never blocks on a render.
    fn redraw(&mut self) -> Result<bool> {
        self.apply_job_events()?;
        let size = self.window.inner_size();
        if size.width == 0 || size.height == 0 {
            return Ok(true);
        }
        let target = match self.presenter.begin((size.width, size.height))? {
            Ok(t) => t,
            Err(NotReady::Busy) | Err(NotReady::NoSurface) => {
                self.skipped = true;
                return Ok(true);
            }
        };
        self.skipped = false;
        // The previous window frame is done: its textures may go, and nothing samples the
        // display image now.
        for id in self.textures_to_free.drain(..) {
            self.egui_renderer
                .free_texture(id)
                .map_err(|e| anyhow!("egui texture: {e}"))?;
        }
        if self.view_px.0 > self.display.width || self.view_px.1 > self.display.height {
            let new = DisplayImage::new(
                self.ctx.clone(),
                self.view_px.0.max(self.display.width),
                self.view_px.1.max(self.display.height),
            )?;
            self.egui_renderer.remove_user_texture(self.display_texture);
            self.display = new;
            self.display_texture = self.egui_renderer.add_user_texture(self.display.set);
            self.on_screen = None;
            self.submitted = None;
            self.pending_upload = None;
            if let Some(r) = self.renderer.as_mut() {
                if r.in_flight() {
                    r.finish()?;
                }
            }
        }
        let automated = self.automated() && !self.scene.improving && self.renderer.is_some();
        if automated {
            // Automated frames are deterministic: each shows a render made for it.
            self.camera.orbit_by(self.orbit_per_frame);
            self.changed();
            self.collect(true)?;
            if let Some(key) = self.desired() {
                self.submit(key)?;
                self.collect(true)?;
            }
        } else {
            self.collect(false)?;
            // A new size reallocates the frame buffers: do that now, while nothing reads them.
            self.submit_wanted(true)?;
        }

        // Copy a finished render into the display image first: the panel drawn below shows
        // its part of the texture.
        let cb = target.command_buffer;
        self.display
            .prepare(cb, clear_colour(&self.controls.shading));
        if let Some(key) = self.pending_upload.take() {
            if let Some((buf, w, h)) = self.renderer.as_ref().and_then(|r| r.rgba_buffer()) {
                if (w as u32, h as u32) == key.size {
                    self.display.upload(cb, buf, w as u32, h as u32);
                    self.on_screen = Some(key);
                }
            }
        }

        let (output, requests) = self.run_ui();
        self.egui_state
            .handle_platform_output(&self.window, output.platform_output);
        for (id, deltas) in &output.textures_delta.set {
            for delta in deltas {
                self.egui_renderer
                    .set_texture(self.ctx.queue, self.presenter_pool(), *id, delta)
                    .map_err(|e| anyhow!("egui texture: {e}"))?;
            }
        }
        self.textures_to_free
            .extend(output.textures_delta.free.iter().copied());
        let primitives = self
            .egui_ctx
            .tessellate(output.shapes, output.pixels_per_point);

        let cb = target.command_buffer;
        let clear = clear_colour(&self.controls.shading);
        self.presenter.begin_render_pass(&target, clear)?;
        self.egui_renderer
            .cmd_draw(cb, target.extent, output.pixels_per_point, &primitives)
            .map_err(|e| anyhow!("egui draw: {e}"))?;
        let last_automated = automated && self.frames_left == Some(1);
        let capture = last_automated && self.screenshot.is_some();
        let extent = target.extent;
        self.presenter.end(target, capture)?;
        self.presents.push_back(Instant::now());
        while self.presents.len() > 30 {
            self.presents.pop_front();
        }
        self.ctx.check_validation()?;

        self.handle_requests(requests)?;
        // Queue the next render behind this window frame (same size: no reallocation).
        if !automated {
            self.submit_wanted(false)?;
        }
        if automated {
            let left = self.frames_left.map(|n| n.saturating_sub(1)).unwrap_or(0);
            self.frames_left = Some(left);
            let done = self.frames_total - left;
            if done == (self.frames_total / 10).max(1) {
                self.rss_early = resident_bytes();
            }
            if self.exercise_window && left > 1 {
                self.exercise(done);
            }
            if left == 0 {
                if let (Some(early), Some(now)) = (self.rss_early, resident_bytes()) {
                    eprintln!(
                        "memory: {:.1} MiB resident after {} frames, {:.1} MiB after {}",
                        early as f64 / 1048576.0,
                        (self.frames_total / 10).max(1),
                        now as f64 / 1048576.0,
                        self.frames_total
                    );
                }
                if let Some(path) = self.screenshot.clone() {
                    let rgba = self.presenter.take_capture(extent)?;
                    save_rgba(&path, extent.width, extent.height, &rgba)?;
                    eprintln!("wrote {}", path.display());
                }
                if let Some(k) = self.on_screen {
                    let passes: Vec<String> = self
                        .pass_ms
                        .iter()
                        .map(|(n, m)| format!("{n} {m:.2} ms"))
                        .collect();
                    eprintln!(
                        "last frame: {} at {}x{}, GPU {:.1} ms [{}]",
                        k.quality.mode.name(),
                        k.size.0,
                        k.size.1,
                        self.pass_ms.iter().map(|(_, m)| m).sum::<f64>(),
                        passes.join(", ")
                    );
                }
                self.presenter.wait()?;
                self.ctx.check_validation()?;
                return Ok(false);
            }
        }
        Ok(true)
    }

    fn presenter_pool(&self) -> ash::vk::CommandPool {
        self.presenter.command_pool()
    }

    /// One step of the window exercise: sizes from tiny to large, minimize and restore.
    fn exercise(&mut self, frame: u64) {
        let (w, h) = self.initial_size;
        let size = |w: u32, h: u32| winit::dpi::PhysicalSize::new(w, h);
        match frame % 8 {
            1 => drop(self.window.request_inner_size(size(64, 64))),
            2 => drop(self.window.request_inner_size(size(420, 90))),
            3 => drop(self.window.request_inner_size(size(w + 200, h + 120))),
            4 => self.window.set_minimized(true),
            5 => self.window.set_minimized(false),
            6 => drop(self.window.request_inner_size(size(333, 777))),
            _ => drop(self.window.request_inner_size(size(w, h))),
        }
    }
}

/// This process's resident memory (Linux), in bytes.
fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

fn save_rgba(path: &Path, w: u32, h: u32, rgba: &[u8]) -> Result<()> {
    let px: &[[u8; 4]] = bytemuck::cast_slice(rgba);
    write_png(path, w as usize, h as usize, px)
}

/// `stem-N.ext` for the first N that names no existing file.
fn free_name(stem: &str, ext: &str) -> PathBuf {
    (1..)
        .map(|n| PathBuf::from(format!("{stem}-{n}.{ext}")))
        .find(|p| !p.exists())
        .unwrap_or_else(|| PathBuf::from(format!("{stem}.{ext}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_names_do_not_replace_files() {
        let dir = std::env::temp_dir().join(format!("tricast-free-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let stem = dir.join("shot");
        let stem = stem.to_str().unwrap();
        let a = free_name(stem, "png");
        std::fs::write(&a, b"x").unwrap();
        let b = free_name(stem, "png");
        assert_ne!(a, b);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
