//! Output files, written atomically: a temporary file beside the target, then a rename, so an
//! interrupted run never leaves a half-written file. An existing output is replaced.

use super::Frame;
use anyhow::{Context, Result};
use std::io::Write;
use std::path::Path;

/// Write `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .context("output path has no file name")?
        .to_string_lossy();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| -> Result<()> {
        let mut f = std::fs::File::create(&tmp)
            .with_context(|| format!("{}: cannot create file", tmp.display()))?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot write", path.display()))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Encode RGBA8 pixels (row 0 on top) as PNG bytes.
pub fn png_bytes(width: usize, height: usize, rgba: &[[u8; 4]]) -> Result<Vec<u8>> {
    use image::ImageEncoder;
    let mut buf = Vec::new();
    image::codecs::png::PngEncoder::new(&mut buf)
        .write_image(
            bytemuck::cast_slice(rgba),
            width as u32,
            height as u32,
            image::ExtendedColorType::Rgba8,
        )
        .context("PNG encoding failed")?;
    Ok(buf)
}

/// Write an RGBA8 image as PNG.
pub fn write_png(path: &Path, width: usize, height: usize, rgba: &[[u8; 4]]) -> Result<()> {
    write_atomic(path, &png_bytes(width, height, rgba)?)
}

/// Channels per G-buffer pixel.
pub const GBUFFER_CHANNELS: usize = 8;

/// NumPy `.npy` float32 array of shape (H, W, 8): hit, point x y z (world), unit outward normal
/// x y z (world), label value (0 for a miss or a frame rendered without labels; exact up to
/// 2^24); row 0 is the top of the image.
pub fn gbuffer_npy_bytes(frame: &Frame) -> Vec<u8> {
    let header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}, {GBUFFER_CHANNELS}), }}",
        frame.height, frame.width
    );
    // Magic (6) + version (2) + header length (2) + header, padded with spaces to a multiple of 64.
    let unpadded = 10 + header.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let mut out = Vec::with_capacity(unpadded + pad + frame.hits.len() * 4 * GBUFFER_CHANNELS);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&((header.len() + pad + 1) as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    for (i, (hit, n)) in frame.hits.iter().zip(&frame.normals).enumerate() {
        let label = frame.labels.get(i).copied().unwrap_or(0) as f32;
        let rec: [f32; GBUFFER_CHANNELS] = match hit {
            Some(h) => [
                1.0,
                h.point.x as f32,
                h.point.y as f32,
                h.point.z as f32,
                n.x as f32,
                n.y as f32,
                n.z as f32,
                label,
            ],
            None => [0.0; GBUFFER_CHANNELS],
        };
        for v in rec {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

pub fn write_gbuffer_npy(path: &Path, frame: &Frame) -> Result<()> {
    write_atomic(path, &gbuffer_npy_bytes(frame))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{Hit, RenderStats};
    use glam::DVec3;

    #[test]
    fn npy_layout() {
        let frame = Frame {
            width: 2,
            height: 1,
            hits: vec![
                Some(Hit {
                    t: 1.0,
                    point: DVec3::new(1.0, 2.0, 3.0),
                }),
                None,
            ],
            normals: vec![DVec3::Z, DVec3::ZERO],
            rgba: vec![[0; 4]; 2],
            labels: vec![17, 0],
            stats: RenderStats::default(),
            timings: Vec::new(),
        };
        let b = gbuffer_npy_bytes(&frame);
        assert_eq!(&b[..6], b"\x93NUMPY");
        let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hl) % 64, 0);
        assert_eq!(b[10 + hl - 1], b'\n');
        let header = std::str::from_utf8(&b[10..10 + hl]).unwrap();
        assert!(header.contains("'shape': (1, 2, 8)"));
        let data = &b[10 + hl..];
        assert_eq!(data.len(), 2 * 8 * 4);
        let f = |i: usize| f32::from_le_bytes(data[i * 4..i * 4 + 4].try_into().unwrap());
        assert_eq!(
            [f(0), f(1), f(2), f(3), f(6), f(7)],
            [1.0, 1.0, 2.0, 3.0, 1.0, 17.0]
        );
        assert_eq!(f(8), 0.0);
    }

    #[test]
    fn atomic_write_replaces() {
        let dir = std::env::temp_dir().join(format!("tricast-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.bin");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            1,
            "no temporary file left"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
