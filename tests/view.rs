//! The interactive viewer, automated: `tricast view --frames N --screenshot` on lavapipe with the
//! validation layer, under the X display in `DISPLAY` or a private Xvfb started here. Without a
//! display server or a Vulkan device these tests FAIL, unless they were built with
//! `TRICAST_SKIP_GPU=1` (build.rs): then they are ignored and counted as such.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// An X server for one test: the caller's `DISPLAY`, or a fresh Xvfb on a free display number.
struct Display {
    name: String,
    server: Option<Child>,
}

impl Drop for Display {
    fn drop(&mut self) {
        if let Some(mut s) = self.server.take() {
            let _ = s.kill();
            let _ = s.wait();
        }
    }
}

fn display() -> Display {
    if let Ok(d) = std::env::var("DISPLAY") {
        if !d.is_empty() {
            return Display {
                name: d,
                server: None,
            };
        }
    }
    // Display numbers by process id and a per-process counter, so parallel tests and runs
    // don't collide.
    static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    for _ in 0..20u32 {
        let k = NEXT.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let n = 100 + (std::process::id() % 500) * 40 + k;
        if Path::new(&format!("/tmp/.X11-unix/X{n}")).exists() {
            continue;
        }
        let child = Command::new("Xvfb")
            .args([format!(":{n}").as_str(), "-screen", "0", "1600x1200x24", "-nolisten", "tcp"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("no DISPLAY and Xvfb is not installed (apt-get install xvfb), or set TRICAST_SKIP_GPU=1");
        let socket = format!("/tmp/.X11-unix/X{n}");
        let t = Instant::now();
        while !Path::new(&socket).exists() && t.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(50));
        }
        if Path::new(&socket).exists() {
            return Display {
                name: format!(":{n}"),
                server: Some(child),
            };
        }
        let mut child = child;
        let _ = child.kill();
    }
    panic!("could not start Xvfb");
}

fn out_dir() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("view");
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

fn view(display: &Display, args: &[&str]) -> (bool, String) {
    view_with(display, args, true)
}

fn view_with(display: &Display, args: &[&str], validation: bool) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tricast"))
        .arg("view")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("DISPLAY", &display.name)
        .env("TRICAST_VALIDATION", if validation { "1" } else { "0" })
        .output()
        .expect("run tricast");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    (out.status.success(), stderr)
}

fn luma(p: &image::Rgba<u8>) -> f64 {
    0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64
}

#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn screenshot_holds_the_shaded_surface_and_the_panel() {
    let d = display();
    let shot = out_dir().join("sphere.png");
    let _ = std::fs::remove_file(&shot);
    let (ok, stderr) = view(
        &d,
        &[
            "tests/data/analytic_sphere_64.nii.gz",
            "--frames",
            "8",
            "--orbit",
            "4",
            "--size",
            "900x600",
            "--screenshot",
            shot.to_str().unwrap(),
        ],
    );
    assert!(ok, "tricast view failed:\n{stderr}");
    assert!(!stderr.contains("validation error"), "{stderr}");
    // The smooth field (the viewer's default) was swapped in before the frames were counted.
    let img = image::open(&shot).expect("screenshot").to_rgba8();
    assert_eq!((img.width(), img.height()), (900, 600));

    // The panel on the left: egui's dark panel with light text on it.
    let panel: Vec<f64> = (0..250)
        .flat_map(|x| (0..600).map(move |y| (x, y)))
        .map(|(x, y)| luma(img.get_pixel(x, y)))
        .collect();
    let dark = panel.iter().filter(|&&l| l < 60.0).count() as f64 / panel.len() as f64;
    let text = panel.iter().filter(|&&l| l > 140.0).count() as f64 / panel.len() as f64;
    assert!(dark > 0.6, "panel not dark: {dark}");
    assert!(text > 0.01, "no text on the panel: {text}");

    // The view on the right: a shaded surface over the background, with a range of shades.
    let bg = img.get_pixel(img.width() - 2, 2);
    let view: Vec<&image::Rgba<u8>> = (400..900)
        .flat_map(|x| (0..600).map(move |y| (x, y)))
        .map(|(x, y)| img.get_pixel(x, y))
        .collect();
    let surface: Vec<f64> = view
        .iter()
        .filter(|p| (luma(p) - luma(bg)).abs() > 30.0)
        .map(|p| luma(p))
        .collect();
    let share = surface.len() as f64 / view.len() as f64;
    assert!(share > 0.2, "too little surface on screen: {share}");
    let mean = surface.iter().sum::<f64>() / surface.len() as f64;
    let sd =
        (surface.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / surface.len() as f64).sqrt();
    assert!(sd > 15.0, "surface is flat, not shaded: sd {sd}");
    assert!(stderr.contains("last frame: full"), "{stderr}");
    // Each pass's own time: the cast takes a good share of a full frame and the shade pass
    // some (they used to land one pass late in the window's context: 0.0 ms for the cast,
    // the whole frame for the shade pass), and they add up to the frame's GPU time.
    let line = stderr
        .lines()
        .find(|l| l.starts_with("last frame:"))
        .expect("last frame line");
    let number_after = |key: &str| -> f64 {
        let rest = &line[line.find(key).unwrap_or_else(|| panic!("{key} in {line}")) + key.len()..];
        rest.trim_start()
            .split(' ')
            .next()
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("a number after {key} in {line}"))
    };
    let total = number_after("GPU");
    let cast = number_after("pass 1 (cast)");
    let shade = number_after("pass 2c (shade)");
    let passes = cast + number_after("pass 2a (fill)") + number_after("pass 2b (re-cast)") + shade;
    assert!(cast > 0.2 * total && shade > 0.0, "{line}");
    assert!((passes - total).abs() <= 0.05 + 1e-3 * total, "{line}");
}

/// Clipping planes from the command line reach the renderer and the panel: one keeping the
/// half-space z ≤ −1000 leaves only the background.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn clipping_planes_cut_the_view() {
    let d = display();
    let surface_share = |clip: &str| -> f64 {
        let shot = out_dir().join(format!("clip{}.png", clip.len()));
        let _ = std::fs::remove_file(&shot);
        let mut args = vec![
            "tests/data/analytic_sphere_64.nii.gz",
            "--field",
            "gray",
            "--frames",
            "3",
            "--size",
            "900x600",
            "--screenshot",
            shot.to_str().unwrap(),
        ];
        if !clip.is_empty() {
            args.extend(["--clip", clip]);
        }
        let (ok, stderr) = view(&d, &args);
        assert!(ok, "tricast view failed:\n{stderr}");
        let img = image::open(&shot).expect("screenshot").to_rgba8();
        let bg = *img.get_pixel(img.width() - 2, 2);
        let view: Vec<image::Rgba<u8>> = (400..900)
            .flat_map(|x| (0..600).map(move |y| (x, y)))
            .map(|(x, y)| *img.get_pixel(x, y))
            .collect();
        view.iter()
            .filter(|p| (luma(p) - luma(&bg)).abs() > 3.0)
            .count() as f64
            / view.len() as f64
    };
    let whole = surface_share("");
    let nothing = surface_share("0,0,1,-1000");
    assert!(whole > 0.2, "{whole}");
    assert_eq!(nothing, 0.0);
}

#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn window_survives_resizes_tiny_sizes_and_minimizing() {
    let d = display();
    let shot = out_dir().join("exercise.png");
    let _ = std::fs::remove_file(&shot);
    let (ok, stderr) = view(
        &d,
        &[
            "assets/bunny_64.nii.gz",
            "--field",
            "gray",
            "--frames",
            "26",
            "--orbit",
            "7",
            "--size",
            "640x420",
            "--exercise-window",
            "--screenshot",
            shot.to_str().unwrap(),
        ],
    );
    assert!(ok, "tricast view failed:\n{stderr}");
    assert!(!stderr.contains("validation error"), "{stderr}");
    assert!(image::open(&shot).is_ok(), "no screenshot");
}

#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn memory_stays_flat_over_many_frames() {
    // Without the validation layer (it keeps its own per-submission records); the other tests
    // run with it. Every frame moves the camera, so each is a new render with new parameters.
    let d = display();
    let (ok, stderr) = view_with(
        &d,
        &[
            "tests/data/analytic_sphere_64.nii.gz",
            "--field",
            "gray",
            "--frames",
            "400",
            "--orbit",
            "1",
            "--size",
            "420x260",
        ],
        false,
    );
    assert!(ok, "tricast view failed:\n{stderr}");
    // "memory: A MiB resident after 40 frames, B MiB after 400"
    let line = stderr
        .lines()
        .find(|l| l.starts_with("memory:"))
        .unwrap_or_else(|| panic!("no memory line:\n{stderr}"));
    let mib: Vec<f64> = line
        .split_whitespace()
        .filter_map(|w| w.parse::<f64>().ok())
        .collect();
    let (early, late) = (mib[0], mib[2]);
    assert!(
        late - early < 16.0,
        "resident memory grew from {early} to {late} MiB over 360 frames: {line}"
    );
}

#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn a_broken_file_is_a_clear_error_not_a_hang() {
    let d = display();
    let bad = out_dir().join("broken.nii");
    std::fs::write(&bad, b"not a nifti file at all").unwrap();
    let t = Instant::now();
    let (ok, stderr) = view(&d, &[bad.to_str().unwrap(), "--frames", "3"]);
    assert!(!ok, "a broken file must fail");
    assert!(stderr.contains("tricast: error:"), "{stderr}");
    assert!(t.elapsed() < Duration::from_secs(60));
}

/// A label volume as NumPy (`u8`, C order read as `[z][y][x]`): label 1 a shell (radius 7 to
/// 14 voxels), label 2 the ball inside it.
fn write_shell_and_core(path: &Path) {
    const N: usize = 36;
    let centre = 17.6;
    let mut data = Vec::with_capacity(N * N * N);
    for z in 0..N {
        for y in 0..N {
            for x in 0..N {
                let d = |a: usize| a as f64 - centre;
                let r = (d(x).powi(2) + d(y).powi(2) + d(z).powi(2)).sqrt();
                data.push(if r < 7.0 {
                    2u8
                } else if r <= 14.0 {
                    1
                } else {
                    0
                });
            }
        }
    }
    let mut header =
        format!("{{'descr': '|u1', 'fortran_order': False, 'shape': ({N}, {N}, {N}), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(&data);
    std::fs::write(path, bytes).expect("write the label volume");
}

/// Translucent labels in the viewer (`--opacity`): the centre of a 0.3-opacity shell around
/// an opaque core shows 0.3 of the shell's colour over 0.7 of the core's, each as drawn
/// alone (the shell opaque; the shell hidden), and every label translucent (no opaque
/// surface) still draws. The panel reports the compositing time.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn translucent_labels_show_the_label_inside() {
    let d = display();
    let volume = out_dir().join("shell_and_core.npy");
    write_shell_and_core(&volume);
    let centre_colour_on = |opacity: &str, name: &str, on: &str| -> ([f64; 3], String) {
        let shot = out_dir().join(format!("translucent_{name}_{on}.png"));
        let _ = std::fs::remove_file(&shot);
        let mut args = vec![
            volume.to_str().unwrap(),
            "--labels",
            "1,2",
            "--field",
            "gray",
            "--frames",
            "2",
            "--size",
            "900x600",
            "--screenshot",
            shot.to_str().unwrap(),
        ];
        if !opacity.is_empty() {
            args.extend(["--opacity", opacity, "--translucent-on", on]);
        }
        let (ok, stderr) = view(&d, &args);
        assert!(ok, "tricast view failed:\n{stderr}");
        assert!(!stderr.contains("validation error"), "{stderr}");
        let img = image::open(&shot).expect("screenshot").to_rgba8();
        // The middle of the view (right of the panel, whose width follows its text: the view's
        // width is the last frame's): the mean of a 7×7 patch.
        let view_width: u32 = stderr
            .lines()
            .find_map(|l| l.strip_prefix("last frame: full at "))
            .and_then(|rest| rest.split('x').next())
            .and_then(|w| w.parse().ok())
            .unwrap_or_else(|| panic!("no full last frame reported:\n{stderr}"));
        let (cx, cy) = (900 - view_width / 2, 300);
        let mut sum = [0.0; 3];
        for y in cy - 3..=cy + 3 {
            for x in cx - 3..=cx + 3 {
                let p = img.get_pixel(x, y);
                for c in 0..3 {
                    sum[c] += p[c] as f64 / 49.0;
                }
            }
        }
        (sum, stderr)
    };
    let centre_colour = |opacity: &str, name: &str| centre_colour_on(opacity, name, "cpu");
    let (shell, _) = centre_colour("", "opaque");
    let (core, _) = centre_colour("1=0", "hidden");
    let (blend, stderr) = centre_colour("1=0.3", "shell");
    assert!(
        stderr.contains("translucent (cpu)"),
        "no compositing time reported:\n{stderr}"
    );
    let far: f64 = (0..3)
        .map(|c| (shell[c] - core[c]).abs())
        .fold(0.0, f64::max);
    assert!(far > 40.0, "the two labels look alike: {shell:?} {core:?}");
    for c in 0..3 {
        let want = 0.3 * shell[c] + 0.7 * core[c];
        assert!(
            (blend[c] - want).abs() <= 6.0,
            "channel {c}: {:.1}, want 0.3·{:.1} + 0.7·{:.1} = {want:.1}",
            blend[c],
            shell[c],
            core[c]
        );
    }
    // Every label translucent: the background behind both shows through, the core in it.
    let (both, _) = centre_colour("0.5", "both");
    let differs = (0..3).any(|c| (both[c] - blend[c]).abs() > 10.0);
    assert!(differs, "{both:?} vs {blend:?}");
    // The same drawn by the renderer's own passes (the default on a GPU).
    for (opacity, name, cpu) in [("1=0.3", "shell", blend), ("0.5", "both", both)] {
        let (gpu, stderr) = centre_colour_on(opacity, name, "gpu");
        assert!(
            stderr.contains("pass 3 (translucent layers)") && stderr.contains("drawn by the GPU"),
            "{name}: the GPU did not draw the layers:\n{stderr}"
        );
        for c in 0..3 {
            assert!(
                (gpu[c] - cpu[c]).abs() <= 3.0,
                "{name}, channel {c}: {:.1} on the GPU, {:.1} on the CPU",
                gpu[c],
                cpu[c]
            );
        }
    }
}

/// While the fields are made the window shows only the panel's progress: it is redrawn about
/// ten times a second, not as fast as it can be (egui asks for a repaint after every redraw;
/// followed, the window was drawn 60+ times a second for as long as the job ran, taking a
/// large share of the cores from it), and not while it waits for a render or a composite.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn the_window_is_not_redrawn_without_need_while_the_fields_are_made() {
    let d = display();
    let atlas = ["tests/data/dk_atlas_labels_1mm.nii.gz", "--labels", "all"];
    let rest = ["--frames", "1", "--size", "600x400"];
    // Every label opaque; then the cortex translucent, whose layers over the gray preview are
    // composited at seconds a frame while the smooth fields are made: the window waits for each
    // composite rather than redrawing as fast as it can.
    let translucent = ["--opacity", "0.18", "--opacity", "35-41=1,76-83=1"];
    for extra in [&[][..], &translucent[..]] {
        let args: Vec<&str> = atlas.iter().chain(extra).chain(&rest).copied().collect();
        let (ok, stderr) = view(&d, &args);
        assert!(ok, "tricast view failed:\n{stderr}");
        let line = stderr
            .lines()
            .find(|l| l.contains("window frames in"))
            .unwrap_or_else(|| panic!("no report of the frames:\n{stderr}"));
        let words: Vec<&str> = line.split_whitespace().collect();
        let frames: f64 = words[0].parse().expect("frames");
        let secs: f64 = words[4].parse().expect("seconds");
        assert!(secs > 1.0, "{line}");
        // Ten a second, and the first half second after the start drawn at full speed.
        assert!(frames <= 12.0 * secs + 60.0, "{extra:?}: {line}");
    }
}
