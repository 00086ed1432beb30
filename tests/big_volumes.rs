//! Big volumes: sizes that cannot fit in memory are refused with one clear line before any
//! large allocation (`field::memory`, `TRICAST_MEMORY_LIMIT_MB`), and the progress display
//! keeps a non-terminal stderr free of bar noise.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tricast(args: &[&str], limit_mb: Option<&str>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_tricast"));
    c.args(args).current_dir(root());
    match limit_mb {
        Some(l) => c.env("TRICAST_MEMORY_LIMIT_MB", l),
        None => c.env_remove("TRICAST_MEMORY_LIMIT_MB"),
    };
    c.output().expect("run tricast")
}

#[track_caller]
fn one_line_error(out: &Output, contains: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("tricast: error: "), "{err}");
    for c in contains {
        assert!(err.contains(c), "{c:?} missing in: {err}");
    }
}

/// A NIfTI-1 header (uint8, unit spacing) claiming `dims`, followed by no voxel data.
fn nifti_header(dims: [i16; 3]) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    h[0..4].copy_from_slice(&348i32.to_le_bytes());
    let dim = [3i16, dims[0], dims[1], dims[2], 1, 1, 1, 1];
    for (n, d) in dim.iter().enumerate() {
        h[40 + 2 * n..42 + 2 * n].copy_from_slice(&d.to_le_bytes());
    }
    h[70..72].copy_from_slice(&2i16.to_le_bytes()); // uint8
    h[72..74].copy_from_slice(&8i16.to_le_bytes());
    for n in 0..8 {
        h[76 + 4 * n..80 + 4 * n].copy_from_slice(&1f32.to_le_bytes());
    }
    h[108..112].copy_from_slice(&352f32.to_le_bytes());
    h[344..348].copy_from_slice(b"n+1\0");
    h
}

#[test]
fn a_huge_header_within_the_reader_cap_is_refused_before_reading() {
    let dir = std::env::temp_dir().join(format!("tricast_big_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    // 2000³ uint8 = 8.0e9 bytes: under the readers' 8 GiB cap, far over 1 GiB.
    for (name, bytes) in [
        ("huge.nii", nifti_header([2000, 2000, 2000])),
        ("huge.nii.gz", {
            use std::io::Write;
            let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
            e.write_all(&nifti_header([2000, 2000, 2000])).expect("gz");
            e.finish().expect("gz")
        }),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, bytes).expect("write");
        let p = path.to_string_lossy().into_owned();
        // The default (smooth) field indexes its grid with 32 bits; the gray one is refused
        // by the memory check.
        for (field, message) in [
            (
                "smooth",
                "2000×2000×2000 voxels are too many for the smooth field (it indexes its grid with 32 bits); use --field gray",
            ),
            (
                "gray",
                "2000×2000×2000 voxels with the gray field needs about 14.9 GiB of memory, more than the 1.00 GiB available (TRICAST_MEMORY_LIMIT_MB=1024)",
            ),
        ] {
            let t = Instant::now();
            let out = tricast(
                &[
                    "render",
                    &p,
                    "-o",
                    "never.png",
                    "--backend",
                    "cpu",
                    "--field",
                    field,
                ],
                Some("1024"),
            );
            assert!(t.elapsed() < Duration::from_secs(5), "refused at once");
            one_line_error(&out, &[&p, message]);
        }
    }
    std::fs::remove_dir_all(&dir).ok();
    assert!(!root().join("never.png").exists());
}

#[test]
fn a_small_fake_limit_refuses_and_a_large_one_passes() {
    let torus = "tests/data/analytic_torus_64.nii.gz";
    let args = |field: &'static str| {
        vec![
            "render",
            torus,
            "--backend",
            "cpu",
            "--size",
            "24x24",
            "--field",
            field,
            "-o",
        ]
    };
    let dir = std::env::temp_dir().join(format!("tricast_limit_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let png = dir.join("ok.png").to_string_lossy().into_owned();
    let run = |field, limit| {
        let mut a = args(field);
        a.push(&png);
        tricast(&a, Some(limit))
    };
    // The 64³ torus, gray: about 2 MiB (the mask, the padded mask and 5 bytes per active voxel
    // near its surface).
    one_line_error(
        &run("gray", "1"),
        &[torus, "needs about 2 MiB", "1 MiB available"],
    );
    assert!(run("gray", "100").status.success());
    // Smooth: the mask's arrays pass the header check, the field's arrays and the band do
    // not: refused after the mask, with the gray field offered.
    one_line_error(
        &run("smooth", "3"),
        &[
            torus,
            "with the smooth field needs about",
            "the gray field (--field gray) needs about 2 MiB",
        ],
    );
    let bad = run("gray", "lots");
    one_line_error(
        &bad,
        &["TRICAST_MEMORY_LIMIT_MB=\"lots\" is not a whole number"],
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn progress_bars_stay_off_a_piped_stderr() {
    // The brain mask's gray field takes most of a second: long enough for a bar on a terminal.
    let dir = std::env::temp_dir().join(format!("tricast_bars_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let png = dir.join("b.png").to_string_lossy().into_owned();
    let out = tricast(
        &[
            "render",
            "tests/data/mni152_brain_mask_1mm.nii.gz",
            "--backend",
            "cpu",
            "--size",
            "32x32",
            "-o",
            &png,
        ],
        None,
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        !err.contains('\r') && !err.contains("\x1b[") && !err.contains("=>"),
        "{err}"
    );
    // loaded, field, renderer, wrote: nothing else.
    assert_eq!(err.lines().count(), 4, "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Translucent labels get a field each: their memory is checked before they are made, on
/// `render` and `compare` alike, with one line naming them.
#[test]
fn translucent_labels_that_cannot_fit_are_refused() {
    let out_png = std::env::temp_dir().join(format!("tricast_layers_{}.png", std::process::id()));
    for cmd in ["render", "compare"] {
        let mut args = vec![
            cmd,
            "tests/data/dk_atlas_labels_1mm.nii.gz",
            "--labels",
            "all",
            "--opacity",
            "0.3",
            "--opacity",
            "35=1",
            "--field",
            "gray",
            "--size",
            "32x32",
        ];
        if cmd == "render" {
            args.extend(["--backend", "cpu", "-o", out_png.to_str().unwrap()]);
        }
        // 50 MiB holds the volume and its opaque label (28 MiB), not 82 fields (≈ 77 MiB).
        let t = Instant::now();
        let out = tricast(&args, Some("50"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        // After the loading's report: one error line.
        let errors: Vec<&str> = err.lines().filter(|l| l.contains("error")).collect();
        assert_eq!(errors.len(), 1, "{err}");
        assert!(errors[0].starts_with("tricast: error: "), "{err}");
        for c in [
            "82 translucent labels with the gray field",
            "50 MiB available",
        ] {
            assert!(errors[0].contains(c), "{c:?} missing in: {err}");
        }
        assert!(t.elapsed() < Duration::from_secs(10), "refused late");
        assert!(!out_png.exists());
    }
}
