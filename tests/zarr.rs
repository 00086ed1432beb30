//! Zarr and OME-Zarr input: v3 (sharded, gzip) written with zarrs, v2 written by hand (raw and
//! zlib chunks, a missing chunk), OME-NGFF 0.4 and 0.5 multiscales with their transformations,
//! the CLI's `info` and `--level`, and broken stores.

use glam::DVec3;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use tricast::volume::{self, ReadOptions, Voxels};
use zarrs::array::{codec, data_type, ArrayBuilder};
use zarrs::filesystem::FilesystemStore;
use zarrs::group::GroupBuilder;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tricast-zarr-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A label value per voxel of a (z, y, x) grid, C order: a ball of 3 and a slab of 7.
fn labels(shape: [usize; 3]) -> Vec<u16> {
    let [nz, ny, nx] = shape;
    let mut v = vec![0u16; nz * ny * nx];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let d = DVec3::new(x as f64 - 6.2, y as f64 - 5.1, z as f64 - 4.3).length();
                v[(z * ny + y) * nx + x] = if d < 3.6 {
                    3
                } else if x >= nx - 3 {
                    7
                } else {
                    0
                };
            }
        }
    }
    v
}

fn write_v3(root: &Path, node: &str, shape: [usize; 3], values: &[u16]) {
    let store = Arc::new(FilesystemStore::new(root).unwrap());
    let array = ArrayBuilder::new(
        shape.map(|s| s as u64).to_vec(),
        vec![4, 4, 4],
        data_type::uint16(),
        0u16,
    )
    .subchunk_shape(vec![2, 2, 2])
    .bytes_to_bytes_codecs(vec![Arc::new(codec::GzipCodec::new(5).unwrap())])
    .build(store, node)
    .unwrap();
    array.store_metadata().unwrap();
    array
        .store_array_subset(&array.subset_all(), values.to_vec())
        .unwrap();
}

fn u16s(v: &Voxels) -> Vec<u16> {
    match v {
        Voxels::U16(v) => v.clone(),
        other => panic!("expected uint16, got {}", other.type_name()),
    }
}

#[test]
fn a_sharded_gzip_v3_array_reads_as_x_fastest() {
    let d = dir("v3");
    let shape = [9, 10, 13]; // z, y, x: partial edge chunks on every axis
    let values = labels(shape);
    write_v3(&d, "/", shape, &values);
    let vol = volume::load(&d).unwrap();
    assert_eq!(vol.dims, [13, 10, 9]);
    assert_eq!(u16s(&vol.voxels), values);
    assert_eq!(vol.spacing(), [1.0, 1.0, 1.0]);
    let levels = volume::zarr_levels(&d).unwrap();
    assert_eq!(levels.len(), 1);
    let _ = std::fs::remove_dir_all(&d);
}

/// A v2 array by hand: `.zarray`, chunks of 4³ as raw or zlib bytes, chunk (1, 0, 0) missing.
fn write_v2(root: &Path, shape: [usize; 3], values: &[u16], zlib: bool) {
    std::fs::create_dir_all(root).unwrap();
    let compressor = if zlib {
        r#"{"id": "zlib", "level": 5}"#
    } else {
        "null"
    };
    let meta = format!(
        r#"{{"zarr_format": 2, "shape": [{}, {}, {}], "chunks": [4, 4, 4], "dtype": "<u2",
            "compressor": {compressor}, "fill_value": 0, "order": "C", "filters": null}}"#,
        shape[0], shape[1], shape[2]
    );
    std::fs::write(root.join(".zarray"), meta).unwrap();
    let grid = shape.map(|s| s.div_ceil(4));
    for cz in 0..grid[0] {
        for cy in 0..grid[1] {
            for cx in 0..grid[2] {
                if (cz, cy, cx) == (1, 0, 0) {
                    continue; // missing: reads as the fill value
                }
                let mut bytes = Vec::new();
                for z in 0..4 {
                    for y in 0..4 {
                        for x in 0..4 {
                            let (gz, gy, gx) = (cz * 4 + z, cy * 4 + y, cx * 4 + x);
                            let v = if gz < shape[0] && gy < shape[1] && gx < shape[2] {
                                values[(gz * shape[1] + gy) * shape[2] + gx]
                            } else {
                                0
                            };
                            bytes.extend_from_slice(&v.to_le_bytes());
                        }
                    }
                }
                if zlib {
                    let mut e =
                        flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(5));
                    e.write_all(&bytes).unwrap();
                    bytes = e.finish().unwrap();
                }
                std::fs::write(root.join(format!("{cz}.{cy}.{cx}")), bytes).unwrap();
            }
        }
    }
}

#[test]
fn v2_arrays_raw_and_zlib_with_a_missing_chunk() {
    for zlib in [false, true] {
        let d = dir(if zlib { "v2z" } else { "v2" });
        let shape = [9, 10, 13];
        let values = labels(shape);
        write_v2(&d, shape, &values, zlib);
        let vol = volume::load(&d).unwrap();
        assert_eq!(vol.dims, [13, 10, 9]);
        let got = u16s(&vol.voxels);
        for z in 0..9 {
            for y in 0..10 {
                for x in 0..13 {
                    let i = (z * 10 + y) * 13 + x;
                    let missing = (4..8).contains(&z) && y < 4 && x < 4;
                    assert_eq!(got[i], if missing { 0 } else { values[i] }, "{z} {y} {x}");
                }
            }
        }
        let _ = std::fs::remove_dir_all(&d);
    }
}

/// An OME-Zarr image: levels 0 and 1 (half resolution), scale and translation per level and
/// for the whole multiscale; 0.5 in `attributes.ome`, 0.4 in `attributes` directly.
fn write_ome(root: &Path, v05: bool) -> Vec<u16> {
    let shape = [9, 10, 13];
    let fine = labels(shape);
    let half = [5, 5, 7];
    let mut coarse = vec![0u16; half.iter().product()];
    for z in 0..half[0] {
        for y in 0..half[1] {
            for x in 0..half[2] {
                coarse[(z * half[1] + y) * half[2] + x] = fine[((2 * z) * 10 + 2 * y) * 13 + 2 * x];
            }
        }
    }
    write_v3(root, "/0", shape, &fine);
    write_v3(root, "/1", half, &coarse);
    let ms = serde_json::json!([{
        "version": "0.4",
        "axes": [{"name": "z", "type": "space"}, {"name": "y", "type": "space"},
                 {"name": "x", "type": "space"}],
        "datasets": [
            {"path": "0", "coordinateTransformations": [
                {"type": "scale", "scale": [2.0, 0.5, 0.25]},
                {"type": "translation", "translation": [1.0, 2.0, 3.0]}]},
            {"path": "1", "coordinateTransformations": [
                {"type": "scale", "scale": [4.0, 1.0, 0.5]}]}
        ],
        "coordinateTransformations": [{"type": "scale", "scale": [10.0, 10.0, 10.0]}]
    }]);
    let mut attrs = serde_json::Map::new();
    if v05 {
        attrs.insert(
            "ome".into(),
            serde_json::json!({"version": "0.5", "multiscales": ms}),
        );
    } else {
        attrs.insert("multiscales".into(), ms);
    }
    let store = Arc::new(FilesystemStore::new(root).unwrap());
    GroupBuilder::new()
        .attributes(attrs)
        .build(store, "/")
        .unwrap()
        .store_metadata()
        .unwrap();
    coarse
}

#[test]
fn ome_multiscales_give_levels_and_affines() {
    for v05 in [true, false] {
        let d = dir(if v05 { "ome05" } else { "ome04" });
        let coarse = write_ome(&d, v05);
        let levels = volume::zarr_levels(&d).unwrap();
        assert_eq!(levels.len(), 2);
        assert_eq!(levels[0].dims, [13, 10, 9]);
        assert_eq!(levels[1].dims, [7, 5, 5]);
        let vol = volume::load(&d).unwrap();
        // x: scale 0.25 · 10, then translation 3 · 10; z: 2 · 10, translation 1 · 10.
        assert_eq!(vol.spacing(), [2.5, 5.0, 20.0]);
        let origin = vol.affine.transform_point3(DVec3::ZERO);
        assert_eq!(origin, DVec3::new(30.0, 20.0, 10.0));
        let one = volume::load_options_with(
            &d,
            &ReadOptions { level: Some(1) },
            |_, _| Ok(()),
            &tricast::progress::NoProgress,
        )
        .unwrap();
        assert_eq!(one.dims, [7, 5, 5]);
        assert_eq!(one.spacing(), [5.0, 10.0, 40.0]);
        assert_eq!(u16s(&one.voxels), coarse);
        let e = volume::load_options_with(
            &d,
            &ReadOptions { level: Some(2) },
            |_, _| Ok(()),
            &tricast::progress::NoProgress,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("2 levels"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}

fn tricast(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tricast"))
        .args(args)
        .output()
        .expect("run tricast");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn the_cli_lists_levels_and_renders_one() {
    let d = dir("cli");
    write_ome(&d, true);
    let path = d.to_str().unwrap();
    let (ok, out, err) = tricast(&["info", path]);
    assert!(ok, "{err}");
    assert!(out.contains("levels:     2"), "{out}");
    assert!(out.contains("1: 1        7×5×5"), "{out}");
    let png = d.join("one.png");
    let (ok, _, err) = tricast(&[
        "render",
        path,
        "--level",
        "1",
        "--labels",
        "all",
        "--backend",
        "cpu",
        "--size",
        "40x30",
        "-o",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(err.contains("7×5×5"), "{err}");
    assert!(png.exists());
    let (ok, _, err) = tricast(&["render", path, "--level", "5", "--backend", "cpu"]);
    assert!(
        !ok && err.contains("--level 5") && err.lines().count() == 1,
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn broken_stores_are_one_line_errors() {
    // A chunk that fails to decode.
    let d = dir("broken");
    let shape = [9, 10, 13];
    write_v2(&d, shape, &labels(shape), true);
    std::fs::write(d.join("0.0.0"), b"not zlib at all").unwrap();
    let e = volume::load(&d).unwrap_err().to_string();
    assert!(e.contains("chunk [0, 0, 0]") && !e.contains('\n'), "{e}");
    // Inconsistent metadata.
    std::fs::write(d.join(".zarray"), r#"{"zarr_format": 2, "shape": [9, 10]}"#).unwrap();
    let e = volume::load(&d).unwrap_err().to_string();
    assert!(e.contains(d.to_str().unwrap()) && !e.contains('\n'), "{e}");
    // Two channels.
    let c = dir("channels");
    let store = Arc::new(FilesystemStore::new(&c).unwrap());
    let a = ArrayBuilder::new(vec![2, 4, 4, 4], vec![1, 4, 4, 4], data_type::uint8(), 0u8)
        .build(store, "/")
        .unwrap();
    a.store_metadata().unwrap();
    let e = volume::load(&c).unwrap_err().to_string();
    assert!(e.contains("axis 0 has size 2"), "{e}");
    // A directory that is no Zarr store, and --level on a NIfTI file.
    let empty = dir("empty.zarr");
    let e = volume::load(&empty).unwrap_err().to_string();
    assert!(e.contains("not a Zarr array or group"), "{e}");
    let e = volume::load(&std::env::temp_dir()).unwrap_err().to_string();
    assert!(e.contains("a Zarr / OME-Zarr directory"), "{e}");
    let nii = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/bunny_64.nii.gz");
    let e = volume::load_options_with(
        &nii,
        &ReadOptions { level: Some(0) },
        |_, _| Ok(()),
        &tricast::progress::NoProgress,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("(OME-Zarr) only"), "{e}");
    for p in [d, c, empty] {
        let _ = std::fs::remove_dir_all(p);
    }
}

#[test]
fn make_blob_writes_the_same_mask_as_npy_and_zarr() {
    let d = dir("blob");
    let (npy, zarr) = (d.join("b.npy"), d.join("b.zarr"));
    for out in [&npy, &zarr] {
        let (ok, _, err) = tricast(&["make-blob", "72", "-o", out.to_str().unwrap()]);
        assert!(ok, "{err}");
    }
    let (a, b) = (volume::load(&npy).unwrap(), volume::load(&zarr).unwrap());
    assert_eq!(a.dims, b.dims);
    let (Voxels::U8(a), Voxels::U8(b)) = (&a.voxels, &b.voxels) else {
        panic!("uint8 expected");
    };
    assert_eq!(a, b);
    assert!(a.iter().any(|&v| v != 0));
    // An existing directory is not replaced.
    let (ok, _, err) = tricast(&["make-blob", "16", "-o", zarr.to_str().unwrap()]);
    assert!(!ok && err.contains("exists"), "{err}");
    // Another extension would name a file of another format: refused, nothing written.
    let nifti = d.join("b.nii.gz");
    let (ok, _, err) = tricast(&["make-blob", "16", "-o", nifti.to_str().unwrap()]);
    assert!(!ok && err.contains(".npy file or a .zarr"), "{err}");
    assert!(!nifti.exists());
    let _ = std::fs::remove_dir_all(&d);
}

/// Chunks not stored read as the fill value, and the reader says so once, with how many: reading the
/// whole array (`render`), box by box (`preprocess --chunk`); a complete array says nothing.
#[test]
fn missing_chunks_are_said_once() {
    let d = dir("missing");
    let arr = d.join("a.zarr");
    write_v2(&arr, [9, 10, 13], &labels([9, 10, 13]), true);
    let (path, png, store) = (arr.to_str().unwrap(), d.join("a.png"), d.join("a.tricast"));
    let said = "a.zarr: 1 of 36 chunks are not stored; they read as the fill value";
    let render = |input: &str| -> String {
        let out = png.to_str().unwrap();
        let (ok, _, err) = tricast(&[
            "render", input, "--field", "gray", "--size", "32x32", "-o", out,
        ]);
        assert!(ok, "{err}");
        err
    };
    let err = render(path);
    assert_eq!(err.matches(said).count(), 1, "{err}");
    let (ok, _, err) = tricast(&[
        "preprocess",
        path,
        "--field",
        "gray",
        "--chunk",
        "8",
        "-o",
        store.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert_eq!(err.matches(said).count(), 1, "{err}");
    let whole = d.join("whole.zarr");
    let (ok, _, err) = tricast(&["make-blob", "16", "-o", whole.to_str().unwrap()]);
    assert!(ok, "{err}");
    let err = render(whole.to_str().unwrap());
    assert!(!err.contains("chunks are not stored"), "{err}");
    let _ = std::fs::remove_dir_all(&d);
}
