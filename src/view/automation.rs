//! The automated run (`--frames`): the window exercised while drawing, resident memory, the
//! window frames drawn while the fields were made.

use super::*;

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
    pub(super) fn exercise(&mut self, frame: u64) {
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
pub(super) fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}
