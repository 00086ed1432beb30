//! The automated run (`--frames`): the window exercised while drawing, resident memory, the
//! window frames drawn while the fields were made.

use super::*;
use screenshot::save_rgba;

/// The automated run's settings and progress.
pub(super) struct Automation {
    /// Frames still to draw.
    pub(super) frames_left: u64,
    frames_total: u64,
    /// Where to save the window after the last frame.
    pub(super) screenshot: Option<PathBuf>,
    /// Degrees of orbit per frame.
    pub(super) orbit_per_frame: f64,
    exercise_window: bool,
    initial_size: (u32, u32),
    /// Resident memory after the first tenth of the frames, in bytes.
    rss_early: Option<u64>,
    pub(super) preparing_frames: PreparingFrames,
}

impl Automation {
    /// The automated run `o` asks for, if any.
    pub(super) fn new(o: &ViewOptions) -> Option<Automation> {
        o.frames.map(|frames| Automation {
            frames_left: frames,
            frames_total: frames,
            screenshot: o.screenshot.clone(),
            orbit_per_frame: o.orbit_per_frame,
            exercise_window: o.exercise_window,
            initial_size: o.size,
            rss_early: None,
            preparing_frames: PreparingFrames::default(),
        })
    }
}

/// The window frames presented while the fields were being made (the panel's progress only):
/// how many, and from the first to the last.
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct PreparingFrames {
    count: u64,
    span: Option<(Instant, Instant)>,
}

impl PreparingFrames {
    pub(super) fn presented(&mut self, at: Instant) {
        self.count += 1;
        self.span = Some(self.span.map_or((at, at), |(first, _)| (first, at)));
    }

    /// "N window frames in S s while the fields were made".
    pub(super) fn report(&self) -> String {
        let secs = self.span.map_or(0.0, |(a, b)| (b - a).as_secs_f64());
        format!(
            "{} window frames in {secs:.2} s while the fields were made",
            self.count
        )
    }
}

impl Running {
    /// One step of the window exercise: sizes from tiny to large, minimize and restore.
    fn exercise(&mut self, (w, h): (u32, u32), frame: u64) {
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

    /// Whether the next frame is the automated run's last.
    pub(super) fn last_automated_frame(&self) -> bool {
        self.automation.as_ref().is_some_and(|a| a.frames_left == 1)
    }

    /// After an automated frame of `extent` was presented: count it, exercise the window, and
    /// after the last one report and save the screenshot. False once the run is done.
    pub(super) fn automated_frame_done(&mut self, extent: ash::vk::Extent2D) -> Result<bool> {
        let Some(a) = self.automation.as_mut() else {
            return Ok(true);
        };
        a.frames_left = a.frames_left.saturating_sub(1);
        let (left, total) = (a.frames_left, a.frames_total);
        let done = total - left;
        let early_at = (total / 10).max(1);
        if done == early_at {
            a.rss_early = resident_bytes();
        }
        if a.exercise_window && left > 1 {
            let size = a.initial_size;
            self.exercise(size, done);
        }
        if left > 0 {
            return Ok(true);
        }
        let Some(a) = self.automation.as_ref() else {
            return Ok(true);
        };
        if let (Some(early), Some(now)) = (a.rss_early, resident_bytes()) {
            eprintln!(
                "memory: {:.1} MiB resident after {early_at} frames, {:.1} MiB after {total}",
                early as f64 / 1048576.0,
                now as f64 / 1048576.0,
            );
        }
        if let Some(path) = a.screenshot.clone() {
            let rgba = self.gui.presenter.take_capture(extent)?;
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
        eprintln!("{}", a.preparing_frames.report());
        if let (n @ 1.., Some(secs)) = (self.translucent_count(), self.scene.styled_seconds) {
            let by = if self.layers.is_some() {
                "the CPU compositor"
            } else {
                "the GPU's passes 3–4"
            };
            eprintln!(
                "translucent: {n} label(s), drawn by {by}; their fields and the opaque labels' made in {secs:.2} s"
            );
        }
        self.gui.presenter.wait()?;
        self.ctx.check_validation()?;
        Ok(false)
    }
}

/// This process's resident memory (Linux), in bytes.
pub(super) fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}
