//! The CPU reference renderer on the shipped volumes: accuracy on the analytic shapes (the
//! paper's claim), agreement of the fast modes with `full`, the G-buffer file, border-touching
//! masks, fly-through cameras and anisotropic voxels.

use glam::{DMat4, DVec3};
use std::path::PathBuf;
use tricast::analysis::{close_up_views, measure, Shape};
use tricast::cpu::CpuRenderer;
use tricast::field::{Field, FieldKind};
use tricast::render::{
    write_gbuffer_npy, Camera, Filter, Frame, Mode, NormalMethod, RenderSettings,
};
use tricast::volume::{self, Mask, MaskRule};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The mask of a shipped file and, for the analytic ones, the shape its sidecar describes.
fn load(rel: &str) -> (Mask, Option<Shape>) {
    let path = root().join(rel);
    let mask = volume::load(&path)
        .expect("load volume")
        .mask(MaskRule::NonZero)
        .expect("mask");
    let json = PathBuf::from(path.to_string_lossy().replace(".nii.gz", ".json"));
    (mask, Shape::from_sidecar(&json))
}

fn renderer(mask: &Mask, kind: FieldKind) -> CpuRenderer {
    CpuRenderer::new(Field::from_mask(mask, kind))
}

fn render(r: &CpuRenderer, w: usize, h: usize, camera: Camera, mode: Mode) -> Frame {
    let mut s = RenderSettings::new(w, h, camera);
    s.mode = mode;
    r.render(&s)
}

fn sphere() -> (Mask, DVec3, f64) {
    match load("tests/data/analytic_sphere_64.nii.gz") {
        (m, Some(Shape::Sphere { centre, radius })) => (m, centre, radius),
        other => panic!("not a sphere: {:?}", other.1),
    }
}

fn torus() -> (Mask, DVec3, f64, f64) {
    match load("tests/data/analytic_torus_64.nii.gz") {
        (
            m,
            Some(Shape::Torus {
                centre,
                major,
                minor,
            }),
        ) => (m, centre, major, minor),
        other => panic!("not a torus: {:?}", other.1),
    }
}

fn mean(v: impl IntoIterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x;
        n += 1;
    }
    assert!(n > 0, "mean of nothing");
    s / n as f64
}

fn hit_share(f: &Frame) -> f64 {
    f.hit_count() as f64 / f.hits.len() as f64
}

// (a) --------------------------------------------------------------------------------------

#[test]
fn tricubic_gray_meets_the_bar_and_trilinear_binary_does_not() {
    for file in [
        "tests/data/analytic_sphere_64.nii.gz",
        "tests/data/analytic_torus_64.nii.gz",
    ] {
        let (mask, shape) = load(file);
        let shape = shape.expect("sidecar describes a shape");
        let views = close_up_views(&shape);
        let good = measure(
            &renderer(&mask, FieldKind::default()),
            &shape,
            &views,
            120,
            Filter::Tricubic,
            NormalMethod::Gradient,
        );
        assert!(good.normal.count > 10_000, "{file}: too few hits");
        assert!(
            good.normal.mean <= 6.0 && good.position.mean <= 0.10,
            "{file}: tricubic + gray: normal {:.2}°, position {:.3} voxel",
            good.normal.mean,
            good.position.mean
        );
        let bad = measure(
            &renderer(&mask, FieldKind::Binary),
            &shape,
            &views,
            120,
            Filter::Trilinear,
            NormalMethod::Gradient,
        );
        assert!(
            bad.normal.mean > 10.0,
            "{file}: trilinear + binary should be clearly worse: {:.2}° vs {:.2}°",
            bad.normal.mean,
            good.normal.mean
        );
    }
}

// (b) --------------------------------------------------------------------------------------

#[test]
fn every_mode_agrees_with_full() {
    let (mask, centre, radius) = sphere();
    let shape = Shape::Sphere { centre, radius };
    let r = renderer(&mask, FieldKind::default());
    let cam = close_up_views(&shape)[1];
    let (w, h) = (160, 160);
    let full = render(&r, w, h, cam, Mode::Full);
    assert!(hit_share(&full) > 0.3, "sphere fills the close-up");
    for mode in Mode::ALL {
        let f = render(&r, w, h, cam, mode);
        let same = f
            .hits
            .iter()
            .zip(&full.hits)
            .filter(|(a, b)| a.is_some() == b.is_some())
            .count();
        let agree = same as f64 / (w * h) as f64;
        assert!(
            agree >= 0.98,
            "{}: hit masks agree on {agree:.4}",
            mode.name()
        );
        let dist = mean(
            f.hits
                .iter()
                .zip(&full.hits)
                .filter_map(|(a, b)| Some((a.as_ref()?.point - b.as_ref()?.point).length())),
        );
        assert!(
            dist <= 0.2,
            "{}: hit points {dist:.3} voxel from full's",
            mode.name()
        );
        let cast = f.stats.rays_cast as f64 / (w * h) as f64;
        let limit = match mode {
            Mode::Coarse3 => 0.40,
            Mode::HitInterp => 0.65,
            _ => f64::INFINITY,
        };
        assert!(
            cast < limit,
            "{}: cast {:.1}% of pixels",
            mode.name(),
            cast * 100.0
        );
    }
}

// (c) --------------------------------------------------------------------------------------

/// A parsed `.npy` float32 array: shape and data.
fn read_npy(path: &std::path::Path) -> (Vec<usize>, Vec<f32>) {
    let b = std::fs::read(path).expect("read npy");
    assert_eq!(&b[..8], b"\x93NUMPY\x01\x00", "magic and version 1.0");
    let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
    let header = std::str::from_utf8(&b[10..10 + hl]).expect("ascii header");
    assert!(header.contains("'descr': '<f4'"), "{header}");
    assert!(header.contains("'fortran_order': False"), "{header}");
    let shape_str = header
        .split_once("'shape': (")
        .and_then(|(_, rest)| rest.split_once(')'))
        .expect("shape in header")
        .0;
    let shape: Vec<usize> = shape_str
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().expect("shape entry"))
        .collect();
    let data: Vec<f32> = b[10 + hl..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    assert_eq!(data.len(), shape.iter().product::<usize>(), "data length");
    (shape, data)
}

#[test]
fn gbuffer_file_holds_points_and_outward_normals_top_row_first() {
    let (mask, c, radius) = sphere();
    let r = renderer(&mask, FieldKind::default());
    // Looking along +y at a point 15 voxels below the centre: the sphere (10.3 voxels) is seen
    // 4°..24° above the axis, in the top half of a 60° view.
    let target = c - DVec3::Z * 15.0;
    let cam = Camera {
        eye: target - DVec3::Y * 60.0,
        target,
        up: DVec3::Z,
        fov_y_deg: 60.0,
    };
    let (w, h) = (64, 48);
    let frame = render(&r, w, h, cam, Mode::Full);
    let dir = std::env::temp_dir().join(format!("tricast_render_cpu_{}_gbuf", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("g.npy");
    write_gbuffer_npy(&path, &frame).expect("write gbuffer");
    let (shape, data) = read_npy(&path);
    std::fs::remove_dir_all(&dir).expect("clean up");
    assert_eq!(shape, vec![h, w, 8]);
    let mut hit_rows = Vec::new();
    let mut errors = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let px = &data[(y * w + x) * 8..(y * w + x + 1) * 8];
            assert!(px[0] == 0.0 || px[0] == 1.0, "hit flag {}", px[0]);
            assert_eq!(px[0] == 1.0, frame.hits[y * w + x].is_some());
            if px[0] == 0.0 {
                continue;
            }
            hit_rows.push(y);
            let p = DVec3::new(px[1] as f64, px[2] as f64, px[3] as f64);
            let n = DVec3::new(px[4] as f64, px[5] as f64, px[6] as f64);
            let d = p - c;
            // The method's worst case on this sphere is ≈ 0.42 voxel (`tricast accuracy`).
            let err = (d.length() - radius).abs();
            assert!(
                err < 0.45,
                "({x},{y}): point {p} is {err:.3} from the sphere"
            );
            errors.push(err);
            assert!(
                (n.length() - 1.0).abs() < 1e-4,
                "({x},{y}): |n| = {}",
                n.length()
            );
            assert!(
                n.dot(d) > 0.9 * d.length(),
                "({x},{y}): normal {n} not outward"
            );
        }
    }
    assert!(hit_rows.len() > 100, "{} hits", hit_rows.len());
    let err = mean(errors);
    assert!(
        err < 0.1,
        "points are {err:.3} voxel from the sphere on average"
    );
    assert!(
        hit_rows.iter().all(|&y| y < h / 2),
        "hits below the middle row: rows {:?}..{:?}",
        hit_rows.iter().min(),
        hit_rows.iter().max()
    );
}

// (d) --------------------------------------------------------------------------------------

#[test]
fn mask_filling_its_volume_renders_closed() {
    let n = 8;
    let mask = Mask::from_fn([n, n, n], DMat4::IDENTITY, |_, _, _| true);
    let r = renderer(&mask, FieldKind::default());
    let mid = DVec3::splat((n - 1) as f64 / 2.0);
    for axis in [
        DVec3::X,
        DVec3::Y,
        DVec3::Z,
        -DVec3::X,
        -DVec3::Y,
        -DVec3::Z,
    ] {
        let up = if axis.z.abs() > 0.5 {
            DVec3::Y
        } else {
            DVec3::Z
        };
        let cam = Camera {
            eye: mid + axis * 30.0,
            target: mid,
            up,
            fov_y_deg: 30.0,
        };
        let f = render(&r, 9, 9, cam, Mode::Full);
        let hit = f.hits[4 * 9 + 4].unwrap_or_else(|| panic!("centre ray from {axis} misses"));
        // The face lies between the outer voxel layer and the padding: half a voxel out.
        let depth = (hit.point - mid).dot(axis);
        assert!(
            (depth - n as f64 / 2.0).abs() < 0.25,
            "face seen from {axis} at {depth:.3}"
        );
        // The 8-voxel face seen from 26 voxels away covers ≈ 30% of a 30° view: 25 of 81.
        assert!(f.hit_count() >= 20, "from {axis}: {} hits", f.hit_count());
    }
}

// (e) --------------------------------------------------------------------------------------

#[test]
fn bunny_fills_the_default_framing() {
    let (mask, _) = load("assets/bunny_64.nii.gz");
    let r = renderer(&mask, FieldKind::default());
    let (lo, hi) = r.field.inside_bounds_world().expect("bunny has a surface");
    let f = render(
        &r,
        128,
        96,
        Camera::framing(lo, hi, 128.0 / 96.0),
        Mode::Full,
    );
    // The framing fits the bounding sphere of the bounds, so the bunny (seen from above: the
    // mesh is y-up, the camera z-up) covers ≈ 15% of the image.
    assert!(
        hit_share(&f) > 0.1,
        "bunny covers {:.1}%",
        100.0 * hit_share(&f)
    );
    assert!(f.normals.iter().all(|n| n.is_finite()));
}

// (f) --------------------------------------------------------------------------------------

#[test]
fn eye_in_the_torus_hole_sees_the_tube() {
    let (mask, c, major, minor) = torus();
    let r = renderer(&mask, FieldKind::default());
    let cam = Camera {
        eye: c,
        target: c + DVec3::X * major,
        up: DVec3::Z,
        fov_y_deg: 60.0,
    };
    let (w, h) = (41, 41);
    for mode in Mode::ALL {
        let f = render(&r, w, h, cam, mode);
        assert!(
            hit_share(&f) > 0.3,
            "{}: {} hits",
            mode.name(),
            f.hit_count()
        );
        let centre = f.hits[20 * w + 20].expect("centre ray hits the tube");
        assert!(
            (centre.t - (major - minor)).abs() < 0.3,
            "{}: tube at {:.3}, expected {:.3}",
            mode.name(),
            centre.t,
            major - minor
        );
        assert!(f.normals.iter().all(|n| n.is_finite()));
    }
}

#[test]
fn eye_inside_the_solid_sees_the_surface_from_inside() {
    let (mask, c, major, minor) = torus();
    let r = renderer(&mask, FieldKind::default());
    // On the tube's centre line, looking up (+z) and along the tube (+y).
    let eye = c + DVec3::X * major;
    for (dir, up) in [(DVec3::Z, DVec3::Y), (DVec3::Y, DVec3::Z)] {
        let cam = Camera {
            eye,
            target: eye + dir,
            up,
            fov_y_deg: 60.0,
        };
        let f = render(&r, 41, 41, cam, Mode::Full);
        assert!(f.hit_count() > 0, "looking {dir}: no hits from inside");
        assert!(f.normals.iter().all(|n| n.is_finite()));
        if dir == DVec3::Z {
            let t = f.hits[20 * 41 + 20].expect("centre ray hits").t;
            assert!(
                (t - minor).abs() < 0.3,
                "tube wall at {t:.3}, expected {minor}"
            );
        }
    }
}

// (g) --------------------------------------------------------------------------------------

#[test]
fn anisotropic_spacing_gives_the_world_sphere() {
    let spacing = DVec3::new(0.8, 0.8, 2.0);
    let (centre, radius) = (DVec3::new(20.3, 19.7, 21.1), 9.0);
    let dims = [52, 52, 22];
    let affine = DMat4::from_scale(spacing);
    let mask = Mask::from_fn(dims, affine, |i, j, k| {
        (DVec3::new(i as f64, j as f64, k as f64) * spacing - centre).length() <= radius
    });
    let r = renderer(&mask, FieldKind::default());
    for dir in [DVec3::new(1.0, -0.7, 0.4), DVec3::X, DVec3::Z] {
        let up = if dir.z.abs() > 0.9 {
            DVec3::Y
        } else {
            DVec3::Z
        };
        let cam = Camera {
            eye: centre + dir.normalize() * 40.0,
            target: centre,
            up,
            fov_y_deg: 30.0,
        };
        let f = render(&r, 96, 96, cam, Mode::Full);
        assert!(
            f.hit_count() > 1000,
            "looking from {dir}: {} hits",
            f.hit_count()
        );
        let err = mean(
            f.hits
                .iter()
                .flatten()
                .map(|h| ((h.point - centre).length() - radius).abs()),
        );
        assert!(
            err <= 0.3,
            "from {dir}: mean distance to the sphere {err:.3}"
        );
    }
}
