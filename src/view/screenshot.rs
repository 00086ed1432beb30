//! Screenshots: the full-quality render saved as PNG under a name that replaces no file.

use super::*;

impl Running {
    /// Save a full-quality render of the current view at the panel's screenshot size, under a
    /// new name in the working directory (never replacing a file).
    pub(super) fn save_screenshot(&mut self) -> Result<()> {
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
        self.latest = LatestRender::None;
        write_png(&path, frame.width, frame.height, &frame.rgba)?;
        self.last_screenshot = Some(format!("saved {}", path.display()));
        eprintln!("wrote {}", path.display());
        Ok(())
    }
}

pub(super) fn save_rgba(path: &Path, w: u32, h: u32, rgba: &[u8]) -> Result<()> {
    let px: &[[u8; 4]] = bytemuck::cast_slice(rgba);
    write_png(path, w as usize, h as usize, px)
}

/// `stem-N.ext` for the first N that names no existing file.
pub(super) fn free_name(stem: &str, ext: &str) -> PathBuf {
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
