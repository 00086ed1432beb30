//! Shared by the fuzz targets: the readers take a path, so each input is written to a file
//! (in a per-process temporary directory, beside a fixed detached data file `d.raw` that
//! `.nhdr` / `.mhd` headers and raw sidecars may name) and loaded. A panic is a finding; so is an
//! error message that is not one line or names no file, or a volume whose voxel count disagrees
//! with its dims.

// Each target uses part of this file.
#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::OnceLock;

fn dir() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("tricast_fuzz_{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("create fuzz dir");
        // 8x8x8 bytes of detached data (also enough for 4x4x4 of 8-byte values).
        let data: Vec<u8> = (0..512u32).map(|i| (i % 7) as u8).collect();
        std::fs::write(d.join("d.raw"), &data).expect("write d.raw");
        d
    })
}

/// Write `data` as `input.EXT` and load it; `ext` picks the reader.
pub fn check(data: &[u8], ext: &str) {
    let p = dir().join(format!("input.{ext}"));
    // Rewrite in place: truncating to zero first (`fs::write`) makes ext4 flush on close.
    {
        use std::os::unix::fs::FileExt;
        let f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .open(&p)
            .expect("open fuzz input");
        f.write_all_at(data, 0).expect("write fuzz input");
        f.set_len(data.len() as u64).expect("resize fuzz input");
    }
    expect_sane(tricast::volume::load(&p));
}

/// A loaded volume's voxel count matches its dims and its affine is finite; an error is one line
/// naming the file at fault.
pub fn expect_sane(r: Result<tricast::volume::Volume, tricast::volume::VolumeError>) {
    match r {
        Ok(v) => {
            assert_eq!(v.voxels.len(), v.dims.iter().product::<usize>());
            assert!(v.affine.is_finite());
        }
        Err(e) => {
            let m = e.to_string();
            // It names the file at fault (the input, or a data file the input names), which
            // the message shows first.
            assert!(!e.path.as_os_str().is_empty(), "{m}");
            assert!(!m.contains('\n'), "{m}");
        }
    }
}
