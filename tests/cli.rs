//! The `tricast` binary end to end: output files, one-line errors (never a panic), and the
//! tables of `info`, `accuracy` and `bench`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn data(rel: &str) -> String {
    root().join(rel).to_string_lossy().into_owned()
}

/// A fresh, empty scratch directory unique to this process and test; removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Scratch {
        let d = std::env::temp_dir().join(format!("tricast_cli_{}_{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("create scratch dir");
        Scratch(d)
    }
    fn path(&self, file: &str) -> PathBuf {
        self.0.join(file)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn tricast<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tricast"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run tricast")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[track_caller]
fn expect_success(out: &Output) -> String {
    assert!(
        out.status.success(),
        "tricast failed ({}): {}",
        out.status,
        text(&out.stderr)
    );
    text(&out.stdout)
}

/// A failure: non-zero exit, no panic, and exactly one stderr line `tricast: error: …` that
/// names `file` when given.
#[track_caller]
fn expect_one_line_error(out: &Output, file: Option<&str>) {
    let err = text(&out.stderr);
    assert!(!out.status.success(), "expected a failure, stderr: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "expected one stderr line, got: {err}");
    assert!(lines[0].starts_with("tricast: error:"), "{err}");
    if let Some(f) = file {
        assert!(lines[0].contains(f), "error does not name {f}: {err}");
    }
}

/// Decode a PNG and check its size and that it is not one flat colour.
#[track_caller]
fn check_png(path: &Path, w: u32, h: u32) {
    let img = image::open(path).expect("decode PNG").to_rgba8();
    assert_eq!(img.dimensions(), (w, h));
    let first = img.get_pixel(0, 0);
    assert!(img.pixels().any(|p| p != first), "image is one colour");
}

#[test]
fn render_default_volume_writes_png() {
    let s = Scratch::new("render_default");
    let png = s.path("out.png");
    // The CPU backend: these tests must not need a Vulkan device (tests/gpu/ covers the GPU).
    let out = tricast(&[
        "render".as_ref(),
        "--backend".as_ref(),
        "cpu".as_ref(),
        "--size".as_ref(),
        "80x60".as_ref(),
        "-o".as_ref(),
        png.as_os_str(),
    ]);
    expect_success(&out);
    check_png(&png, 80, 60);
}

#[test]
fn render_writes_png_and_gbuffer() {
    let s = Scratch::new("render_gbuffer");
    let (png, npy) = (s.path("sphere.png"), s.path("sphere.npy"));
    let out = tricast(&[
        "render".as_ref(),
        data("tests/data/analytic_sphere_64.nii.gz").as_ref(),
        "--backend".as_ref(),
        "cpu".as_ref(),
        "--size".as_ref(),
        "48x32".as_ref(),
        "-o".as_ref(),
        png.as_os_str(),
        "--gbuffer".as_ref(),
        npy.as_os_str(),
    ]);
    expect_success(&out);
    check_png(&png, 48, 32);
    let b = std::fs::read(&npy).expect("read G-buffer");
    assert_eq!(&b[..6], b"\x93NUMPY");
    let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
    let header = text(&b[10..10 + hl]);
    assert!(header.contains("'shape': (32, 48, 8)"), "{header}");
    assert_eq!(b.len(), 10 + hl + 32 * 48 * 8 * 4);
}

#[test]
fn bad_inputs_give_one_line_errors() {
    let s = Scratch::new("bad_inputs");
    let png = s.path("never.png");
    let png = png.to_string_lossy();
    // A .nii.gz cut short inside the gzip stream.
    let bunny = std::fs::read(root().join("assets/bunny_64.nii.gz")).expect("read bunny");
    let truncated = s.path("truncated.nii.gz");
    std::fs::write(&truncated, &bunny[..bunny.len() / 2]).expect("write truncated file");
    let truncated = truncated.to_string_lossy().into_owned();
    // A valid NIfTI under a name with an unknown extension.
    let unknown = s.path("sphere.vtk");
    std::fs::copy(
        root().join("tests/data/analytic_sphere_64.nii.gz"),
        &unknown,
    )
    .expect("copy");
    let unknown = unknown.to_string_lossy().into_owned();
    let missing = s.path("missing.nii.gz").to_string_lossy().into_owned();
    let sphere = data("tests/data/analytic_sphere_64.nii.gz");

    let cases: [(&[&str], &str); 4] = [
        (&["render", &missing, "-o", &png], &missing),
        (&["render", &truncated, "-o", &png], &truncated),
        (&["render", &sphere, "--label", "200", "-o", &png], &sphere),
        (&["render", &unknown, "-o", &png], &unknown),
    ];
    for (args, file) in cases {
        expect_one_line_error(&tricast(args), Some(file));
    }
    for cmd in ["info", "bench"] {
        expect_one_line_error(&tricast(&[cmd, &truncated]), Some(&truncated));
    }
    assert!(!s.path("never.png").exists(), "no output on failure");
}

#[test]
fn bad_size_fails_without_panic() {
    let s = Scratch::new("bad_size");
    let png = s.path("never.png");
    let out = tricast(&[
        "render".as_ref(),
        "--size".as_ref(),
        "0x5".as_ref(),
        "-o".as_ref(),
        png.as_os_str(),
    ]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(!err.contains("panicked") && err.contains("0x5"), "{err}");
    assert!(!png.exists());
}

#[test]
fn bad_size_gives_one_line_error() {
    let s = Scratch::new("bad_size_line");
    let png = s.path("never.png");
    let out = tricast(&[
        "render".as_ref(),
        "--size".as_ref(),
        "0x5".as_ref(),
        "-o".as_ref(),
        png.as_os_str(),
    ]);
    expect_one_line_error(&out, None);
}

#[test]
fn info_lists_the_atlas_labels() {
    let out = expect_success(&tricast(&[
        "info",
        &data("tests/data/dk_atlas_labels_1mm.nii.gz"),
    ]));
    assert!(out.contains("(83 nonzero)"), "{out}");
    // The listing itself: `value: voxels` pairs between `labels:` and `mask rule:`.
    let block: String = out
        .lines()
        .skip_while(|l| !l.starts_with("labels:"))
        .skip(1)
        .take_while(|l| !l.starts_with("mask rule:"))
        .collect::<Vec<_>>()
        .join(" ");
    let labels: Vec<u32> = block
        .split_whitespace()
        .filter_map(|t| t.strip_suffix(':')?.parse().ok())
        .filter(|&v| v != 0)
        .collect();
    assert_eq!(labels, (1..=83).collect::<Vec<u32>>(), "{out}");
}

#[test]
fn accuracy_prints_a_table() {
    let out = expect_success(&tricast(&["accuracy", "--size", "60"]));
    let rows: Vec<&str> = out.lines().filter(|l| l.starts_with('|')).collect();
    assert!(rows.len() >= 3, "{out}");
    assert!(rows[1].starts_with("|---"), "{out}");
    for shape in ["analytic_sphere_64", "analytic_torus_64"] {
        assert!(
            rows.iter().any(|r| r.contains(shape)),
            "no row for {shape}: {out}"
        );
    }
}

/// The cells (trimmed, the empty ones at the ends kept) of the table rows of `text` that start
/// with `start`.
fn table_rows<'t>(text: &'t str, start: &str) -> Vec<Vec<&'t str>> {
    text.lines()
        .filter(|l| l.starts_with(start))
        .map(|l| l.split('|').map(str::trim).collect())
        .collect()
}

#[test]
fn accuracy_by_curvature_prints_where_the_surface_goes() {
    // The shared sphere (radius 10.3): one bin, holding 2 / 10.3, and the surface in place.
    let out = expect_success(&tricast(&[
        "accuracy",
        &data("tests/data/analytic_sphere_64.nii.gz"),
        "--size",
        "10",
        "--no-thin",
        "--by-curvature",
    ]));
    let table = out
        .split("by the true mean curvature")
        .nth(1)
        .unwrap_or_else(|| panic!("no curvature table: {out}"));
    let rows = table_rows(table, "| analytic_sphere_64");
    assert_eq!(rows.len(), 1, "{table}");
    assert_eq!(rows[0][2], "0.1 … 0.2", "{table}");
    let points: usize = rows[0][3].parse().expect("points");
    let mean: f64 = rows[0][4].parse().expect("mean");
    assert!(points >= 3900 && mean.abs() < 0.02, "{table}");
}

#[test]
fn bench_prints_every_mode() {
    let out = expect_success(&tricast(&[
        "bench",
        &data("tests/data/analytic_sphere_64.nii.gz"),
        "--size",
        "64x48",
        "--frames",
        "2",
        "--backend",
        "cpu",
    ]));
    let rows: Vec<&str> = out.lines().filter(|l| l.starts_with('|')).collect();
    assert!(
        rows[0].contains("ms/frame") && rows[0].contains("Mrays/s"),
        "{out}"
    );
    for mode in ["step", "full", "hit-interp", "hit-interp-edges", "coarse3"] {
        let prefix = format!("| cpu | 64x48 | {mode} |");
        assert!(
            rows.iter().any(|r| r.starts_with(&prefix)),
            "no row for {mode}: {out}"
        );
    }
    assert_eq!(rows.len(), 2 + 5, "{out}");
    assert!(out.contains("machine:") && out.contains("camera"), "{out}");
}

/// Without a Vulkan driver the GPU backend names the package to install, and the CPU backend
/// still renders.
#[test]
fn no_vulkan_driver_gives_a_clear_error() {
    let dir = std::env::temp_dir().join(format!("tricast-nodriver-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let png = dir.join("x.png");
    let run = |backend: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_tricast"))
            .args([
                "render",
                &data("tests/data/analytic_sphere_64.nii.gz"),
                "--size",
                "32x24",
                "--backend",
                backend,
                "-o",
            ])
            .arg(&png)
            .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
            .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
            .output()
            .expect("run tricast")
    };
    let gpu = run("gpu");
    let stderr = String::from_utf8_lossy(&gpu.stderr);
    assert!(!gpu.status.success());
    assert!(
        stderr.contains("mesa-vulkan-drivers") && stderr.contains("--backend cpu"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"));
    let cpu = run("cpu");
    assert!(
        cpu.status.success(),
        "{}",
        String::from_utf8_lossy(&cpu.stderr)
    );
    assert!(png.exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_preprocess_prints_a_row_per_field_with_its_stages() {
    let out = tricast(&[
        "bench-preprocess",
        &data("tests/data/analytic_sphere_64.nii.gz"),
        "--runs",
        "2",
        "--field",
        "gray,smooth",
    ]);
    let stdout = expect_success(&out);
    let rows = table_rows(&stdout, "| analytic_sphere_64");
    assert_eq!(rows.len(), 2, "{stdout}");
    for (row, field) in rows.iter().zip(["gray", "smooth"]) {
        // | name | dims | surface | field | median | fastest | peak | stages |
        assert_eq!(row[2], "64×64×64", "{stdout}");
        assert_eq!(row[4], field, "{stdout}");
        let median: f64 = row[5].parse().expect("median seconds");
        let fastest: f64 = row[6].parse().expect("fastest seconds");
        assert!(fastest > 0.0 && fastest <= median, "{stdout}");
        assert!(row[8].contains("distance sweeps"), "{stdout}");
    }
    let last = format!(
        "smooth field: solve {0}/{0}",
        tricast::field::smooth::DEFAULT_ROUNDS + 1
    );
    assert!(rows[1][8].contains(&last), "{stdout}");
    // A bad field name is one line and exit status 2.
    let out = tricast(&["bench-preprocess", "--field", "grey"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("unknown field 'grey'"));
}

#[test]
fn turntables_write_gifs_and_frame_patterns() {
    use image::AnimationDecoder;
    let s = Scratch::new("turntable");
    let bunny = data("assets/bunny_64.nii.gz");
    let common = |extra: &[&str], out: &Path| {
        let mut a: Vec<String> = vec![
            "render".into(),
            bunny.clone(),
            "--backend".into(),
            "cpu".into(),
            "--size".into(),
            "48x36".into(),
        ];
        a.extend(extra.iter().map(|e| e.to_string()));
        a.push("-o".into());
        a.push(out.to_string_lossy().into_owned());
        tricast(&a)
    };
    let single = s.path("single.png");
    expect_success(&common(&[], &single));
    let still = image::open(&single).expect("PNG").to_rgba8();
    // Frames: the first is the plain render, and a half turn shows another side.
    expect_success(&common(&["--turntable", "4"], &s.path("f_%02d.png")));
    let frames: Vec<_> = (0..4)
        .map(|i| {
            image::open(s.path(&format!("f_{i:02}.png")))
                .expect("frame")
                .to_rgba8()
        })
        .collect();
    assert!(!s.path("f_04.png").exists());
    assert_eq!(frames[0], still);
    assert_ne!(frames[2], frames[0]);
    // The GIF holds the same frames, up to its 256-colour palettes.
    let gif = s.path("spin.gif");
    expect_success(&common(&["--turntable", "4", "--fps", "10"], &gif));
    let file = std::io::BufReader::new(std::fs::File::open(&gif).expect("GIF"));
    let decoded = image::codecs::gif::GifDecoder::new(file)
        .expect("GIF header")
        .into_frames()
        .collect_frames()
        .expect("GIF frames");
    assert_eq!(decoded.len(), 4);
    for (f, png) in decoded.iter().zip(&frames) {
        assert_eq!(f.delay().numer_denom_ms(), (100, 1));
        let diff: f64 = f
            .buffer()
            .as_raw()
            .iter()
            .zip(png.as_raw())
            .map(|(&a, &b)| (a as f64 - b as f64).abs())
            .sum::<f64>()
            / png.as_raw().len() as f64;
        assert!(diff < 3.0, "mean difference {diff} of 255");
    }
    // Outputs that cannot hold an animation, and bad frame counts: one-line errors before
    // any preprocessing.
    for (extra, out, says) in [
        (&["--turntable", "4"][..], "spin.mp4", "ffmpeg"),
        (&["--turntable", "4"][..], "spin.png", "frames_%03d.png"),
        (&["--turntable", "4"][..], "f_%3d.png", "%0Nd"),
        (&["--turntable", "1"][..], "spin.gif", "2 to 3600 frames"),
        (
            &["--turntable", "4", "--fps", "0"][..],
            "spin2.gif",
            "--fps",
        ),
    ] {
        let out = common(extra, &s.path(out));
        expect_one_line_error(&out, None);
        assert!(text(&out.stderr).contains(says), "{}", text(&out.stderr));
    }
    assert!(!s.path("spin2.gif").exists());
}

#[test]
fn bad_clipping_planes_are_refused_before_the_preprocessing() {
    let s = Scratch::new("bad_clip");
    let png = s.path("never.png");
    for (args, says) in [
        (&["--clip", "1,0"][..], "NX,NY,NZ,D"),
        (&["--clip", "0,0,0,4"][..], "non-zero normal"),
        (&["--clip-box", "1,2,3"][..], "six numbers"),
        (&["--clip-box", "0,0,0,1,-1,1"][..], "X0 < X1"),
        (
            &["--clip", "1,0,0,1", "--clip-box", "0,0,0,1,1,1"][..],
            "7 clipping planes: at most 6",
        ),
    ] {
        let t = std::time::Instant::now();
        let mut a: Vec<String> = vec!["render".into()];
        a.extend(args.iter().map(|s| s.to_string()));
        a.extend(["-o".into(), png.to_string_lossy().into_owned()]);
        let out = tricast(&a);
        expect_one_line_error(&out, None);
        assert!(text(&out.stderr).contains(says), "{}", text(&out.stderr));
        assert!(
            t.elapsed().as_secs_f64() < 2.0,
            "refused only after the preprocessing"
        );
    }
    assert!(!png.exists());
}

#[test]
fn render_draws_translucent_labels_and_refuses_bad_opacities() {
    let dir = Scratch::new("opacity");
    let atlas = data("tests/data/dk_atlas_labels_1mm.nii.gz");
    let (opaque, translucent) = (dir.path("opaque.png"), dir.path("translucent.png"));
    let common = [
        atlas.as_str(),
        "--labels",
        "35,36,37",
        "--field",
        "gray",
        "--backend",
        "cpu",
        "--size",
        "64x64",
    ];
    let run = |out: &Path, extra: &[&str]| {
        let mut args = vec!["render"];
        args.extend(common);
        args.extend(extra);
        args.extend(["-o", out.to_str().expect("path")]);
        tricast(&args)
    };
    expect_success(&run(&opaque, &[]));
    let out = run(&translucent, &["--opacity", "37=0.4"]);
    expect_success(&out);
    let err = text(&out.stderr);
    assert!(err.contains("translucent: 1 label (37)"), "{err}");
    assert!(err.contains("translucent (cpu)"), "{err}");
    check_png(&translucent, 64, 64);
    let (a, b) = (
        image::open(&opaque).expect("png").to_rgba8(),
        image::open(&translucent).expect("png").to_rgba8(),
    );
    assert_ne!(a, b, "the translucent label changes the picture");
    for bad in [
        vec!["--opacity", "2"],
        vec!["--opacity", "37=x"],
        vec!["--opacity", "5=0.3"],
        vec!["--opacity", "0"],
    ] {
        expect_one_line_error(&run(&dir.path("bad.png"), &bad), None);
    }
    let out = tricast(&[
        "render",
        &atlas,
        "--opacity",
        "0.5",
        "--backend",
        "cpu",
        "-o",
        dir.path("nolabels.png").to_str().expect("path"),
    ]);
    expect_one_line_error(&out, None);
    assert!(text(&out.stderr).contains("needs --labels"));
    assert!(!dir.path("bad.png").exists() && !dir.path("nolabels.png").exists());
}
