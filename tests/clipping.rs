//! Clipping planes with capped cut faces (issue 14 item 1): a sphere cut through its centre shows
//! a flat disc of the sphere's radius facing out of the kept side, nothing beyond the plane is
//! drawn, and the GPU draws what the CPU reference draws in every mode, with labels colouring
//! the caps. GPU parts as in `tests/gpu/main.rs` (validation on; ignored with `TRICAST_SKIP_GPU=1`).

use glam::{DMat4, DVec3};
use tricast::analysis::frame_diff;
use tricast::cpu::CpuRenderer;
use tricast::field::{smooth::DEFAULT_MARGIN, Field, FieldKind};
use tricast::render::{Camera, ClipPlane, Frame, Mode, NormalMethod, RenderSettings, Renderer};
use tricast::volume::Mask;

const CENTRE: DVec3 = DVec3::new(20.3, 19.7, 20.1);
const RADIUS: f64 = 10.3;
const SMOOTH: FieldKind = FieldKind::Smooth {
    margin: DEFAULT_MARGIN,
};

fn sphere() -> Mask {
    Mask::from_fn([41, 40, 41], DMat4::IDENTITY, |i, j, k| {
        (DVec3::new(i as f64, j as f64, k as f64) - CENTRE).length() <= RADIUS
    })
}

/// Looking down at the sphere cut by the plane z = centre (keeping z ≤ it), `h` above it.
fn from_above(size: usize, h: f64) -> RenderSettings {
    let cam = Camera {
        eye: CENTRE + DVec3::new(0.0, 0.0, h),
        target: CENTRE,
        up: DVec3::Y,
        fov_y_deg: 40.0,
    };
    let mut s = RenderSettings::new(size, size, cam);
    s.clip = vec![ClipPlane::new(DVec3::Z, CENTRE.z).expect("plane")];
    s
}

/// The pixels drawn as the cap: on the plane, with its normal.
fn cap_points(f: &Frame) -> Vec<DVec3> {
    f.hits
        .iter()
        .zip(&f.normals)
        .filter_map(|(h, n)| {
            h.filter(|_| (*n - DVec3::Z).length() < 1e-6)
                .map(|h| h.point)
        })
        .collect()
}

#[test]
fn a_sphere_cut_through_its_centre_shows_a_disc_of_its_radius() {
    let field = Field::from_mask(&sphere(), SMOOTH);
    let cpu = CpuRenderer::new(field);
    let (size, h) = (240, 40.0);
    let s = from_above(size, h);
    let f = cpu.render(&s);
    let caps = cap_points(&f);
    // Every cap point on the plane, none beyond it at all.
    for p in &caps {
        assert!((p.z - CENTRE.z).abs() < 1e-9, "{p}");
    }
    for hit in f.hits.iter().flatten() {
        assert!(
            hit.point.z <= CENTRE.z + 1e-9,
            "drawn beyond the plane: {}",
            hit.point
        );
    }
    // The disc's radius from its area: the plane is square to the view axis at distance h, so
    // each pixel covers the same square on it.
    let pixel = 2.0 * h * (20.0f64).to_radians().tan() / size as f64;
    let area_radius = (caps.len() as f64 * pixel * pixel / std::f64::consts::PI).sqrt();
    let max_radius = caps
        .iter()
        .map(|p| (p.truncate() - CENTRE.truncate()).length())
        .fold(0.0, f64::max);
    assert!(
        (area_radius - RADIUS).abs() < 0.05,
        "disc radius {area_radius} (from {} pixels of {pixel}), sphere {RADIUS}",
        caps.len()
    );
    assert!(
        max_radius <= RADIUS + 0.05 && max_radius > RADIUS - 2.0 * pixel,
        "{max_radius}"
    );
    // (The disc is 0.03 voxel short of the radius: the voxelized sphere's surface, and the
    // rim within CAP_DEPTH of it drawn as the surface.) Without the plane the top of the
    // sphere is drawn instead, and no cap.
    let mut open = s.clone();
    open.clip.clear();
    let whole = cpu.render(&open);
    assert!(cap_points(&whole).len() < 10);
    assert!(whole
        .hits
        .iter()
        .flatten()
        .any(|h| h.point.z > CENTRE.z + RADIUS - 0.5));
}

#[test]
fn a_plane_past_the_mask_removes_it_and_the_kept_side_is_unchanged() {
    let field = Field::from_mask(&sphere(), SMOOTH);
    let cpu = CpuRenderer::new(field);
    let mut s = from_above(64, 40.0);
    // Keeping z ≤ −1: nothing.
    s.clip = vec![ClipPlane::new(DVec3::Z, -1.0).expect("plane")];
    assert_eq!(cpu.render(&s).hit_count(), 0);
    // Keeping z ≤ 100 (all of it): the same frame as without planes.
    s.clip = vec![ClipPlane::new(DVec3::Z, 100.0).expect("plane")];
    let a = cpu.render(&s);
    s.clip.clear();
    let b = cpu.render(&s);
    assert_eq!(a.rgba, b.rgba);
}

/// Two labels: the sphere's lower half (z < centre) label 1, the upper half 2; cut by a plane
/// through the centre along x, so the cap shows both.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn gpu_caps_match_the_cpu_in_every_mode_with_labels() {
    use tricast::progress::NoProgress;
    use tricast::scene::{Backend, Scene, SceneOptions, Selection};
    use tricast::volume::{LabelSet, Volume, Voxels};
    let mask = sphere();
    let dims = mask.dims;
    let values: Vec<u8> = (0..dims[0] * dims[1] * dims[2])
        .map(|v| {
            let k = v / (dims[0] * dims[1]);
            match (mask.inside[v], (k as f64) < CENTRE.z) {
                (false, _) => 0,
                (true, true) => 1,
                (true, false) => 2,
            }
        })
        .collect();
    let vol = Volume::from_voxels(dims, Voxels::U8(values), DMat4::IDENTITY, "halves".into())
        .expect("volume");
    let selection = Selection {
        labels: Some(LabelSet::All),
        ..Selection::default()
    };
    let scene = |backend| {
        let mut opts = SceneOptions::new(SMOOTH, backend);
        opts.validation = true;
        Scene::from_volume(&vol, &selection, &opts, &NoProgress).expect(
            "a Vulkan device is required for GPU tests (set TRICAST_SKIP_GPU=1 to skip them explicitly)",
        )
    };
    let (mut cpu, mut g) = (scene(Backend::Cpu), scene(Backend::Gpu));
    let to_index = Field::from_mask(&mask, FieldKind::Binary).world_to_index();
    let cam = Camera {
        eye: CENTRE + DVec3::new(45.0, -20.0, 15.0),
        target: CENTRE,
        up: DVec3::Z,
        fov_y_deg: 35.0,
    };
    for mode in Mode::ALL {
        for normals in [NormalMethod::Gradient, NormalMethod::Image] {
            let mut s = RenderSettings::new(120, 100, cam);
            s.mode = mode;
            s.normals = normals;
            s.clip = vec![ClipPlane::new(DVec3::X, CENTRE.x).expect("plane")];
            let a = g.render(&s).expect("gpu frame");
            let b = cpu.render(&s).expect("cpu frame");
            let d = frame_diff(&a, &b, &to_index);
            assert!(d.passes(), "{} {}: {d:?}", mode.name(), normals.name());
            let caps = |f: &Frame| {
                f.normals
                    .iter()
                    .zip(&f.labels)
                    .filter(|(n, _)| (**n - DVec3::X).length() < 1e-3)
                    .map(|(_, &l)| l)
                    .collect::<Vec<i64>>()
            };
            let (ca, cb) = (caps(&a), caps(&b));
            assert!(cb.len() > 500, "{}: {} cap pixels", mode.name(), cb.len());
            assert!(
                (ca.len() as f64 - cb.len() as f64).abs() <= 0.02 * cb.len() as f64,
                "{}: {} against {} cap pixels",
                mode.name(),
                ca.len(),
                cb.len()
            );
            for l in [1, 2] {
                assert!(cb.iter().filter(|&&x| x == l).count() > 100, "label {l}");
            }
        }
    }
}
