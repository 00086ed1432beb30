//! Per-label opacity (issue 14 item 2): a translucent label lets the labels inside it show
//! through by the compositing formula, a hidden label is not drawn, the GPU's own passes draw
//! the translucent layers as the CPU compositor does, and the clipping planes cut them too. GPU parts as in `tests/gpu/main.rs` (validation on; ignored with `TRICAST_SKIP_GPU=1`).

use glam::{DMat4, DVec3};
use tricast::analysis::frame_diff;
use tricast::field::{smooth::DEFAULT_MARGIN, Field, FieldKind};
use tricast::progress::NoProgress;
use tricast::render::{Camera, ClipPlane, Frame, RenderSettings, Renderer};
use tricast::scene::{Backend, LabelOpacity, Scene, SceneOptions, Selection};
use tricast::volume::{LabelSet, Mask, Volume, Voxels};

const N: usize = 28;
const CENTRE: DVec3 = DVec3::new(13.6, 13.4, 13.5);
const SMOOTH: FieldKind = FieldKind::Smooth {
    margin: DEFAULT_MARGIN,
};
const SHELL: [f64; 3] = [0.9, 0.35, 0.2];
const CORE: [f64; 3] = [0.2, 0.45, 0.95];

/// Label 1 a shell (radius 5 to 10), label 2 the ball inside it (radius < 5).
fn shell_and_core() -> Volume {
    let mut v = vec![0u8; N * N * N];
    for k in 0..N {
        for j in 0..N {
            for i in 0..N {
                let r = (DVec3::new(i as f64, j as f64, k as f64) - CENTRE).length();
                v[i + N * (j + N * k)] = if r < 5.0 {
                    2
                } else if r <= 10.0 {
                    1
                } else {
                    0
                };
            }
        }
    }
    Volume::from_voxels([N; 3], Voxels::U8(v), DMat4::IDENTITY, "shell".into()).expect("volume")
}

fn scene(vol: &Volume, labels: &[i64], opacity: &str, backend: Backend) -> Scene {
    let selection = Selection {
        labels: Some(LabelSet::List(labels.to_vec())),
        opacity: if opacity.is_empty() {
            LabelOpacity::default()
        } else {
            opacity.parse().expect("opacity")
        },
        ..Selection::default()
    };
    let mut opts = SceneOptions::new(SMOOTH, backend);
    opts.validation = true;
    let mut scene = Scene::from_volume(vol, &selection, &opts, &NoProgress).expect(
        "a scene (on the GPU: a Vulkan device is required for GPU tests; set TRICAST_SKIP_GPU=1 to skip them explicitly)",
    );
    let colours: Vec<(i64, [f64; 3])> = labels
        .iter()
        .map(|&l| (l, if l == 1 { SHELL } else { CORE }))
        .collect();
    scene.set_colours_of(&colours).expect("colours");
    scene
}

fn settings() -> RenderSettings {
    RenderSettings::new(
        96,
        96,
        Camera {
            eye: CENTRE + DVec3::new(30.0, -26.0, 18.0),
            target: CENTRE,
            up: DVec3::Z,
            fov_y_deg: 24.0,
        },
    )
}

fn render(scene: &mut Scene, s: &RenderSettings) -> Frame {
    scene.render(s).expect("frame")
}

#[test]
fn an_opaque_label_shows_through_a_translucent_one_by_the_compositing_formula() {
    let vol = shell_and_core();
    let s = settings();
    let composed = render(&mut scene(&vol, &[1, 2], "1=0.3", Backend::Cpu), &s);
    let shell = render(&mut scene(&vol, &[1], "", Backend::Cpu), &s);
    let core = render(&mut scene(&vol, &[2], "", Backend::Cpu), &s);
    // The opaque surface of the composite is the core's.
    assert_eq!(composed.hits, core.hits);
    let (mut through, mut shell_only) = (0, 0);
    for i in 0..composed.rgba.len() {
        let (c, a, b) = (composed.rgba[i], shell.rgba[i], core.rgba[i]);
        let want: [f64; 3] = match (shell.hits[i], core.hits[i]) {
            // The shell's front face over the core: the formula.
            (Some(_), Some(_)) => {
                through += 1;
                std::array::from_fn(|ch| 0.3 * a[ch] as f64 + 0.7 * b[ch] as f64)
            }
            // Past the core's silhouette the ray leaves the shell again, whose back face the
            // single-label frames do not show.
            (Some(_), None) => {
                shell_only += 1;
                continue;
            }
            (None, Some(_)) => panic!("pixel {i}: the core outside the shell"),
            (None, None) => std::array::from_fn(|ch| b[ch] as f64),
        };
        for ch in 0..3 {
            assert!(
                (c[ch] as f64 - want[ch]).abs() <= 2.0,
                "pixel {i} channel {ch}: {} against {:.1} (shell {a:?}, core {b:?})",
                c[ch],
                want[ch]
            );
        }
    }
    assert!(
        through > 1000,
        "{through} pixels through the shell to the core"
    );
    assert!(shell_only > 500, "{shell_only} pixels of the shell alone");
}

#[test]
fn a_translucent_shell_alone_shows_its_front_and_back_faces() {
    // Without the core, a ray through the middle enters the shell, leaves it into the hollow,
    // enters it again and leaves it: four faces, each blending 0.3 over what is behind.
    let vol = shell_and_core();
    let mut s = settings();
    // Diffuse only: the inner faces' normals, a degree or two off the ray, would take a
    // visibly smaller share of the highlight.
    s.shading.specular = 0.0;
    let f = render(&mut scene(&vol, &[1], "1=0.3", Backend::Cpu), &s);
    let opaque = render(&mut scene(&vol, &[1], "", Backend::Cpu), &s);
    assert!(f.hits.iter().all(Option::is_none), "no opaque surface");
    let centre = 48 * 96 + 48;
    let bg = f.rgba[0];
    let (c, front) = (f.rgba[centre], opaque.rgba[centre]);
    // Through the middle every face is square to the ray and lit by the headlight as the
    // front one is: Σ 0.3·0.7ⁱ·front over the four faces, then 0.7⁴ of the background.
    let faces: f64 = (0..4).map(|i| 0.3 * 0.7f64.powi(i)).sum();
    for ch in 0..3 {
        let want = faces * front[ch] as f64 + 0.7f64.powi(4) * bg[ch] as f64;
        assert!(
            (c[ch] as f64 - want).abs() <= 3.0,
            "{c:?} against {want:.1} (front {front:?}, background {bg:?})"
        );
    }
}

#[test]
fn a_hidden_label_is_not_drawn() {
    let vol = shell_and_core();
    let s = settings();
    let hidden = render(&mut scene(&vol, &[1, 2], "1=0", Backend::Cpu), &s);
    let core = render(&mut scene(&vol, &[2], "", Backend::Cpu), &s);
    assert_eq!(hidden.rgba, core.rgba);
    assert_eq!(hidden.labels, core.labels);
    let opaque = render(&mut scene(&vol, &[1, 2], "1", Backend::Cpu), &s);
    let plain = render(&mut scene(&vol, &[1, 2], "", Backend::Cpu), &s);
    assert_eq!(opaque.rgba, plain.rgba, "opacity 1 is the opaque union");
}

#[test]
fn a_clipping_plane_cuts_the_translucent_layers_with_a_cap() {
    // Cut through the centre: the shell's cut face is a translucent cap over the core's.
    let vol = shell_and_core();
    let mut s = settings();
    s.clip = vec![ClipPlane::new(DVec3::new(1.0, -1.0, 0.0), CENTRE.x - CENTRE.y).expect("plane")];
    let f = render(&mut scene(&vol, &[1, 2], "1=0.3", Backend::Cpu), &s);
    let unclipped = render(
        &mut scene(&vol, &[1, 2], "1=0.3", Backend::Cpu),
        &settings(),
    );
    let drawn = |f: &Frame| f.rgba.iter().filter(|&&p| p != f.rgba[0]).count();
    assert!(drawn(&f) > 1000, "{}", drawn(&f));
    assert!(f.rgba != unclipped.rgba);
    // Every pixel the clipped shell covers lies where the unclipped one does.
    for (a, b) in f.rgba.iter().zip(&unclipped.rgba) {
        if *b == unclipped.rgba[0] {
            assert_eq!(*a, f.rgba[0]);
        }
    }
}

#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn translucent_labels_draw_the_same_on_the_gpu() {
    // The GPU casts and blends the layers itself (passes 3 and 4); the CPU reference
    // composites them: the same frames, in every case the compositor handles.
    let vol = shell_and_core();
    let mut clipped = settings();
    clipped.clip =
        vec![ClipPlane::new(DVec3::new(1.0, -1.0, 0.0), CENTRE.x - CENTRE.y).expect("plane")];
    let slabs = slabs();
    let along = RenderSettings::new(
        64,
        48,
        Camera {
            eye: DVec3::new(-40.0, 9.6, 9.4),
            target: DVec3::new(30.0, 9.5, 9.5),
            up: DVec3::Z,
            fov_y_deg: 20.0,
        },
    );
    let cases: [(&str, &Volume, &[i64], &str, &RenderSettings); 5] = [
        (
            "a translucent shell over an opaque core",
            &vol,
            &[1, 2],
            "1=0.3",
            &settings(),
        ),
        (
            "clipped, with a translucent cap",
            &vol,
            &[1, 2],
            "1=0.3",
            &clipped,
        ),
        (
            "two touching translucent labels",
            &vol,
            &[1, 2],
            "1=0.3,2=0.5",
            &settings(),
        ),
        (
            "the core translucent inside an opaque shell",
            &vol,
            &[1, 2],
            "2=0.4",
            &settings(),
        ),
        (
            "more crossings than a list holds",
            &slabs,
            &[1, 2, 3],
            "1=0.1,2=0.1",
            &along,
        ),
    ];
    for (what, vol, labels, opacity, s) in cases {
        let mut gpu = scene(vol, labels, opacity, Backend::Gpu);
        let mut cpu = scene(vol, labels, opacity, Backend::Cpu);
        let (a, b) = (render(&mut gpu, s), render(&mut cpu, s));
        let passes: Vec<&str> = a.timings.iter().map(|t| t.0).collect();
        assert!(
            passes.contains(&"pass 3 (translucent layers)")
                && !passes.contains(&"translucent (cpu)"),
            "{what}: the GPU did not draw the layers itself: {passes:?}"
        );
        // World → the padded index space frame_diff measures in (the same padding for both
        // volumes: identity affines).
        let ball = Mask::from_fn([N; 3], DMat4::IDENTITY, |i, j, k| {
            (DVec3::new(i as f64, j as f64, k as f64) - CENTRE).length() < 5.0
        });
        let to_index = Field::from_mask(&ball, FieldKind::Binary).world_to_index();
        let d = frame_diff(&a, &b, &to_index);
        assert!(d.passes(), "{what}: {d:?}");
        let drawn = b.rgba.iter().filter(|&&p| p != b.rgba[0]).count();
        assert!(drawn > a.rgba.len() / 10, "{what}: {drawn} pixels drawn");
        let differ = a
            .rgba
            .iter()
            .zip(&b.rgba)
            .filter(|(p, q)| (0..3).any(|c| (p[c] as i32 - q[c] as i32).abs() > 3))
            .count();
        assert!(
            differ <= a.rgba.len() / 100,
            "{what}: {differ} pixels differ by more than 3"
        );
    }
}

/// Twenty slabs two voxels thick along x with a voxel between, labels 1 and 2 in turn, and a
/// block of label 3 behind them: a ray along x crosses 40 translucent faces.
fn slabs() -> Volume {
    let (nx, ny) = (76, 20);
    let mut v = vec![0u8; nx * ny * ny];
    for k in 2..ny - 2 {
        for j in 2..ny - 2 {
            for i in 2..nx - 2 {
                let slab = (i - 2) / 3;
                v[i + nx * (j + ny * k)] = if slab >= 20 {
                    3
                } else if (i - 2) % 3 == 2 {
                    0
                } else {
                    1 + (slab % 2) as u8
                };
            }
        }
    }
    Volume::from_voxels([nx, ny, ny], Voxels::U8(v), DMat4::IDENTITY, "slabs".into())
        .expect("volume")
}

fn tricast(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_tricast"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("TRICAST_VALIDATION", "1")
        .output()
        .expect("run tricast")
}

/// `compare` and `bench` take `--opacity`: each backend's frame with its own layers agree;
/// without an opaque label there is nothing to frame (a one-line error).
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn compare_and_bench_take_opacity() {
    let common = [
        "tests/data/dk_atlas_labels_1mm.nii.gz",
        "--labels",
        "35,36,37",
        "--field",
        "gray",
        "--size",
        "96x96",
    ];
    let with = |cmd: &str, extra: &[&str]| {
        let mut args = vec![cmd];
        args.extend(common);
        args.extend(extra);
        tricast(&args)
    };
    let out = with("compare", &["--opacity", "37=0.4"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("translucent:      1 label(s)"), "{stdout}");
    assert!(stdout.contains("agreement: ok"), "{stdout}");
    assert!(!stderr.contains("validation"), "{stderr}");

    let out = with("compare", &["--opacity", "0.4"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    let errors: Vec<&str> = stderr.lines().filter(|l| l.contains("error")).collect();
    assert_eq!(errors.len(), 1, "{stderr}");
    assert!(errors[0].contains("at least one opaque label"), "{stderr}");

    let out = with(
        "bench",
        &["--opacity", "37=0.4", "--frames", "1", "--mode", "full"],
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("translucent: 1 label(s)"), "{stdout}");
    // Each row's frames composite the layer: more rays than pixels.
    let rows: Vec<&str> = stdout
        .lines()
        .filter(|l| l.contains("| 96x96 | full"))
        .collect();
    assert_eq!(rows.len(), 2, "{stdout}");
    for row in rows {
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        let cast: f64 = cells[7].parse().expect("pixels cast %");
        assert!(cast > 100.0, "{row}");
    }
}

/// Translucent labels beyond the GPU memory budget: the small layers stay whole on the device,
/// the others share one pool, drawn layer by layer and tile by tile; the frames equal those
/// drawn with every brick on the device, bit for bit (validation on).
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn translucent_labels_beyond_the_memory_budget_draw_the_same_frames() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/dk_atlas_labels_1mm.nii.gz");
    let vol = tricast::volume::load(&path).expect("atlas");
    let scene_within = |opaque: &str, mib: Option<u64>| {
        let selection = Selection {
            labels: Some(LabelSet::All),
            // The `opaque` labels opaque, every other label translucent.
            opacity: format!("0.5,{opaque}").parse().expect("opacity"),
            ..Selection::default()
        };
        let mut opts = SceneOptions::new(FieldKind::default(), Backend::Gpu);
        opts.validation = true;
        opts.gpu_memory_mib = mib;
        Scene::from_volume(&vol, &selection, &opts, &NoProgress).expect("a scene")
    };
    // The whole grid in view (the opaque labels' bounds frame them only).
    let [nx, ny, nz] = vol.dims.map(|n| (n - 1) as f64);
    let (p, q) = (
        vol.affine.transform_point3(DVec3::ZERO),
        vol.affine.transform_point3(DVec3::new(nx, ny, nz)),
    );
    let (lo, hi) = (p.min(q), p.max(q));
    let mut s = RenderSettings::new(96, 80, Camera::framing(lo, hi, 1.0));
    // The hippocampi opaque (their field whole at each budget, the layers through a pool);
    // then the five largest labels opaque too, whose field beyond half of 4 MiB is pooled
    // within that half, the layers having the other.
    let hippocampi = "17=1,53=1";
    let largest = "17=1,53=1,27=1,68=1,26=1,67=1,83=1";
    for (opaque, budgets) in [(hippocampi, &[3, 6][..]), (largest, &[4][..])] {
        let mut whole = scene_within(opaque, None);
        let a = render(&mut whole, &s);
        assert_eq!(a.stats.pool_tiles, 0);
        for &mib in budgets {
            let mut pooled = scene_within(opaque, Some(mib));
            let field_pool = pooled.device.as_ref().and_then(|d| d.pool);
            if opaque == largest {
                let p = field_pool.expect("the opaque field pooled");
                assert!(p.bytes <= (mib << 20) as usize / 2, "{mib} MiB: {p:?}");
            } else {
                assert!(field_pool.is_none(), "{mib} MiB: {field_pool:?}");
            }
            for clip in [false, true] {
                s.clip = if clip {
                    let c = (lo + hi) * 0.5;
                    vec![ClipPlane::new(DVec3::X, c.x).expect("plane")]
                } else {
                    Vec::new()
                };
                let a = render(&mut whole, &s);
                let b = render(&mut pooled, &s);
                let what = format!("{opaque} opaque, {mib} MiB, clipped {clip}");
                assert!(
                    b.stats.pool_tiles > 1 && b.stats.bricks_streamed > 0,
                    "{what}: {:?}",
                    b.stats
                );
                let drawn = a.rgba.iter().filter(|&&p| p != a.rgba[0]).count();
                assert!(drawn > a.rgba.len() / 8, "{what}: {drawn} pixels drawn");
                let differ = (0..a.rgba.len())
                    .filter(|&i| a.rgba[i] != b.rgba[i])
                    .count();
                assert_eq!(differ, 0, "{what}: {differ} pixels differ");
            }
        }
    }
}

/// A renderer whose opaque field took the whole memory budget (through its pool) makes room
/// for labels that turn translucent later, as the viewer's do: refused before, the same frame
/// as with every brick resident after.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn a_pooled_field_makes_room_for_labels_that_turn_translucent() {
    use tricast::cpu::composite::Translucency;
    use tricast::field::gpu_layout::BrickLayout;
    use tricast::field::label_layers::{label_layers, LabelLayer};
    use tricast::gpu::{GpuContext, GpuOptions, GpuRenderer};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/dk_atlas_labels_1mm.nii.gz");
    let vol = tricast::volume::load(&path).expect("atlas");
    let selection = Selection {
        labels: Some(LabelSet::All),
        opacity: "0.5,17=1,53=1,27=1,68=1,26=1,67=1,83=1"
            .parse()
            .expect("opacity"),
        ..Selection::default()
    };
    let mut opts = SceneOptions::new(FieldKind::default(), Backend::Gpu);
    opts.validation = true;
    let mut whole = Scene::from_volume(&vol, &selection, &opts, &NoProgress).expect("a scene");
    let selected = selection.apply(&vol).expect("selection");
    let t = selected.translucent.expect("translucent labels");
    let translucency = Translucency::new(
        label_layers(
            t.map,
            t.affine,
            &t.labels,
            FieldKind::default(),
            &NoProgress,
        )
        .expect("layers"),
    );
    let layers: Vec<&LabelLayer> = translucency.layers.iter().map(|l| &l.layer).collect();
    let field = Field::from_mask(&selected.mask, FieldKind::default());
    let layout = BrickLayout::new(&field);
    let ctx = GpuContext::new(&GpuOptions {
        gpu_memory_mib: Some(4),
        validation: true,
        ..GpuOptions::default()
    })
    .expect("a device");
    let labels = selected.labels.as_ref();
    let mut r =
        GpuRenderer::with_layout_and_labels(std::sync::Arc::new(ctx), &field, &layout, labels)
            .expect("a renderer");
    assert!(r.pool().is_some() && !r.leaves_room_for_layers());
    let e = r
        .draw_translucent(&layers, &translucency.map, translucency.to_map())
        .expect_err("no room beside the field");
    assert!(e.to_string().contains("do not fit"), "{e}");
    r.make_room_for_layers(&field, &layout, labels)
        .expect("room made");
    assert!(r.leaves_room_for_layers());
    let pool = r.pool().expect("the field pooled within half the budget");
    assert!(pool.bytes <= 2 << 20, "{pool:?}");
    r.draw_translucent(&layers, &translucency.map, translucency.to_map())
        .expect("the layers beside the field");
    let [nx, ny, nz] = vol.dims.map(|n| (n - 1) as f64);
    let (p, q) = (
        vol.affine.transform_point3(DVec3::ZERO),
        vol.affine.transform_point3(DVec3::new(nx, ny, nz)),
    );
    let s = RenderSettings::new(96, 80, Camera::framing(p.min(q), p.max(q), 1.0));
    let a = render(&mut whole, &s);
    let b = r.render(&s).expect("a frame");
    assert!(b.stats.pool_tiles > 1, "{:?}", b.stats);
    let differ = (0..a.rgba.len())
        .filter(|&i| a.rgba[i] != b.rgba[i])
        .count();
    assert_eq!(differ, 0, "{differ} pixels differ");
}
