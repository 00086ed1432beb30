//! `tricast view`: a window with the GPU render and an egui panel. The render runs
//! asynchronously (its fence is polled, never waited on in the event loop) with progressive
//! refinement; loading and preprocessing run on background threads, the fast field is shown
//! first and the smooth one swapped in when ready.
//!
//! Parts: `present` (swapchain, one frame in flight, window capture), `display` (the render as
//! an egui texture, copied on the GPU), `controls` (orbit / fly camera), `refine` (which mode
//! and resolution to draw next), `jobs` (background loading and preprocessing), `panel` (the
//! egui side panel), `watch` (the file followed on disk). The `Running` state is declared here
//! and its methods are split by concern: `setup` (the start), `schedule` (which frame when),
//! `scene_jobs` (the volume, its fields and the jobs' results), `ui` (shortcuts and panel
//! requests; the shortcuts' one table is `keys`), `redraw` (window events and a frame),
//! `screenshot`, `mesh_export` (the panel's "save mesh"), `automation` (`--frames`).

mod automation;
pub mod clip_panel;
pub mod controls;
mod display;
pub mod jobs;
pub mod keys;
pub mod label_panel;
pub mod layers;
pub mod mesh_export;
pub mod panel;
mod present;
mod redraw;
pub mod refine;
mod scene_jobs;
mod schedule;
mod screenshot;
mod setup;
mod surface;
mod ui;
mod watch;

use crate::field::Field;
use crate::field::FieldLabels;
use crate::gpu::{GpuContext, GpuOptions, GpuRenderer, WindowHandles};
use crate::render::{write_png, Camera, Frame, RenderSettings, Renderer};
use crate::scene::LabelOpacity;
use crate::volume::{LabelSet, Mask, MaskRule, VolumeInfo};
use anyhow::{anyhow, Result};
use controls::{Navigation, ViewCamera};
use display::DisplayImage;
use glam::DVec3;
use jobs::{Event, Jobs};
use panel::{Controls, FieldChoice, Readout};
use present::{NotReady, Presenter};
use raw_window_handle::{HasDisplayHandle, HasWindowHandle};
use refine::{Quality, Refinement};
use schedule::LatestRender;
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
    /// Opacity per label (with `labels`): the translucent ones composited over the opaque.
    pub opacity: LabelOpacity,
    /// The labels' colours (`--colors`; those it lacks get the default palette).
    pub colours: Option<crate::volume::ColourTable>,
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
        if r.drawing() {
            r.window.request_redraw();
            // Poll again soon: a render may finish without any event.
            el.set_control_flow(ControlFlow::WaitUntil(
                Instant::now() + Duration::from_millis(4),
            ));
        } else if r.waiting() {
            // A render or a composite under way: redraw once it is done, and for the panel's
            // progress ten times a second.
            let now = Instant::now();
            let last = r.presents.back().copied().unwrap_or(r.last_change);
            if r.render_ready() || now >= last + schedule::JOB_REDRAW {
                r.window.request_redraw();
            }
            el.set_control_flow(ControlFlow::WaitUntil(now + Duration::from_millis(4)));
        } else if let Some(at) = r.job_redraw_at() {
            // A background job: its results and progress are picked up at the next redraw.
            let now = Instant::now();
            let next = if now >= at {
                r.window.request_redraw();
                now + schedule::JOB_REDRAW
            } else {
                at
            };
            el.set_control_flow(ControlFlow::WaitUntil(next));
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
    /// Their colours (`--colors`), for every selection of this file.
    colour_table: Option<crate::volume::ColourTable>,
    rule: MaskRule,
    /// The field on the GPU (for the fly speed), its kind and preprocessing time.
    field: Option<(Arc<Field>, crate::field::FieldKind, f64)>,
    /// A better field is still being computed.
    improving: bool,
    /// World bounds of the shown surface (what the clipping sliders and the home camera span).
    bounds: Option<(DVec3, DVec3)>,
    /// The opacity the shown labels' fields were made for (or are being made for): which
    /// labels are opaque, translucent or hidden. The panel's `label_opacity` may differ in the
    /// translucent labels' values, which need no new field.
    styled: LabelOpacity,
    /// Seconds the last styling took (the opaque union and the translucent layers).
    styled_seconds: Option<f64>,
}

struct Running {
    // Declared in drop order: everything on the device before the context, the window last.
    gui: GpuUi,
    /// The opaque surface's renderer (`None` when every visible label is translucent).
    renderer: Option<GpuRenderer>,
    /// The translucent labels, composited over the renderer's frames.
    layers: Option<layers::ViewLayers>,
    ctx: Arc<GpuContext>,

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
    latest: LatestRender,
    /// What the display image shows (the latest render's key once it is copied there).
    on_screen: Option<FrameKey>,
    pass_ms: Vec<(&'static str, f64)>,
    /// The last finished render's counters (the brick pool's tiles and bricks streamed).
    frame_stats: crate::render::RenderStats,
    /// The image area of the last frame, in physical pixels.
    view_px: (u32, u32),
    presents: VecDeque<Instant>,
    /// A redraw was skipped because the GPU was busy: try again soon.
    skipped: bool,
    error: Option<String>,
    last_screenshot: Option<String>,
    /// The mesh being saved, and the last save's outcome.
    mesh_job: Option<mesh_export::MeshJob>,
    last_mesh: Option<String>,
    device_name: String,
    /// `--watch`: the open file followed on disk.
    watch: Option<watch::FileWatch>,

    /// `--frames`: the automated run.
    automation: Option<automation::Automation>,

    window: Arc<Window>,
}

/// The window's side of the GPU: the swapchain, the display image the renders are copied
/// into, and egui's renderer, context and input state.
struct GpuUi {
    egui_renderer: egui_ash_renderer::Renderer<egui_ash_renderer::allocator::DefaultAllocator>,
    display: DisplayImage,
    display_texture: egui::TextureId,
    presenter: Presenter,
    egui_ctx: egui::Context,
    egui_state: egui_winit::State,
    /// egui textures to free once the window frame that used them is done.
    textures_to_free: Vec<egui::TextureId>,
}

/// A frame's pass times summed: (on the GPU, on the CPU); the CPU's passes are named
/// "… (cpu)".
fn split_pass_ms(pass_ms: &[(&'static str, f64)]) -> (f64, f64) {
    pass_ms.iter().fold((0.0, 0.0), |(gpu, cpu), (name, ms)| {
        if name.ends_with("(cpu)") {
            (gpu, cpu + ms)
        } else {
            (gpu + ms, cpu)
        }
    })
}

fn clear_colour(s: &crate::render::Shading) -> [f32; 4] {
    [
        s.background[0] as f32,
        s.background[1] as f32,
        s.background[2] as f32,
        1.0,
    ]
}
