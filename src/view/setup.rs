//! The viewer's start: the window, the device and the swapchain, egui, the first request
//! to the jobs.

use super::*;

impl Running {
    pub(super) fn new(el: &ActiveEventLoop, o: &ViewOptions) -> Result<Running> {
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
        jobs.open_selection(
            o.path.clone(),
            jobs::ViewSelection {
                rule: o.rule,
                labels: o.labels.clone(),
                colours: o.colours.clone(),
                opacity: o.opacity.clone(),
            },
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
            gui: GpuUi {
                egui_renderer,
                display,
                display_texture,
                presenter,
                egui_ctx,
                egui_state,
                textures_to_free: Vec::new(),
            },
            renderer: None,
            layers: None,
            ctx,
            jobs,
            scene: Scene {
                path: Some(o.path.clone()),
                info: None,
                mask: None,
                labels: None,
                label_set: o.labels.clone(),
                colour_table: o.colours.clone(),
                rule: o.rule,
                field: None,
                improving: true,
                bounds: None,
                styled: o.opacity.clone(),
                styled_seconds: None,
            },
            controls: Controls {
                label_opacity: o.opacity.clone(),
                ..o.controls.clone()
            },
            camera: ViewCamera::from_camera(&placeholder),
            home: None,
            refinement: Refinement::default(),
            version: 0,
            last_change: now,
            motion_last: now,
            latest: LatestRender::None,
            on_screen: None,
            pass_ms: Vec::new(),
            frame_stats: Default::default(),
            view_px: (size.width.max(1), size.height.max(1)),
            presents: VecDeque::new(),
            skipped: false,
            error: None,
            last_screenshot: None,
            mesh_job: None,
            last_mesh: None,
            device_name,
            watch: o.watch.then(|| watch::FileWatch::new(&o.path)),
            automation: automation::Automation::new(o),
            window,
        })
    }
}
