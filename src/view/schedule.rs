//! Which frame to render next and when: the wanted frame (version, quality, size) against the
//! one submitted and the one on screen, the asynchronous submit and its collection.

use super::layers::Polled;
use super::*;

/// The latest render submitted and how far it has got: what the wanted frame is compared
/// with. One value, so that forgetting the renders (new frame buffers, a new field, a
/// screenshot's render) is one assignment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum LatestRender {
    /// None since the frame buffers were last made.
    None,
    /// Submitted at `at`; in flight until collected.
    Submitted { key: FrameKey, at: Instant },
    /// Drawn (or background only, without opaque labels): the translucent labels are being
    /// composited over it (`layers`), since `at`.
    Compositing { key: FrameKey, at: Instant },
    /// Collected: its image waits in the renderer to be copied into the display image.
    Finished(FrameKey),
    /// Copied into the display image.
    Shown(FrameKey),
}

/// How often the panel is redrawn while only a background job runs: often enough for its
/// progress, seldom enough to leave the cores to the job.
pub(super) const JOB_REDRAW: Duration = Duration::from_millis(100);

impl LatestRender {
    pub(super) fn key(self) -> Option<FrameKey> {
        match self {
            LatestRender::None => None,
            LatestRender::Submitted { key, .. }
            | LatestRender::Compositing { key, .. }
            | LatestRender::Finished(key)
            | LatestRender::Shown(key) => Some(key),
        }
    }
}

impl Running {
    pub(super) fn automated(&self) -> bool {
        self.automation.is_some()
    }

    /// Is there anything to draw or to wait for, besides a background job?
    pub(super) fn drawing(&self) -> bool {
        let moving = self.last_change.elapsed().as_secs_f64() < 0.5;
        // An automated run draws its frames once the fields are made.
        (self.automated() && !self.scene.improving)
            || self.skipped
            || moving
            || matches!(self.latest, LatestRender::Finished(_))
            || (self.needs_render() && !self.waiting())
    }

    /// Is a render in flight, or a composite running? Then the window waits for it (polled,
    /// see [`Running::render_ready`]) rather than redrawing as fast as it can: each window frame
    /// takes cores from the render, the composite and the background jobs.
    pub(super) fn waiting(&self) -> bool {
        self.renderer.as_ref().is_some_and(|r| r.in_flight())
            || self.layers.as_ref().is_some_and(|l| l.busy())
    }

    /// Has the render in flight, or the composite, finished (to be collected by a redraw)?
    pub(super) fn render_ready(&self) -> bool {
        let rendered = self
            .renderer
            .as_ref()
            .is_some_and(|r| r.in_flight() && r.is_done().unwrap_or(true));
        rendered || self.layers.as_ref().is_some_and(|l| l.ready())
    }

    /// When to redraw while only a background job runs (its progress on the panel) or its
    /// results wait to be picked up (by the redraw), not before; `None` when neither.
    pub(super) fn job_redraw_at(&self) -> Option<Instant> {
        let last = self.presents.back().copied().unwrap_or(self.last_change);
        (self.jobs.busy() || self.scene.improving || self.mesh_job.is_some())
            .then_some(last + JOB_REDRAW)
    }

    /// Is there anything to draw: opaque labels on the renderer, or translucent ones?
    pub(super) fn has_surface(&self) -> bool {
        self.renderer.is_some() || self.layers.is_some()
    }

    pub(super) fn changed(&mut self) {
        self.version += 1;
        self.last_change = Instant::now();
    }

    /// The frame the view should show now.
    pub(super) fn desired(&self) -> Option<FrameKey> {
        if !self.has_surface() {
            return None;
        }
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
        if self.last_automated_frame() {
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

    pub(super) fn needs_render(&self) -> bool {
        match self.desired() {
            Some(d) => self.latest.key() != Some(d),
            None => false,
        }
    }

    pub(super) fn settings(&self, key: &FrameKey) -> RenderSettings {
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
    pub(super) fn submit_wanted(&mut self, resized: bool) -> Result<()> {
        let Some(d) = self.desired() else {
            return Ok(());
        };
        let idle = !self.renderer.as_ref().is_some_and(|r| r.in_flight())
            && !self.layers.as_ref().is_some_and(|l| l.busy());
        let same_size = self.latest.key().map(|s| s.size) == Some(d.size);
        if idle
            && !matches!(self.latest, LatestRender::Finished(_))
            && self.latest.key() != Some(d)
            && same_size != resized
        {
            self.submit(d)?;
        }
        Ok(())
    }

    pub(super) fn submit(&mut self, key: FrameKey) -> Result<()> {
        let settings = self.settings(&key);
        let at = Instant::now();
        if let Some(r) = self.renderer.as_mut() {
            // The panel's opacity of the translucent labels the renderer draws.
            let opacity = &self.controls.label_opacity;
            r.set_translucent_opacity(&|value| opacity.of(value));
            r.submit(&settings)?;
            self.latest = LatestRender::Submitted { key, at };
        } else if self.layers.is_some() {
            // No opaque label: the layers go over the background.
            self.pass_ms.clear();
            self.start_compositing(Frame::background(&settings, false), key, at)?;
        }
        Ok(())
    }

    /// Composite the translucent labels over `frame`, drawn for `key`.
    fn start_compositing(&mut self, frame: Frame, key: FrameKey, at: Instant) -> Result<()> {
        let settings = self.settings(&key);
        let Some(layers) = self.layers.as_mut() else {
            return Ok(());
        };
        let colours = self
            .scene
            .labels
            .as_ref()
            .map_or(&[][..], |l| l.colours.as_slice());
        layers.start(frame, &settings, &self.controls.label_opacity, colours)?;
        self.latest = LatestRender::Compositing { key, at };
        Ok(())
    }

    /// Collect a finished render, if one is done (`wait`: block for it), and the translucent
    /// labels composited over it.
    pub(super) fn collect(&mut self, wait: bool) -> Result<()> {
        self.collect_render(wait)?;
        let LatestRender::Compositing { key, at } = self.latest else {
            return Ok(());
        };
        // A full-resolution composite (seconds with many layers) outdated by a move is
        // stopped; a moving one, sized to the frame budget, is finished and shown, so that a
        // drag keeps showing frames.
        let outdated =
            !wait && key.quality.scale >= 1.0 && self.desired().is_some_and(|d| d != key);
        let Some(layers) = self.layers.as_mut() else {
            return Ok(());
        };
        if outdated {
            layers.stop();
        }
        match layers.poll(wait)? {
            Polled::Done { ms } => {
                self.pass_ms.push(("translucent (cpu)", ms));
                let total = at.elapsed().as_secs_f64() * 1e3;
                self.refinement
                    .measured(key.quality, (key.size.0 * key.size.1) as usize, total);
                self.latest = LatestRender::Finished(key);
            }
            Polled::Stopped | Polled::Idle => self.latest = LatestRender::None,
            Polled::Running => {}
        }
        Ok(())
    }

    /// Collect a finished render of the opaque surface, if one is done (`wait`: block for it);
    /// with translucent labels, start compositing them over it.
    fn collect_render(&mut self, wait: bool) -> Result<()> {
        let Some(r) = self.renderer.as_mut() else {
            return Ok(());
        };
        if !r.in_flight() || (!wait && !r.is_done()?) {
            return Ok(());
        }
        let report = r.finish()?;
        let LatestRender::Submitted { key, at } = self.latest else {
            return Err(anyhow!("a render without a key"));
        };
        let gpu_ms: f64 = report.pass_ms.iter().map(|(_, ms)| ms).sum();
        let ms = if report.pass_ms.is_empty() {
            at.elapsed().as_secs_f64() * 1e3
        } else {
            gpu_ms
        };
        self.pass_ms = report.pass_ms.clone();
        self.frame_stats = report.stats;
        if self.layers.is_some() {
            let settings = self.settings(&key);
            let frame = self
                .renderer
                .as_ref()
                .ok_or_else(|| anyhow!("no renderer"))?
                .read_frame(&settings, report)?;
            return self.start_compositing(frame, key, at);
        }
        self.refinement
            .measured(key.quality, (key.size.0 * key.size.1) as usize, ms);
        self.latest = LatestRender::Finished(key);
        Ok(())
    }
}
