//! Window events and one redraw: the render copied into the display image, egui drawn over
//! it, the swapchain presented.

use super::*;

impl Running {
    pub(super) fn window_event(&mut self, event: WindowEvent) -> Result<bool> {
        let response = self.gui.egui_state.on_window_event(&self.window, &event);
        // egui asks for a repaint after every redraw too: followed, the window would be drawn
        // again and again while nothing changes. What egui needs after a redraw comes with
        // its output (`repaint_delay`, below).
        if response.repaint && !matches!(event, WindowEvent::RedrawRequested) {
            self.window.request_redraw();
        }
        match event {
            WindowEvent::CloseRequested => return Ok(false),
            WindowEvent::Resized(_) | WindowEvent::ScaleFactorChanged { .. } => {
                self.gui.presenter.invalidate();
                self.changed();
            }
            WindowEvent::DroppedFile(path) => self.open(path),
            WindowEvent::RedrawRequested => return self.redraw(),
            _ => {}
        }
        Ok(true)
    }

    /// Draw one window frame if the GPU is ready for one; never blocks on a render.
    pub(super) fn redraw(&mut self) -> Result<bool> {
        self.apply_job_events()?;
        self.poll_mesh_save();
        let size = self.window.inner_size();
        if size.width == 0 || size.height == 0 {
            return Ok(true);
        }
        let target = match self.gui.presenter.begin((size.width, size.height))? {
            Ok(t) => t,
            Err(NotReady::Busy) | Err(NotReady::NoSurface) => {
                self.skipped = true;
                return Ok(true);
            }
        };
        self.skipped = false;
        // The previous window frame is done: its textures may go, and nothing samples the
        // display image now.
        for id in self.gui.textures_to_free.drain(..) {
            self.gui
                .egui_renderer
                .free_texture(id)
                .map_err(|e| anyhow!("egui texture: {e}"))?;
        }
        if self.view_px.0 > self.gui.display.width || self.view_px.1 > self.gui.display.height {
            let new = DisplayImage::new(
                self.ctx.clone(),
                self.view_px.0.max(self.gui.display.width),
                self.view_px.1.max(self.gui.display.height),
            )?;
            self.gui
                .egui_renderer
                .remove_user_texture(self.gui.display_texture);
            self.gui.display = new;
            self.gui.display_texture = self
                .gui
                .egui_renderer
                .add_user_texture(self.gui.display.set);
            self.on_screen = None;
            self.latest = LatestRender::None;
            if let Some(r) = self.renderer.as_mut() {
                if r.in_flight() {
                    r.finish()?;
                }
            }
        }
        let automated = self.automated() && !self.scene.improving && self.has_surface();
        if automated {
            // Automated frames are deterministic: each shows a render made for it.
            let orbit = self.automation.as_ref().map_or(0.0, |a| a.orbit_per_frame);
            self.camera.orbit_by(orbit);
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
        self.gui
            .display
            .prepare(cb, clear_colour(&self.controls.shading));
        if let LatestRender::Finished(key) = self.latest {
            // An image of another size than its key's (never expected) is rendered again.
            self.latest = LatestRender::None;
            // The window's previous frame is done: the layers' upload buffer is free to write.
            let composited = match self.layers.as_mut() {
                Some(l) => l.upload_source()?,
                None => None,
            };
            let source =
                composited.or_else(|| self.renderer.as_ref().and_then(|r| r.rgba_buffer()));
            if let Some((buf, w, h)) = source {
                if (w as u32, h as u32) == key.size {
                    self.gui.display.upload(cb, buf, w as u32, h as u32);
                    self.on_screen = Some(key);
                    self.latest = LatestRender::Shown(key);
                }
            }
        }

        let (output, requests) = self.run_ui();
        let egui_now = output
            .viewport_output
            .get(&egui::ViewportId::ROOT)
            .is_some_and(|v| v.repaint_delay.is_zero());
        self.gui
            .egui_state
            .handle_platform_output(&self.window, output.platform_output);
        for (id, deltas) in &output.textures_delta.set {
            for delta in deltas {
                self.gui
                    .egui_renderer
                    .set_texture(self.ctx.queue, self.presenter_pool(), *id, delta)
                    .map_err(|e| anyhow!("egui texture: {e}"))?;
            }
        }
        self.gui
            .textures_to_free
            .extend(output.textures_delta.free.iter().copied());
        let primitives = self
            .gui
            .egui_ctx
            .tessellate(output.shapes, output.pixels_per_point);

        let cb = target.command_buffer;
        let clear = clear_colour(&self.controls.shading);
        self.gui.presenter.begin_render_pass(&target, clear)?;
        self.gui
            .egui_renderer
            .cmd_draw(cb, target.extent, output.pixels_per_point, &primitives)
            .map_err(|e| anyhow!("egui draw: {e}"))?;
        let capture = automated
            && self
                .automation
                .as_ref()
                .is_some_and(|a| a.frames_left == 1 && a.screenshot.is_some());
        let extent = target.extent;
        self.gui.presenter.end(target, capture)?;
        self.presents.push_back(Instant::now());
        if let (true, Some(a)) = (self.scene.improving, self.automation.as_mut()) {
            a.preparing_frames.presented(Instant::now());
        }
        while self.presents.len() > 30 {
            self.presents.pop_front();
        }
        self.ctx.check_validation()?;

        self.handle_requests(requests)?;
        if egui_now && !self.jobs.busy() {
            // An animation of the panel, or a widget that changed: the next frame at once.
            // While a job runs, its elapsed time changes the panel in every frame, and egui
            // would ask for the next one at once for ever: the job's redraws
            // (`job_redraw_at`) serve then.
            self.window.request_redraw();
        }
        // Queue the next render behind this window frame (same size: no reallocation).
        if !automated {
            self.submit_wanted(false)?;
        }
        if automated {
            return self.automated_frame_done(extent);
        }
        Ok(true)
    }

    pub(super) fn presenter_pool(&self) -> ash::vk::CommandPool {
        self.gui.presenter.command_pool()
    }
}
