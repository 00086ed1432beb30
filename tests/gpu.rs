//! GPU tests: the Vulkan backend against the CPU reference, with the Khronos validation layer on
//! (a validation error fails the test). Without a Vulkan device these tests FAIL, unless they were
//! built with `TRICAST_SKIP_GPU=1` (build.rs): then they are ignored and counted as such.

use std::path::{Path, PathBuf};
use std::process::Command;
use tricast::analysis::{frame_diff, HIT_TOLERANCE};
use tricast::cpu::CpuRenderer;
use tricast::field::{Field, FieldKind};
use tricast::gpu::{GpuOptions, GpuRenderer, WarmDevice};
use tricast::render::{Camera, Filter, Mode, NormalMethod, RenderSettings, Renderer};
use tricast::volume::{self, MaskRule};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(name)
}

fn field_of(path: &str, kind: FieldKind) -> Field {
    let vol = volume::load(&data(path)).expect("load");
    Field::from_mask(&vol.mask(MaskRule::NonZero).expect("mask"), kind)
}

fn gpu(field: &Field) -> GpuRenderer {
    GpuRenderer::new(field, &GpuOptions { validation: true, ..GpuOptions::default() })
        .expect("a Vulkan device is required for GPU tests (set TRICAST_SKIP_GPU=1 to skip them explicitly)")
}

fn framed(field: &Field, size: usize) -> RenderSettings {
    let (lo, hi) = field.inside_bounds_world().expect("inside");
    RenderSettings::new(size, size, Camera::framing(lo, hi, 1.0))
}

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

/// Bricks beyond the memory budget: with a budget of 4 MiB (the bunny's gray field has 14.9
/// MiB of bricks) the frame is drawn tile by tile through a pool, and every mode draws the
/// image, normals and hits of the unlimited renderer bit for bit, with a clipping plane too,
/// and with labels (the atlas's label bricks go through the pool with the values).
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn bricks_beyond_the_memory_budget_draw_the_same_frames() {
    use tricast::field::gpu_layout::BrickLayout;
    let bunny = field_of("assets/bunny_256.nii.gz", FieldKind::default());
    let (atlas, labels) = atlas_with_labels("all");
    for (field, labels, budget) in [(&bunny, None, 4u64 << 20), (&atlas, Some(&labels), 4 << 20)] {
        let layout = BrickLayout::new(field);
        let renderer = |budget: Option<u64>| {
            let mut ctx = context_with_binding_limit(None);
            if let Some(b) = budget {
                ctx.info.memory_budget = b;
            }
            GpuRenderer::with_layout_and_labels(std::sync::Arc::new(ctx), field, &layout, labels)
                .expect("renderer")
        };
        let (mut whole, mut pooled) = (renderer(None), renderer(Some(budget)));
        assert_eq!(whole.pool(), None);
        let pool = pooled.pool().expect("a pool");
        assert!(
            pool.bytes as u64 <= budget && pool.slots < layout.slots() / 2,
            "{pool:?}"
        );
        for mode in Mode::ALL {
            // (filter, normals, a clipping plane through the middle, the eye in the middle)
            for (filter, normals, clip, within) in [
                (Filter::Tricubic, NormalMethod::Gradient, false, false),
                (Filter::Trilinear, NormalMethod::Image, false, false),
                (Filter::Tricubic, NormalMethod::Gradient, true, false),
                (Filter::Tricubic, NormalMethod::Gradient, false, true),
            ] {
                let mut s = framed(field, 96);
                (s.mode, s.filter, s.normals) = (mode, filter, normals);
                let (lo, hi) = field.inside_bounds_world().expect("inside");
                let c = (lo + hi) * 0.5;
                if clip {
                    s.clip =
                        vec![tricast::render::ClipPlane::new(glam::DVec3::X, c.x).expect("plane")];
                }
                if within {
                    // Bricks around and behind the eye: the tiles see only their front parts.
                    s.camera.eye = c;
                    s.camera.target = c + (hi - lo) * glam::DVec3::new(0.1, 0.5, 0.05);
                }
                let (a, b) = (
                    whole.render(&s).expect("frame"),
                    pooled.render(&s).expect("frame"),
                );
                let what = format!(
                    "{} {} {} clip {clip} eye within {within}",
                    mode.name(),
                    filter.name(),
                    normals.name()
                );
                assert!(a.hit_count() > 1000, "{what}");
                assert_eq!(a.stats.pool_tiles, 0, "{what}");
                // From within, the bricks in view may fit the pool in one tile.
                assert!(
                    b.stats.pool_tiles > usize::from(!within) as u64 && b.stats.bricks_streamed > 0,
                    "{what}: {:?}",
                    b.stats
                );
                assert_eq!(a.stats.rays_cast, b.stats.rays_cast, "{what}");
                let differ = (0..a.rgba.len())
                    .filter(|&i| {
                        a.rgba[i] != b.rgba[i]
                            || a.normals[i] != b.normals[i]
                            || a.hits[i].map(|h| h.t) != b.hits[i].map(|h| h.t)
                            || a.labels.get(i) != b.labels.get(i)
                    })
                    .count();
                assert_eq!(differ, 0, "{what}: {differ} pixels differ");
            }
        }
        assert_eq!(whole.ctx.validation_errors(), 0);
        assert_eq!(pooled.ctx.validation_errors(), 0);
    }
}

/// A validating context whose largest storage binding is `limit` bytes (the device's own when
/// `None` or when that is smaller).
fn context_with_binding_limit(limit: Option<u64>) -> tricast::gpu::GpuContext {
    let mut ctx = tricast::gpu::GpuContext::new(&GpuOptions {
        validation: true,
        ..GpuOptions::default()
    })
    .expect("a Vulkan device is required for GPU tests (set TRICAST_SKIP_GPU=1 to skip them explicitly)");
    if let Some(limit) = limit {
        let max = &mut ctx.info.max_storage_buffer_range;
        *max = (*max).min(limit);
    }
    ctx
}

/// Brick values beyond one binding: with the binding limit lowered so that the atlas's field
/// takes three of the four value bindings, every mode draws the image and the G-buffer of one
/// binding, bit for bit (validation on); lowered so that four bindings hold two thirds of the
/// bricks, the bricks go through a pool of four bindings, with the same frames.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn bricks_beyond_one_binding_draw_the_same_frames() {
    use tricast::field::gpu_layout::{BrickLayout, BRICK_WORDS};
    let field = field_of(
        "tests/data/dk_atlas_labels_1mm.nii.gz",
        FieldKind::default(),
    );
    let layout = BrickLayout::new(&field);
    let slot_bytes = (4 * BRICK_WORDS) as u64;
    let slots = (layout.values.len() / BRICK_WORDS) as u64;
    assert!(slots > 100, "{slots} slots");
    let limit = slots.div_ceil(3) * slot_bytes;
    let renderer = |limit: Option<u64>| {
        let ctx = std::sync::Arc::new(context_with_binding_limit(limit));
        GpuRenderer::with_layout(ctx, &field, &layout).expect("renderer")
    };
    // Beyond the four bindings (each a sixth of the slots): a pool of what they hold.
    let (mut one, mut parts, mut beyond) = (
        renderer(None),
        renderer(Some(limit)),
        renderer(Some(slots.div_ceil(6) * slot_bytes)),
    );
    assert_eq!(parts.pool(), None);
    let pool = beyond.pool().expect("a pool");
    assert_eq!(pool.slots as u64, 4 * slots.div_ceil(6));
    for mode in Mode::ALL {
        for (filter, normals) in [
            (Filter::Tricubic, NormalMethod::Gradient),
            (Filter::Trilinear, NormalMethod::Image),
        ] {
            let mut s = framed(&field, 96);
            (s.mode, s.filter, s.normals) = (mode, filter, normals);
            let a = one.render(&s).expect("frame");
            let what = format!("{} {} {}", mode.name(), filter.name(), normals.name());
            assert!(a.hit_count() > 1000, "{what}");
            for b in [
                parts.render(&s).expect("frame"),
                beyond.render(&s).expect("frame"),
            ] {
                let differ = (0..a.rgba.len())
                    .filter(|&i| {
                        a.rgba[i] != b.rgba[i]
                            || a.normals[i] != b.normals[i]
                            || a.hits[i].map(|h| h.t) != b.hits[i].map(|h| h.t)
                    })
                    .count();
                assert_eq!(differ, 0, "{what}: {differ} pixels differ");
            }
        }
    }
    for r in [&one, &parts, &beyond] {
        assert_eq!(r.ctx.validation_errors(), 0);
    }
}

/// Label maps: the atlas with every label, each coloured by its label; the GPU's label rule
/// (reading the label bricks) agrees with the CPU's (reading the dense map), so the colours
/// pass the compare thresholds in every mode, for both normal methods, with 8- and 16-bit label
/// packing.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn gpu_labels_match_cpu_on_the_atlas() {
    for set in ["all", "3,17"] {
        let (field, mut labels) = atlas_with_labels(set);
        if set == "3,17" {
            // Pad the palette past 255 entries: the 16-bit packing, same geometry and labels.
            labels.map.values.resize(300, 0);
            labels.colours.resize(300, [0.0; 3]);
        }
        let mut g = GpuRenderer::with_labels(
            &field,
            Some(&labels),
            &GpuOptions {
                validation: true,
                ..GpuOptions::default()
            },
        )
        .expect("a Vulkan device is required for GPU tests (set TRICAST_SKIP_GPU=1 to skip them explicitly)");
        let cpu = CpuRenderer::with_labels(field.clone(), Some(labels.clone()));
        let to_index = field.world_to_index();
        for mode in Mode::ALL {
            for normals in [NormalMethod::Gradient, NormalMethod::Image] {
                let mut s = framed(&field, 112);
                s.mode = mode;
                s.normals = normals;
                let a = g.render(&s).expect("gpu frame");
                let b = cpu.render(&s);
                let d = frame_diff(&a, &b, &to_index);
                let what = format!("--labels {set} {} {}: {d:?}", mode.name(), normals.name());
                assert!(d.passes(), "{what}");
                assert!(d.label_agreement.expect("labelled frames") > 0.99, "{what}");
                assert!(a.hit_count() > 1500, "{what}: {} hits", a.hit_count());
                let distinct: std::collections::BTreeSet<i64> =
                    a.labels.iter().copied().filter(|&l| l != 0).collect();
                if set == "all" {
                    assert!(distinct.len() >= 10, "{what}: {distinct:?}");
                } else {
                    assert_eq!(
                        distinct.into_iter().collect::<Vec<_>>(),
                        vec![3, 17],
                        "{what}"
                    );
                }
            }
        }
        assert_eq!(g.ctx.validation_errors(), 0);
    }
}

/// The atlas's field of the labels `set` (`all`, or a list), each label coloured by the default
/// palette.
fn atlas_with_labels(set: &str) -> (Field, tricast::field::FieldLabels) {
    use tricast::volume::{palette_for, LabelSet};
    let vol = volume::load(&data("tests/data/dk_atlas_labels_1mm.nii.gz")).expect("load");
    let map = vol
        .label_map(&set.parse::<LabelSet>().expect("set"))
        .expect("labels");
    let mask = map.mask(vol.affine);
    let field = Field::from_mask(&mask, FieldKind::default());
    let colours = palette_for(&map, None, [0.9, 0.9, 0.9]);
    let labels = tricast::field::FieldLabels::new(map, colours).expect("labels");
    (field, labels)
}

/// Label bricks beyond one binding: with the binding limit lowered so that the atlas's values
/// take three of the four value bindings, its label bricks (8 bits per index, a third of a value
/// slot each) outgrow one binding too and are cut with the values, slot for slot; the frames
/// and their labels equal those of one binding, bit for bit (validation on).
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn label_bricks_beyond_one_binding_draw_the_same_frames() {
    use tricast::field::gpu_layout::{BrickLayout, LabelBricks, BRICK_WORDS};
    let (field, labels) = atlas_with_labels("all");
    let layout = BrickLayout::new(&field);
    let slots = layout.slots() as u64;
    let limit = slots.div_ceil(3) * (4 * BRICK_WORDS) as u64;
    let label_bytes = LabelBricks::new(&layout, &labels).bytes() as u64;
    assert!(
        label_bytes > limit,
        "the labels ({label_bytes} bytes) must outgrow one binding of {limit}"
    );
    let renderer = |limit: Option<u64>| {
        let ctx = std::sync::Arc::new(context_with_binding_limit(limit));
        GpuRenderer::with_layout_and_labels(ctx, &field, &layout, Some(&labels)).expect("renderer")
    };
    let (mut one, mut parts) = (renderer(None), renderer(Some(limit)));
    for normals in [NormalMethod::Gradient, NormalMethod::Image] {
        let mut s = framed(&field, 96);
        s.normals = normals;
        let (a, b) = (
            one.render(&s).expect("frame"),
            parts.render(&s).expect("frame"),
        );
        assert!(a.hit_count() > 1000, "{}", normals.name());
        let named = a.labels.iter().filter(|&&l| l != 0).count();
        assert!(named > 1000, "{named} labelled pixels");
        assert!(
            a.rgba == b.rgba && a.labels == b.labels && a.normals == b.normals,
            "{}: the frames differ",
            normals.name()
        );
    }
    assert_eq!(one.ctx.validation_errors(), 0);
    assert_eq!(parts.ctx.validation_errors(), 0);
}

/// New label colours reach the GPU without a new upload: the recoloured frame equals the CPU
/// reference's with the same colours, and the geometry is unchanged.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn gpu_label_colours_change_without_a_new_upload() {
    let (field, labels) = atlas_with_labels("3,17");
    let mut g = GpuRenderer::with_labels(
        &field,
        Some(&labels),
        &GpuOptions {
            validation: true,
            ..GpuOptions::default()
        },
    )
    .expect("a Vulkan device is required for GPU tests (set TRICAST_SKIP_GPU=1 to skip them explicitly)");
    let mut cpu = CpuRenderer::with_labels(field.clone(), Some(labels.clone()));
    let s = framed(&field, 96);
    let before = g.render(&s).expect("gpu frame");
    let recoloured = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
    for r in [&mut g as &mut dyn Renderer, &mut cpu] {
        r.set_label_colours(&recoloured).expect("recolour");
    }
    let a = g.render(&s).expect("gpu frame");
    let b = Renderer::render(&mut cpu, &s).expect("cpu frame");
    let d = frame_diff(&a, &b, &field.world_to_index());
    assert!(d.passes(), "{d:?}");
    assert_eq!(a.hits, before.hits);
    assert_ne!(a.rgba, before.rgba);
    assert!(g.set_label_colours(&recoloured[..2]).is_err());
    assert_eq!(g.ctx.validation_errors(), 0);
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

/// A live edit writes only the bricks it rewrote into the buffers on the device and then draws
/// the frames of a renderer made afresh from the edited field, pixel for pixel (validation on).
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn a_live_edit_writes_only_its_bricks() {
    use tricast::field::edit::VoxelBox;
    use tricast::field::gpu_layout::BrickLayout;
    use tricast::field::{pad_mask, FieldLabels, PAD};
    use tricast::progress::NoProgress;
    use tricast::volume::{LabelSet, Volume, Voxels};
    // A ball of radius 40 (some 500 bricks near its surface); labelled, 20 where x ≥ 60 and
    // 10 elsewhere.
    let ball = |i: usize, j: usize, k: usize| {
        let d = [i, j, k].map(|x| x as f64 - 47.5);
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= 40.0 * 40.0
    };
    // An 8³ box on the side the camera sees (+x, −y, +z), across the surface: a bite out of
    // the plain ball; in the labelled one, painted 10 and all inside (the union grows, and the
    // colour changes where it was 20).
    let (lo, n) = ([66, 21, 66], 8);
    let in_box =
        |i: usize, j: usize, k: usize| [i, j, k].iter().zip(lo).all(|(&x, l)| x >= l && x < l + n);
    let label_volume = |edited: bool| {
        let mut v = vec![0u8; 96 * 96 * 96];
        for (at, x) in v.iter_mut().enumerate() {
            let (i, j, k) = (at % 96, (at / 96) % 96, at / 9216);
            *x = if edited && in_box(i, j, k) {
                10
            } else if ball(i, j, k) {
                if i >= 60 {
                    20
                } else {
                    10
                }
            } else {
                0
            };
        }
        let vol = Volume {
            dims: [96; 3],
            voxels: Voxels::U8(v),
            affine: glam::DMat4::IDENTITY,
            source: "two labels".into(),
        };
        let map = vol.label_map(&LabelSet::All).expect("labels");
        let mask = map.mask(glam::DMat4::IDENTITY);
        let colours = vec![[0.0; 3], [0.9, 0.2, 0.1], [0.1, 0.3, 0.9]];
        (mask, FieldLabels::new(map, colours).expect("palette"))
    };
    let slot_bytes = (4 * tricast::field::gpu_layout::BRICK_WORDS) as u64;
    for labelled in [false, true] {
        let (mask, edited, labels) = if labelled {
            let ((mask, before), (edited, after)) = (label_volume(false), label_volume(true));
            (mask, edited, Some((before, after)))
        } else {
            let mask = volume::Mask::from_fn([96; 3], glam::DMat4::IDENTITY, ball);
            let edited = volume::Mask::from_fn([96; 3], glam::DMat4::IDENTITY, |i, j, k| {
                ball(i, j, k) && !in_box(i, j, k)
            });
            (mask, edited, None)
        };
        let slots = BrickLayout::new(&Field::from_mask(&mask, FieldKind::default())).slots();
        // One binding, and the values (and the label bricks with them) cut into three.
        let cut = (slots as u64).div_ceil(3) * slot_bytes;
        for limit in [None, Some(cut)] {
            let what = format!("labelled {labelled}, limit {limit:?}");
            let mut field = Field::from_mask(&mask, FieldKind::default());
            let layout = BrickLayout::new(&field);
            let ctx = std::sync::Arc::new(context_with_binding_limit(limit));
            let mut g = GpuRenderer::with_layout_and_labels(
                ctx.clone(),
                &field,
                &layout,
                labels.as_ref().map(|l| &l.0),
            )
            .expect("renderer");
            g.keep_layout(layout);
            let s = framed(&field, 96);
            let before = g.render(&s).expect("frame");
            let changed = VoxelBox {
                lo: lo.map(|x| x + PAD),
                hi: lo.map(|x| x + n + PAD),
            };
            let moved = field
                .update_region(&pad_mask(&edited, PAD), changed, &NoProgress)
                .expect("no cancel");
            let after = labels.as_ref().map(|l| &l.1);
            Renderer::update_field(&mut g, &field, &moved, after).expect("edit");
            let written = g.last_edit_bricks.expect("written in place");
            assert!(
                written > 0 && written < slots / 2,
                "{written} of {slots} bricks ({what})"
            );
            let a = g.render(&s).expect("frame");
            let layout = BrickLayout::new(&field);
            let mut fresh =
                GpuRenderer::with_layout_and_labels(ctx.clone(), &field, &layout, after)
                    .expect("renderer");
            let b = fresh.render(&s).expect("frame");
            assert_ne!(a.rgba, before.rgba, "the edit shows ({what})");
            assert!(
                a.rgba == b.rgba && a.normals == b.normals && a.labels == b.labels,
                "edited = fresh ({what})"
            );
            assert_eq!(ctx.validation_errors(), 0);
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
    let opts = GpuOptions {
        validation: true,
        ..GpuOptions::default()
    };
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
