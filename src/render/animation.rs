//! Turntables: where an animation's frames go (one animated GIF, or one PNG per frame named by
//! a printf-style pattern) and the GIF encoding. GIFs are encoded by the `image` crate (NeuQuant
//! palette per frame, LZW); MP4 is not built in: no well-kept pure-Rust H.264 encoder exists, so
//! the error says how to make one from the PNG frames with ffmpeg.

use super::output::{png_bytes, write_atomic};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

/// Frames per second of a GIF unless asked otherwise.
pub const DEFAULT_FPS: f64 = 25.0;

/// NeuQuant's sampling factor for the GIF palettes (1 best and slowest, 30 fastest): 10 is the
/// `gif` crate's recommendation, a few milliseconds per 640×480 frame.
const GIF_SPEED: i32 = 10;

/// A frame file name pattern: one `%d` or `%0Nd` (the frame number, from 0), ending in `.png`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FramePattern {
    prefix: String,
    /// Zero-padded to this many digits (0: as many as the number has).
    digits: usize,
    suffix: String,
}

impl FramePattern {
    pub fn parse(pattern: &str) -> Result<FramePattern> {
        let bad = || {
            anyhow::anyhow!(
                "{pattern}: a frame pattern holds one %d or %0Nd for the frame number and ends in .png, e.g. frames_%03d.png"
            )
        };
        let start = pattern.find('%').ok_or_else(bad)?;
        let rest = &pattern[start + 1..];
        let end = rest.find('d').ok_or_else(bad)?;
        let spec = &rest[..end];
        let digits = match spec {
            "" => 0,
            s if s.starts_with('0') && s.len() > 1 && s.bytes().all(|b| b.is_ascii_digit()) => {
                s[1..].parse::<usize>().map_err(|_| bad())?
            }
            _ => return Err(bad()),
        };
        let suffix = &rest[end + 1..];
        if digits > 9 || suffix.contains('%') || !suffix.to_ascii_lowercase().ends_with(".png") {
            return Err(bad());
        }
        Ok(FramePattern {
            prefix: pattern[..start].to_string(),
            digits,
            suffix: suffix.to_string(),
        })
    }

    /// The file name of frame `i`.
    pub fn path(&self, i: usize) -> PathBuf {
        PathBuf::from(format!(
            "{}{:0width$}{}",
            self.prefix,
            i,
            self.suffix,
            width = self.digits
        ))
    }
}

/// Where the frames of an animation go, from the output path the user gave.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AnimationOutput {
    Gif(PathBuf),
    Frames(FramePattern),
}

impl AnimationOutput {
    pub fn of(path: &Path) -> Result<AnimationOutput> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        let text = path.to_string_lossy();
        match ext.as_str() {
            "gif" => Ok(AnimationOutput::Gif(path.to_path_buf())),
            "mp4" | "mov" | "webm" | "mkv" => bail!(
                "{text}: video output is not built in; write PNG frames (-o frames_%03d.png) and encode them, e.g. ffmpeg -framerate 25 -i frames_%03d.png -pix_fmt yuv420p out.mp4"
            ),
            _ if text.contains('%') => Ok(AnimationOutput::Frames(FramePattern::parse(&text)?)),
            _ => bail!(
                "{text}: an animation is written as a .gif or as PNG frames named by a pattern such as frames_%03d.png"
            ),
        }
    }
}

/// Writes an animation frame by frame: PNG frames as they come, a GIF encoded in memory and
/// written (atomically) by [`AnimationWriter::finish`].
pub struct AnimationWriter {
    output: AnimationOutput,
    /// The GIF's encoder, writing into `encoded` (it writes the trailer when dropped).
    gif: Option<image::codecs::gif::GifEncoder<SharedBytes>>,
    encoded: SharedBytes,
    delay: image::Delay,
    frames: usize,
    written: Vec<PathBuf>,
}

impl AnimationWriter {
    pub fn new(output: AnimationOutput, fps: f64) -> Result<AnimationWriter> {
        if !(fps.is_finite() && (0.1..=100.0).contains(&fps)) {
            bail!("--fps must be between 0.1 and 100, not {fps}");
        }
        let encoded = SharedBytes::default();
        let gif = match &output {
            AnimationOutput::Gif(_) => {
                let mut enc =
                    image::codecs::gif::GifEncoder::new_with_speed(encoded.clone(), GIF_SPEED);
                enc.set_repeat(image::codecs::gif::Repeat::Infinite)
                    .context("GIF encoding failed")?;
                Some(enc)
            }
            AnimationOutput::Frames(_) => None,
        };
        Ok(AnimationWriter {
            output,
            gif,
            encoded,
            // GIF delays are whole hundredths of a second.
            delay: image::Delay::from_numer_denom_ms((1000.0 / fps).round() as u32, 1),
            frames: 0,
            written: Vec::new(),
        })
    }

    /// Add the next frame (RGBA8, row 0 on top).
    pub fn push(&mut self, width: usize, height: usize, rgba: &[[u8; 4]]) -> Result<()> {
        match (&self.output, &mut self.gif) {
            (AnimationOutput::Frames(pattern), _) => {
                let path = pattern.path(self.frames);
                write_atomic(&path, &png_bytes(width, height, rgba)?)?;
                self.written.push(path);
            }
            (AnimationOutput::Gif(_), Some(enc)) => {
                let img = image::RgbaImage::from_raw(
                    width as u32,
                    height as u32,
                    bytemuck::cast_slice(rgba).to_vec(),
                )
                .context("frame size does not match its pixels")?;
                enc.encode_frame(image::Frame::from_parts(img, 0, 0, self.delay))
                    .context("GIF encoding failed")?;
            }
            (AnimationOutput::Gif(_), None) => unreachable!("a GIF output has its encoder"),
        }
        self.frames += 1;
        Ok(())
    }

    /// Finish the file(s); returns what was written.
    pub fn finish(mut self) -> Result<Vec<PathBuf>> {
        if let (AnimationOutput::Gif(path), Some(enc)) = (&self.output, self.gif.take()) {
            drop(enc);
            let bytes = std::mem::take(&mut *self.encoded.lock());
            write_atomic(path, &bytes)?;
            self.written.push(path.clone());
        }
        Ok(self.written)
    }
}

/// A byte buffer the GIF encoder writes into and [`AnimationWriter::finish`] reads back (the
/// encoder does not hand its writer back).
#[derive(Clone, Default)]
struct SharedBytes(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

impl SharedBytes {
    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<u8>> {
        // A panic while holding the lock leaves bytes that are still bytes.
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl std::io::Write for SharedBytes {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.lock().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_patterns() {
        let p = FramePattern::parse("out/frames_%03d.png").unwrap();
        assert_eq!(p.path(7), PathBuf::from("out/frames_007.png"));
        assert_eq!(p.path(1234), PathBuf::from("out/frames_1234.png"));
        let p = FramePattern::parse("%d.PNG").unwrap();
        assert_eq!(p.path(12), PathBuf::from("12.PNG"));
        for bad in [
            "frames.png",
            "f_%3d.png",
            "f_%0d.png",
            "f_%03x.png",
            "f_%03d_%03d.png",
            "f_%03d.jpg",
            "f_%.png",
        ] {
            assert!(FramePattern::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn outputs_by_name() {
        assert_eq!(
            AnimationOutput::of(Path::new("a/spin.GIF")).unwrap(),
            AnimationOutput::Gif(PathBuf::from("a/spin.GIF"))
        );
        assert!(matches!(
            AnimationOutput::of(Path::new("f_%02d.png")).unwrap(),
            AnimationOutput::Frames(_)
        ));
        let e = AnimationOutput::of(Path::new("spin.mp4")).unwrap_err();
        assert!(e.to_string().contains("ffmpeg"), "{e}");
        assert!(AnimationOutput::of(Path::new("spin.png")).is_err());
    }

    #[test]
    fn gif_frames_decode_back() {
        use image::AnimationDecoder;
        let dir = std::env::temp_dir().join(format!("tricast-gif-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.gif");
        let mut w = AnimationWriter::new(AnimationOutput::Gif(path.clone()), 20.0).unwrap();
        let (width, height) = (8, 4);
        for k in 0..3u8 {
            let px: Vec<[u8; 4]> = (0..width * height)
                .map(|i| [k * 100, (i * 7) as u8, 50, 255])
                .collect();
            w.push(width, height, &px).unwrap();
        }
        assert_eq!(w.finish().unwrap(), vec![path.clone()]);
        let file = std::io::BufReader::new(std::fs::File::open(&path).unwrap());
        let frames = image::codecs::gif::GifDecoder::new(file)
            .unwrap()
            .into_frames()
            .collect_frames()
            .unwrap();
        assert_eq!(frames.len(), 3);
        for (k, f) in frames.iter().enumerate() {
            assert_eq!(f.delay().numer_denom_ms(), (50, 1));
            let img = f.buffer();
            assert_eq!(img.dimensions(), (8, 4));
            // Few colours: the palette holds them (within NeuQuant's rounding).
            let p = img.get_pixel(3, 2).0;
            assert!((p[0] as i32 - k as i32 * 100).abs() <= 4, "{p:?}");
            assert!((p[1] as i32 - 19 * 7).abs() <= 4, "{p:?}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
