//! One-voxel-thin labels shade right (issue 14 item 3; napari #7431's "dark faces"): a plate one
//! voxel thick, whose middle column is another label one voxel wide, seen from above, below and
//! at grazing angles, on both backends, with both normal methods and the smooth and binary
//! fields: every hit's normal faces the eye (a normal facing away is what draws a face dark),
//! and the thin label's stripe shows in its own colour on both faces. GPU parts as in
//! `tests/gpu/main.rs` (validation on; ignored when built with `TRICAST_SKIP_GPU=1`).

use std::path::Path;
use std::process::Command;

/// 24 × 24 × 9 voxels (x, y, z), unit spacing: label 1 at z = 4 for 4 ≤ x, y < 20, except the
/// column x = 12, which is label 2.
fn write_plate(path: &Path) {
    let (nx, ny, nz) = (24usize, 24usize, 9usize);
    let header =
        format!("{{'descr': '|u1', 'fortran_order': False, 'shape': ({nz}, {ny}, {nx}), }}");
    let unpadded = 10 + header.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&((header.len() + pad + 1) as u16).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    b.extend(std::iter::repeat_n(b' ', pad));
    b.push(b'\n');
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let plate = k == 4 && (4..20).contains(&i) && (4..20).contains(&j);
                b.push(match (plate, i == 12) {
                    (false, _) => 0,
                    (true, false) => 1,
                    (true, true) => 2,
                });
            }
        }
    }
    std::fs::write(path, b).expect("write plate");
}

/// Per pixel of a G-buffer: hit, point, normal, label.
struct Pixel {
    hit: bool,
    point: [f64; 3],
    normal: [f64; 3],
    label: i64,
}

fn read_gbuffer(path: &Path) -> Vec<Pixel> {
    let b = std::fs::read(path).expect("read G-buffer");
    let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
    let f: Vec<f64> = b[10 + hl..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
        .collect();
    f.chunks_exact(8)
        .map(|p| Pixel {
            hit: p[0] > 0.5,
            point: [p[1], p[2], p[3]],
            normal: [p[4], p[5], p[6]],
            label: p[7] as i64,
        })
        .collect()
}

fn check(backend: &str) {
    let dir = std::env::temp_dir().join(format!("tricast_thin_{backend}_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let plate = dir.join("plate.npy");
    write_plate(&plate);
    let (png, npy) = (dir.join("p.png"), dir.join("p.npy"));
    let target = [11.5, 11.5, 4.0];
    // Above, below, oblique, and grazing from both sides (elevation 10° over the plate).
    let eyes: [[f64; 3]; 5] = [
        [11.5, 11.0, 34.0],
        [11.5, 12.0, -26.0],
        [31.0, -8.0, 24.0],
        [41.0, 11.5, 4.0 + 30.0 * 0.176],
        [-18.0, 11.5, 4.0 - 30.0 * 0.176],
    ];
    for field in ["smooth", "binary"] {
        for normals in ["gradient", "image"] {
            for eye in eyes {
                let arg = |v: [f64; 3]| format!("{},{},{}", v[0], v[1], v[2]);
                let out = Command::new(env!("CARGO_BIN_EXE_tricast"))
                    .args(["render", &plate.to_string_lossy(), "--labels", "all"])
                    .args(["--backend", backend, "--field", field, "--normals", normals])
                    .args([
                        "--eye",
                        &arg(eye),
                        "--target",
                        &arg(target),
                        "--size",
                        "128x96",
                    ])
                    .args([
                        "-o",
                        &png.to_string_lossy(),
                        "--gbuffer",
                        &npy.to_string_lossy(),
                    ])
                    .env("TRICAST_VALIDATION", "1")
                    .output()
                    .expect("run tricast");
                let what = format!("{backend} {field} {normals} eye {eye:?}");
                let err = String::from_utf8_lossy(&out.stderr);
                assert!(out.status.success(), "{what}: {err}");
                assert!(!err.contains("validation error"), "{what}: {err}");
                let px = read_gbuffer(&npy);
                let hits: Vec<&Pixel> = px.iter().filter(|p| p.hit).collect();
                assert!(hits.len() > 200, "{what}: {} hits", hits.len());
                let facing_away = hits
                    .iter()
                    .filter(|p| {
                        let to_eye: f64 = (0..3).map(|a| (eye[a] - p.point[a]) * p.normal[a]).sum();
                        to_eye <= 0.0
                    })
                    .count();
                assert!(
                    facing_away as f64 <= 0.005 * hits.len() as f64,
                    "{what}: {facing_away} of {} hits face away from the eye",
                    hits.len()
                );
                // The thin label's stripe: its hits well inside the column are label 2, and
                // the plate's hits well away from it label 1.
                let (mut two, mut one, mut wrong) = (0, 0, 0);
                for p in &hits {
                    let x = p.point[0];
                    if (x - 12.0).abs() < 0.4 {
                        two += usize::from(p.label == 2);
                        wrong += usize::from(p.label != 2);
                    } else if (x - 12.0).abs() > 1.0 && (5.0..19.0).contains(&x) {
                        one += usize::from(p.label == 1);
                        wrong += usize::from(p.label != 1);
                    }
                }
                assert!(two > 0 && one > 0, "{what}: stripe {two}, plate {one}");
                assert!(
                    wrong as f64 <= 0.01 * hits.len() as f64,
                    "{what}: {wrong} hits with the wrong label"
                );
            }
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn thin_labels_face_the_eye_on_the_cpu() {
    check("cpu");
}

#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn thin_labels_face_the_eye_on_the_gpu() {
    check("gpu");
}
