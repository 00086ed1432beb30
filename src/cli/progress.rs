//! The CLI's progress display: an indicatif bar on stderr for each stage of the library's
//! work (`tricast::progress`) that runs longer than half a second, and only when stderr is a
//! terminal (so piped output and the tests' stderr stay free of bar noise). With
//! `TRICAST_STAGE_TIMES=1` each stage's wall time is printed when it ends (for BENCHMARKS.md).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};
use tricast::progress::Progress;

/// Delay before a stage's bar appears.
const SHOW_AFTER: Duration = Duration::from_millis(500);

struct Stage {
    name: String,
    bar: ProgressBar,
    started: Instant,
    shown: bool,
}

pub struct Bars {
    enabled: bool,
    times: bool,
    current: Mutex<Option<Stage>>,
}

impl Bars {
    /// Bars on stderr when it is a terminal; otherwise silent.
    pub fn stderr() -> Bars {
        Bars {
            enabled: std::io::stderr().is_terminal(),
            times: std::env::var("TRICAST_STAGE_TIMES").as_deref() == Ok("1"),
            current: Mutex::new(None),
        }
    }

    fn finish(&self, stage: Option<Stage>) {
        if let Some(s) = stage {
            s.bar.finish_and_clear();
            if self.times {
                eprintln!(
                    "stage {}: {:.0} ms",
                    s.name,
                    s.started.elapsed().as_secs_f64() * 1e3
                );
            }
        }
    }
}

impl Drop for Bars {
    fn drop(&mut self) {
        if let Ok(mut c) = self.current.lock() {
            let last = c.take();
            self.finish(last);
        }
    }
}

impl Progress for Bars {
    fn warn(&self, message: &str) {
        let line = || eprintln!("note: {message}");
        match self.current.lock().as_deref() {
            Ok(Some(stage)) => stage.bar.suspend(line),
            _ => line(),
        }
    }

    fn stage(&self, name: &str, total: u64) {
        if !self.enabled && !self.times {
            return;
        }
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden());
        let template = if total > 0 {
            "{msg:32} [{bar:40}] {percent:>3}% {elapsed_precise} (eta {eta})"
        } else {
            "{msg:32} {spinner} {elapsed_precise}"
        };
        if let Ok(style) = ProgressStyle::with_template(template) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_message(name.to_string());
        if let Ok(mut c) = self.current.lock() {
            let previous = c.replace(Stage {
                name: name.to_string(),
                bar,
                started: Instant::now(),
                shown: false,
            });
            self.finish(previous);
        }
    }

    fn advance(&self, n: u64) {
        if !self.enabled {
            return;
        }
        if let Ok(mut c) = self.current.lock() {
            if let Some(s) = c.as_mut() {
                s.bar.inc(n);
                if self.enabled && !s.shown && s.started.elapsed() >= SHOW_AFTER {
                    s.bar.set_draw_target(ProgressDrawTarget::stderr());
                    s.bar.enable_steady_tick(Duration::from_millis(200));
                    s.shown = true;
                }
            }
        }
    }
}
