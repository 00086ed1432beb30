//! `tricast view --watch`: the open volume followed on disk — its file and the data file its
//! header names ([`crate::volume::source_files`]). Their modification times and lengths are
//! polled (a stat call each every [`POLL`]: no platform watcher is needed for two files, and a
//! polled stat also sees files replaced by a rename, as editors and atomic writers save), and
//! a change is reported once the files have stood still for one poll, so a file still being
//! written is not read half-way.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

/// How often the file is looked at.
pub const POLL: Duration = Duration::from_millis(300);

/// What a stat says of each file (`None`: one is missing or unreadable).
type Stamp = Option<Vec<(SystemTime, u64)>>;

fn stamp(files: &[PathBuf]) -> Stamp {
    files
        .iter()
        .map(|f| {
            let m = std::fs::metadata(f).ok()?;
            Some((m.modified().ok()?, m.len()))
        })
        .collect()
}

/// One volume's files and their last seen state.
pub struct FileWatch {
    path: PathBuf,
    files: Vec<PathBuf>,
    /// The state last reported (or found at the start).
    shown: Stamp,
    /// The state at the last poll, and when that was.
    polled: Stamp,
    last_poll: Option<Instant>,
}

impl FileWatch {
    pub fn new(path: &Path) -> FileWatch {
        let files = crate::volume::source_files(path);
        let now = stamp(&files);
        FileWatch {
            path: path.to_path_buf(),
            files,
            shown: now.clone(),
            polled: now,
            last_poll: None,
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the files changed since the last change reported (and has stood still since
    /// the poll before); looks at most every [`POLL`].
    pub fn changed(&mut self, now: Instant) -> bool {
        if self.last_poll.is_some_and(|t| now < t + POLL) {
            return false;
        }
        self.last_poll = Some(now);
        let current = stamp(&self.files);
        let settled = current == self.polled;
        self.polled = current.clone();
        if settled && current.is_some() && current != self.shown {
            self.shown = current;
            return true;
        }
        false
    }

    /// When the next poll is due.
    pub fn next_poll(&self) -> Instant {
        self.last_poll.map_or_else(Instant::now, |t| t + POLL)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_change_is_reported_once_after_the_file_stands_still() {
        let dir = std::env::temp_dir().join(format!("tricast-watch-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("mask.raw");
        std::fs::write(&path, [0u8; 8]).expect("write");
        let mut w = FileWatch::new(&path);
        let mut t = Instant::now();
        let mut step = || {
            t += POLL;
            t
        };
        assert!(!w.changed(step()), "unchanged");
        std::fs::write(&path, [1u8; 12]).expect("write");
        // The first poll sees it move, the next one sees it stand still.
        assert!(!w.changed(step()));
        assert!(w.changed(step()));
        assert!(!w.changed(step()), "reported once");
        // Polls closer together than POLL do not look.
        std::fs::write(&path, [2u8; 16]).expect("write");
        let now = step();
        assert!(!w.changed(now));
        assert!(!w.changed(now + POLL / 2));
        assert!(w.changed(now + POLL));
        // A missing file is no change.
        std::fs::remove_file(&path).expect("remove");
        assert!(!w.changed(step()));
        assert!(!w.changed(step()));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_sidecar_s_data_file_is_followed_too() {
        let dir = std::env::temp_dir().join(format!("tricast-watch-raw-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        for f in ["analytic_sphere_64.json", "analytic_sphere_64.raw"] {
            std::fs::copy(format!("tests/data/{f}"), dir.join(f)).expect("copy");
        }
        let json = dir.join("analytic_sphere_64.json");
        let mut w = FileWatch::new(&json);
        assert_eq!(w.files, [json.clone(), dir.join("analytic_sphere_64.raw")]);
        let mut t = Instant::now();
        t += POLL;
        assert!(!w.changed(t));
        std::fs::write(dir.join("analytic_sphere_64.raw"), [0u8; 16]).expect("write");
        t += POLL;
        assert!(!w.changed(t));
        t += POLL;
        assert!(w.changed(t), "the raw data changed");
        std::fs::remove_dir_all(&dir).ok();
    }
}
