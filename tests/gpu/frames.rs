//! Whole frames: the GPU against the CPU reference on the shared shapes and volumes, the G-buffer,
//! cameras inside and close up, the commands' device reports, refusals, pass times, bands of rows
//! and a device warmed before the field.

use super::*;
use std::process::Command;
use tricast::analysis::{frame_diff, HIT_TOLERANCE};
use tricast::cpu::CpuRenderer;
use tricast::gpu::WarmDevice;
use tricast::render::{Filter, Mode, NormalMethod, Renderer};

/// Every mode, both filters, the three fields and both normal methods agree with the reference.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn gpu_matches_cpu_on_the_analytic_shapes() {
    for file in [
        "tests/data/analytic_sphere_64.nii.gz",
        "tests/data/analytic_torus_64.nii.gz",
    ] {
        let smooth = FieldKind::Smooth {
            margin: tricast::field::smooth::DEFAULT_MARGIN,
        };
        for kind in [FieldKind::default(), FieldKind::Binary, smooth] {
            let field = field_of(file, kind);
            let mut g = gpu(&field);
            let cpu = CpuRenderer::new(field.clone());
            let to_index = field.world_to_index();
            for mode in Mode::ALL {
                for (filter, normals) in [
                    (Filter::Tricubic, NormalMethod::Gradient),
                    (Filter::Trilinear, NormalMethod::Image),
                ] {
                    let mut s = framed(&field, 96);
                    s.mode = mode;
                    s.filter = filter;
                    s.normals = normals;
                    let a = g.render(&s).expect("gpu frame");
                    let b = cpu.render(&s);
                    let d = frame_diff(&a, &b, &to_index);
                    assert!(
                        d.passes(),
                        "{file} {} {} {} {}: {d:?}",
                        kind.name(),
                        mode.name(),
                        filter.name(),
                        normals.name()
                    );
                    assert!(a.hit_count() > 1000);
                    // The same pixels are cast (the counters come from the shader); without
                    // interpolation there is no per-pixel decision to flip, so the mean holds too.
                    if mode == Mode::Full || mode == Mode::Step {
                        assert_eq!(a.stats.rays_cast, (96 * 96) as u64);
                        assert!(d.mean_hit_diff <= HIT_TOLERANCE, "{file}: {d:?}");
                    }
                }
            }
            assert_eq!(g.ctx.validation_errors(), 0);
        }
    }
}

/// The G-buffer from the GPU: world hit points on the true sphere and outward unit normals.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn gpu_gbuffer_is_in_world_coordinates() {
    let field = field_of("tests/data/analytic_sphere_64.nii.gz", FieldKind::default());
    let mut g = gpu(&field);
    let f = g.render(&framed(&field, 64)).expect("frame");
    let centre = glam::DVec3::new(32.17, 31.62, 32.41);
    let mut n = 0;
    for (h, nrm) in f.hits.iter().zip(&f.normals) {
        if let Some(h) = h {
            let r = h.point - centre;
            assert!((r.length() - 10.3).abs() < 0.5, "{}", r.length());
            assert!((nrm.length() - 1.0).abs() < 1e-3);
            assert!(nrm.dot(r.normalize()) > 0.8);
            n += 1;
        }
    }
    assert!(n > 500);
}

/// A camera inside the volume (fly-through) and a mask touching the border.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn gpu_eye_inside_and_border_mask() {
    let field = field_of("tests/data/analytic_torus_64.nii.gz", FieldKind::default());
    let mut g = gpu(&field);
    let cpu = CpuRenderer::new(field.clone());
    // In the hole of the torus, looking at the tube.
    let cam = Camera {
        eye: glam::DVec3::new(32.2, 31.8, 32.4),
        target: glam::DVec3::new(50.6, 31.8, 32.4),
        up: glam::DVec3::Z,
        fov_y_deg: 60.0,
    };
    let s = RenderSettings::new(64, 48, cam);
    let (a, b) = (g.render(&s).expect("frame"), cpu.render(&s));
    assert!(frame_diff(&a, &b, &field.world_to_index()).passes());
    assert!(a.hit_count() > 64 * 48 / 2);
    // The atlas touches the volume border (z = 0).
    let field = field_of("tests/data/dk_atlas_labels_1mm.nii.gz", FieldKind::Binary);
    let mut g = gpu(&field);
    let cpu = CpuRenderer::new(field.clone());
    let (lo, hi) = field.inside_bounds_world().expect("inside");
    let below = Camera::framing_from(lo, hi, 1.0, -glam::DVec3::Z, glam::DVec3::Y, 30.0);
    let s = RenderSettings::new(64, 64, below);
    let (a, b) = (g.render(&s).expect("frame"), cpu.render(&s));
    assert!(frame_diff(&a, &b, &field.world_to_index()).passes());
    assert!(a.hit_count() > 1000);
    assert_eq!(g.ctx.validation_errors(), 0);
}

/// Flying up to the surface: with the eye a twentieth of a voxel outside it, and just inside
/// the object, every pixel still hits (no near plane clips anything) and the GPU agrees with
/// the reference.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn gpu_close_up_a_hair_from_the_surface() {
    let field = field_of("tests/data/analytic_sphere_64.nii.gz", FieldKind::default());
    let mut g = gpu(&field);
    let cpu = CpuRenderer::new(field.clone());
    let (lo, hi) = field.inside_bounds_world().expect("inside");
    let centre = (lo + hi) * 0.5;
    // Where the surface is along +x: one ray from far out.
    let far = Camera {
        eye: centre + glam::DVec3::X * 60.0,
        target: centre,
        up: glam::DVec3::Z,
        fov_y_deg: 1.0,
    };
    let probe = cpu.render(&RenderSettings::new(1, 1, far));
    let surface = probe.hits[0].expect("the probe ray hits").point;
    for (offset, what) in [(0.05, "outside"), (-0.3, "inside")] {
        let eye = surface + glam::DVec3::X * offset;
        let cam = Camera {
            eye,
            target: eye - glam::DVec3::X,
            up: glam::DVec3::Z,
            fov_y_deg: 60.0,
        };
        let mut s = RenderSettings::new(48, 48, cam);
        if offset < 0.0 {
            // From inside, look outwards.
            s.camera.target = eye + glam::DVec3::X;
        }
        let (a, b) = (g.render(&s).expect("frame"), cpu.render(&s));
        let d = frame_diff(&a, &b, &field.world_to_index());
        assert!(d.passes(), "{what}: {d:?}");
        assert_eq!(a.hit_count(), 48 * 48, "{what}: pixels without a hit");
        // The centre pixel's hit is right in front of the eye.
        let c = a.hits[24 * 48 + 24].expect("centre hit");
        assert!(c.t < 1.0, "{what}: centre hit {} away", c.t);
    }
    assert_eq!(g.ctx.validation_errors(), 0);
}

/// `tricast compare` on the shared volumes, every mode, on the default device with validation.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn compare_command_on_real_volumes() {
    let files = [
        "tests/data/analytic_sphere_64.nii.gz",
        "tests/data/analytic_torus_64.nii.gz",
        "assets/bunny_256.nii.gz",
        "tests/data/mni152_brain_mask_1mm.nii.gz",
    ];
    for file in files {
        for mode in Mode::ALL {
            let out = Command::new(env!("CARGO_BIN_EXE_tricast"))
                .args([
                    "compare",
                    &data(file).to_string_lossy(),
                    "--size",
                    "160x120",
                    "--mode",
                    mode.name(),
                ])
                .env("TRICAST_VALIDATION", "1")
                .output()
                .expect("run tricast");
            let stdout = String::from_utf8_lossy(&out.stdout);
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(
                out.status.success(),
                "{file} {}:\n{stdout}\n{stderr}",
                mode.name()
            );
            assert!(stdout.contains("agreement: ok"));
            assert!(!stderr.contains("validation"), "{stderr}");
        }
    }
}

/// The default render (no file) uses the GPU and says which device drew it.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn render_reports_device_and_pass_times() {
    let dir = std::env::temp_dir().join(format!("tricast-gpu-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let png = dir.join("default.png");
    let out = Command::new(env!("CARGO_BIN_EXE_tricast"))
        .args(["render", "-o", &png.to_string_lossy(), "--size", "120x90"])
        .env("TRICAST_VALIDATION", "1")
        .output()
        .expect("run tricast");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("device: "), "{stderr}");
    assert!(stderr.contains("pass 1 (cast)"), "{stderr}");
    let img = image::open(&png).expect("png").to_rgba8();
    assert_eq!(img.dimensions(), (120, 90));
    std::fs::remove_dir_all(&dir).ok();
}

/// A memory budget or a binding too small for a single brick is refused with a clear message
/// before anything is uploaded.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn too_large_for_the_device_is_refused() {
    let field = field_of("tests/data/analytic_sphere_64.nii.gz", FieldKind::default());
    let layout = tricast::field::gpu_layout::BrickLayout::new(&field);
    for (budget, binding) in [(Some(1000), None), (None, Some(1000))] {
        let mut ctx = context_with_binding_limit(binding);
        if let Some(b) = budget {
            ctx.info.memory_budget = b;
        }
        let err = match GpuRenderer::with_layout(std::sync::Arc::new(ctx), &field, &layout) {
            Ok(_) => panic!("a budget of no brick must be refused"),
            Err(e) => e.to_string(),
        };
        assert!(err.contains("too large for the device"), "{err}");
    }
}

/// Each pass's GPU time is its own, on every frame (not only the first): the passes that ran
/// take time, and together they fit in the frame's wall time.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn pass_times_are_each_passs_own_on_every_frame() {
    let field = field_of("assets/bunny_64.nii.gz", FieldKind::default());
    let mut r = gpu(&field);
    for mode in [Mode::Full, Mode::HitInterpEdges] {
        let mut s = framed(&field, 240);
        s.mode = mode;
        for frame in 0..4 {
            let f = r.render(&s).expect("render");
            let ms = |name: &str| {
                f.timings
                    .iter()
                    .find(|(n, _)| n.starts_with(name))
                    .map(|t| t.1)
                    .unwrap_or_else(|| panic!("no {name} in {:?}", f.timings))
            };
            let passes = ms("pass 1") + ms("pass 2a") + ms("pass 2b") + ms("pass 2c");
            eprintln!("{mode:?} frame {frame}: {:?}", f.timings);
            assert!(
                ms("pass 1") > 0.1 && ms("pass 2c") > 0.01,
                "{:?}",
                f.timings
            );
            if mode != Mode::Full {
                assert!(ms("pass 2a") > 0.001, "{:?}", f.timings);
            }
            assert!(passes <= ms("frame") * 1.05, "{:?}", f.timings);
        }
    }
}

/// A frame drawn in bands of rows (`RenderSettings::rows`, as `tricast.dask.render` draws it on
/// its workers): each band, drawn with `ROWS_HALO` rows more on each side, is the whole frame's
/// bit for bit, in every mode and with both normal methods, on both backends and through a
/// brick pool; the rows not drawn are empty.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn a_frame_drawn_in_bands_of_rows_is_the_whole_frame() {
    use tricast::field::gpu_layout::BrickLayout;
    use tricast::render::{background, ROWS_HALO};
    let field = field_of("tests/data/analytic_torus_64.nii.gz", FieldKind::default());
    let layout = BrickLayout::new(&field);
    let mut whole = gpu(&field);
    let mut ctx = context_with_binding_limit(None);
    ctx.info.memory_budget = 160 << 10;
    let mut pooled =
        GpuRenderer::with_layout(std::sync::Arc::new(ctx), &field, &layout).expect("renderer");
    assert!(pooled.pool().is_some());
    let mut cpu = CpuRenderer::new(field.clone());
    let (w, h) = (90, 84);
    for mode in Mode::ALL {
        for normals in [NormalMethod::Gradient, NormalMethod::Image] {
            let mut s = framed(&field, w);
            (s.height, s.mode, s.normals) = (h, mode, normals);
            let renderers: [&mut dyn Renderer; 3] = [&mut whole, &mut pooled, &mut cpu];
            for r in renderers {
                let all = r.render(&s).expect("frame");
                assert!(all.hit_count() > 500);
                for (a, b) in [(0usize, 30usize), (30, 57), (57, h)] {
                    let mut band = s.clone();
                    band.rows = Some((a.saturating_sub(ROWS_HALO), b + ROWS_HALO));
                    let part = r.render(&band).expect("band");
                    let what = format!(
                        "{} {} {} rows {a}..{b}",
                        r.name(),
                        mode.name(),
                        normals.name()
                    );
                    for i in 0..w * h {
                        let y = i / w;
                        if (a..b).contains(&y) {
                            assert_eq!(all.rgba[i], part.rgba[i], "{what}: pixel {i}");
                            assert_eq!(all.normals[i], part.normals[i], "{what}: pixel {i}");
                            assert_eq!(
                                all.hits[i].map(|x| x.t),
                                part.hits[i].map(|x| x.t),
                                "{what}: pixel {i}"
                            );
                        } else if !(a.saturating_sub(ROWS_HALO)..b + ROWS_HALO).contains(&y) {
                            assert!(part.hits[i].is_none(), "{what}: pixel {i} not drawn");
                            assert_eq!(part.rgba[i], background(&s.shading), "{what}: pixel {i}");
                        }
                    }
                }
            }
        }
    }
    assert_eq!(whole.ctx.validation_errors(), 0);
    assert_eq!(pooled.ctx.validation_errors(), 0);
}

/// A device opened and a frame's pipelines compiled before the field exists (what `tricast
/// render` does while it preprocesses) draws the frames of a renderer made the usual way, bit
/// for bit: for the stages it compiled ahead (an interpolating mode: all four) and for those a
/// later frame compiles on first use (another mode and normal method).
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn a_device_warmed_while_the_field_is_made_draws_the_same_frames() {
    let opts = validating();
    let warming = WarmDevice::start(
        &opts,
        Mode::HitInterpEdges,
        Filter::Tricubic,
        NormalMethod::Gradient,
        false,
    );
    let field = field_of("tests/data/analytic_torus_64.nii.gz", FieldKind::default());
    let warm = warming
        .finish()
        .expect("a Vulkan device is required for GPU tests");
    let mut early = GpuRenderer::on_warm_device(warm, &field, None).expect("renderer");
    let mut usual = gpu(&field);
    for (mode, normals) in [
        (Mode::HitInterpEdges, NormalMethod::Gradient),
        (Mode::Full, NormalMethod::Image),
    ] {
        let mut s = framed(&field, 80);
        s.mode = mode;
        s.normals = normals;
        let (a, b) = (
            early.render(&s).expect("warm"),
            usual.render(&s).expect("usual"),
        );
        assert_eq!(a.rgba, b.rgba, "{mode:?}");
        assert!(a.hit_count() > 0, "{mode:?}");
    }
    // Dropped unused: its pipelines and device go without a frame.
    drop(
        WarmDevice::start(
            &opts,
            Mode::Full,
            Filter::Tricubic,
            NormalMethod::Gradient,
            true,
        )
        .finish(),
    );
}
