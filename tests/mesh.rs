//! Meshes of the smooth field against the analytic shapes they were voxelized from (the shared
//! sphere and torus of the accuracy suite), and `tricast mesh` on the command line.

use std::path::{Path, PathBuf};
use std::process::Command;
use tricast::analysis::Shape;
use tricast::field::{smooth::DEFAULT_MARGIN, Field, FieldKind};
use tricast::mesh::Mesh;
use tricast::volume::{self, MaskRule};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

struct Errors {
    mean_position: f64,
    p95_position: f64,
    mean_normal_deg: f64,
    volume_error: f64,
    open_edges: usize,
}

fn smooth_field_of(name: &str) -> (Shape, Field) {
    let shape = Shape::from_sidecar(&data(&format!("{name}.json"))).expect("sidecar shape");
    let vol = volume::load(&data(&format!("{name}.nii.gz"))).expect("load");
    let field = Field::from_mask(
        &vol.mask(MaskRule::NonZero).expect("mask"),
        FieldKind::Smooth {
            margin: DEFAULT_MARGIN,
        },
    );
    (shape, field)
}

fn errors(name: &str) -> Errors {
    let (shape, field) = smooth_field_of(name);
    let mesh = Mesh::from_field(&field).refined(&field);
    errors_of(&shape, &mesh)
}

fn errors_of(shape: &Shape, mesh: &Mesh) -> Errors {
    // World = voxel index here (identity affine, spacing 1): errors are in voxels.
    let mut d: Vec<f64> = mesh.positions.iter().map(|p| shape.sdf(*p).abs()).collect();
    let angle: f64 = mesh
        .positions
        .iter()
        .zip(&mesh.normals)
        .map(|(p, n)| n.dot(shape.normal(*p)).clamp(-1.0, 1.0).acos().to_degrees())
        .sum::<f64>()
        / mesh.positions.len() as f64;
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    d.sort_by(f64::total_cmp);
    Errors {
        mean_position: mean,
        p95_position: d[d.len() * 95 / 100],
        mean_normal_deg: angle,
        volume_error: mesh.volume() / shape.volume() - 1.0,
        open_edges: mesh.open_or_shared_edges(),
    }
}

#[test]
fn smooth_meshes_meet_the_bars_on_the_shared_sphere_and_torus() {
    for name in ["analytic_sphere_64", "analytic_torus_64"] {
        let e = errors(name);
        eprintln!(
            "{name}: position mean {:.4} p95 {:.4} voxel, normal {:.3}°, volume {:+.3} %, open/shared edges {}",
            e.mean_position,
            e.p95_position,
            e.mean_normal_deg,
            100.0 * e.volume_error,
            e.open_edges
        );
        assert_eq!(e.open_edges, 0, "{name}");
        assert!(e.mean_position <= 0.02, "{name}: {}", e.mean_position);
        // Issue 15's bars (the torus's vertex normals: 0.498°).
        assert!(e.mean_normal_deg <= 0.5, "{name}: {}", e.mean_normal_deg);
        assert!(e.volume_error.abs() <= 0.003, "{name}: {}", e.volume_error);
    }
}

/// Decimation keeps a closed surface whose vertices are a subset of the original ones (still on
/// the zero set), within its error bound, at the triangle count asked for.
#[test]
fn decimation_keeps_the_surface_closed_and_within_its_bound() {
    let (shape, field) = smooth_field_of("analytic_torus_64");
    let mesh = Mesh::from_field(&field);
    let full = errors_of(&shape, &mesh);
    let target = mesh.triangles.len() / 4;
    let (fewer, d) = mesh.decimated(target, 0.05);
    let e = errors_of(&shape, &fewer);
    eprintln!(
        "torus: {} -> {} triangles (deviation {:.4}), position {:.4} -> {:.4}, normal {:.3} -> {:.3}°, volume {:+.3} -> {:+.3} %",
        d.before,
        d.after,
        d.error,
        full.mean_position,
        e.mean_position,
        full.mean_normal_deg,
        e.mean_normal_deg,
        100.0 * full.volume_error,
        100.0 * e.volume_error
    );
    // The bound stops it before the target here (4 210 triangles of 14 804).
    assert_eq!(d.before, mesh.triangles.len());
    assert!(d.after >= target && d.after < d.before / 3, "{d:?}");
    assert!(d.error <= 0.05, "{d:?}");
    assert_eq!(e.open_edges, 0);
    // The kept vertices are on the zero set like all the others.
    assert!(e.mean_position <= 0.02, "{}", e.mean_position);
    assert!(e.mean_normal_deg <= 0.6, "{}", e.mean_normal_deg);
    // The triangles moved by at most the bound: the volume by at most bound × area (the
    // torus's area is 5157 voxels², its volume 18 309; measured: 0.3 %).
    assert!(
        (e.volume_error - full.volume_error).abs() <= 0.05 * 5157.5 / 18309.0,
        "{} against {}",
        e.volume_error,
        full.volume_error
    );
}

#[test]
fn the_mesh_command_writes_each_format() {
    let dir = std::env::temp_dir().join(format!("tricast-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let input = data("analytic_sphere_64.nii.gz");
    for ext in ["ply", "stl", "obj"] {
        let out = dir.join(format!("s.{ext}"));
        let o = Command::new(env!("CARGO_BIN_EXE_tricast"))
            .args([
                "mesh",
                input.to_str().expect("path"),
                "-o",
                out.to_str().expect("path"),
            ])
            .output()
            .expect("run tricast");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{err}");
        assert!(err.contains("triangles"), "{err}");
        let bytes = std::fs::read(&out).expect("mesh file");
        match ext {
            "ply" => assert!(bytes.starts_with(b"ply\nformat binary_little_endian 1.0\n")),
            "stl" => {
                let n = u32::from_le_bytes(bytes[80..84].try_into().expect("count")) as usize;
                assert!(n > 1000 && bytes.len() == 84 + 50 * n, "{n}");
            }
            _ => assert!(String::from_utf8_lossy(&bytes).contains("\nf ")),
        }
    }
    let o = Command::new(env!("CARGO_BIN_EXE_tricast"))
        .args(["mesh", input.to_str().expect("path"), "-o", "x.vtk"])
        .output()
        .expect("run tricast");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("unknown mesh format"),
        "{err}"
    );
    // Decimation: the count it reached, and a bad bound refused before anything is written.
    let out = dir.join("d.ply");
    let run = |extra: &[&str]| {
        let mut args = vec!["--refine", "0", "--decimate", "1000"];
        args.extend_from_slice(extra);
        tricast_mesh(&input, &out, &args)
    };
    let o = run(&["--max-error=0.2"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && err.contains("-> 1000 triangles"),
        "{err}"
    );
    std::fs::remove_file(&out).expect("written");
    let o = run(&["--max-error=-1"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("--max-error: the largest deviation must be a number"),
        "{err}"
    );
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_mesh_command_clips_and_caps() {
    let dir = std::env::temp_dir().join(format!("tricast-clipped-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let input = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/bunny_64.nii.gz");
    let (whole, cut) = (dir.join("whole.ply"), dir.join("cut.ply"));
    let o = tricast_mesh(&input, &whole, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Keep x ≤ 0.3 (world; the bunny spans −4.8 … 4.8 in x).
    let o = tricast_mesh(&input, &cut, &["--clip", "1,0,0,0.3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let xs = |p: &Path| -> Vec<f32> {
        ply_positions(p)
            .iter()
            .map(|v| f32::from_bits(v[0]))
            .collect()
    };
    let (all, kept) = (xs(&whole), xs(&cut));
    assert!(all.iter().any(|&x| x > 1.0));
    assert!(
        kept.iter().all(|&x| x <= 0.3 + 1e-5),
        "a vertex past the plane"
    );
    // The cap: vertices on the plane, more than the rim alone.
    let on_plane = kept.iter().filter(|&&x| (x - 0.3).abs() < 1e-5).count();
    assert!(on_plane > 500, "{on_plane} vertices on the cap");
    let bad = tricast_mesh(&input, &cut, &["--clip", "0,0,0,1"]);
    assert!(!bad.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `tricast mesh INPUT -o OUT EXTRA…`.
fn tricast_mesh(input: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "mesh",
        input.to_str().expect("path"),
        "-o",
        out.to_str().expect("path"),
    ];
    args.extend_from_slice(extra);
    Command::new(env!("CARGO_BIN_EXE_tricast"))
        .args(args)
        .output()
        .expect("run tricast")
}

/// The vertex positions of a binary PLY that `tricast mesh` wrote (x y z nx ny nz as f32).
fn ply_positions(path: &Path) -> Vec<[u32; 3]> {
    let bytes = std::fs::read(path).expect("mesh file");
    let end = b"end_header\n";
    let at = bytes
        .windows(end.len())
        .position(|w| w == end)
        .expect("a PLY header")
        + end.len();
    let header = String::from_utf8_lossy(&bytes[..at]);
    let count: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .expect("a vertex count")
        .parse()
        .expect("a number");
    (0..count)
        .map(|v| {
            std::array::from_fn(|a| {
                let o = at + 24 * v + 4 * a;
                u32::from_le_bytes(bytes[o..o + 4].try_into().expect("four bytes"))
            })
        })
        .collect()
}

#[test]
fn each_label_gets_a_mesh_sharing_the_vertices_where_labels_touch() {
    let dir = std::env::temp_dir().join(format!("tricast-label-meshes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let input = data("dk_atlas_labels_1mm.nii.gz");
    let out = dir.join("m.ply");
    let run = |extra: &[&str]| tricast_mesh(&input, &out, extra);
    // Two cortical labels of the atlas that touch.
    let o = run(&["--labels", "5,32", "--each-label", "--refine", "0"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("meshed 2 labels"), "{err}");
    let (a, b) = (dir.join("m_5.ply"), dir.join("m_32.ply"));
    let (pa, pb) = (ply_positions(&a), ply_positions(&b));
    let set: std::collections::HashSet<_> = pa.iter().collect();
    let shared = pb.iter().filter(|p| set.contains(p)).count();
    assert!(shared > 100, "{shared} shared vertices");
    assert!(shared < pa.len().min(pb.len()) / 2, "{shared}");
    assert!(!out.exists(), "no union mesh is written");
    // No label map, or decimation: refused before anything is written.
    for (extra, says) in [
        (&["--each-label"][..], "needs a label map"),
        (
            &["--labels", "5,32", "--each-label", "--decimate", "100"][..],
            "not decimated",
        ),
        (
            &["--labels", "5,32", "--each-label", "--clip", "1,0,0,0"][..],
            "not clipped",
        ),
    ] {
        std::fs::remove_file(&a).ok();
        let o = run(extra);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(says), "{err}");
        assert!(!a.exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}
