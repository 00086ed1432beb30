//! Bricks beyond one binding and beyond the memory budget draw the frames of one binding, bit
//! for bit; a live edit uploads only its bricks.

use super::*;
use tricast::render::{Filter, Mode, NormalMethod, Renderer};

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
                let differ = differing_pixels(&a, &b);
                assert_eq!(differ, 0, "{what}: {differ} pixels differ");
            }
        }
        assert_eq!(whole.ctx.validation_errors(), 0);
        assert_eq!(pooled.ctx.validation_errors(), 0);
    }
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
                let differ = differing_pixels(&a, &b);
                assert_eq!(differ, 0, "{what}: {differ} pixels differ");
            }
        }
    }
    for r in [&one, &parts, &beyond] {
        assert_eq!(r.ctx.validation_errors(), 0);
    }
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
