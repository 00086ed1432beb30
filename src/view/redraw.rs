//! Window events and one redraw: the render copied into the display image, egui drawn over
//! it, the swapchain presented.

use super::*;
use automation::resident_bytes;
use screenshot::save_rgba;

impl Running {
    pub(super) fn window_event(&mut self, event: WindowEvent) -> Result<bool> {
        let response = self.egui_state.on_window_event(&self.window, &event);
        // egui asks for a repaint after every redraw too: followed, the window would be drawn
        // again and again while nothing changes. What egui needs after a redraw comes with
        // its output (`repaint_delay`, below).
        if response.repaint && !matches!(event, WindowEvent::RedrawRequested) {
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
    pub(super) fn redraw(&mut self) -> Result<bool> {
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
                    self.display.upload(cb, buf, w as u32, h as u32);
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
        if self.scene.improving {
            self.preparing_frames.presented(Instant::now());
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
                        "last frame: {} at {}x{}, GPU {:.1} ms, CPU {:.1} ms [{}]",
                        k.quality.mode.name(),
                        k.size.0,
                        k.size.1,
                        split_pass_ms(&self.pass_ms).0,
                        split_pass_ms(&self.pass_ms).1,
                        passes.join(", ")
                    );
                }
                eprintln!("{}", self.preparing_frames.report());
                if let (n @ 1.., Some(secs)) = (self.translucent_count(), self.scene.styled_seconds)
                {
                    let by = if self.layers.is_some() {
                        "the CPU compositor"
                    } else {
                        "the GPU's passes 3–4"
                    };
                    eprintln!(
                        "translucent: {n} label(s), drawn by {by}; their fields and the opaque labels' made in {secs:.2} s"
                    );
                }
                self.presenter.wait()?;
                self.ctx.check_validation()?;
                return Ok(false);
            }
        }
        Ok(true)
    }

    pub(super) fn presenter_pool(&self) -> ash::vk::CommandPool {
        self.presenter.command_pool()
    }
}
