//! Raw data with a JSON sidecar.

use super::*;

fn sidecar(dims: [u64; 3], dtype: &str) -> Value {
    json!({
        "file": "v.raw",
        "dims": dims,
        "dtype": dtype,
        "order": "x fastest (Fortran), index [x,y,z]",
        "spacing": [1.0, 2.0, 3.0],
    })
}

fn write_json(dir: &Path, name: &str, v: &Value) -> PathBuf {
    write(
        dir,
        name,
        serde_json::to_string_pretty(v).unwrap().as_bytes(),
    )
}

#[test]
fn raw_reads_all_dtypes() {
    let dir = scratch("raw_ok");
    let values = [0.0f64, 1.0, 2.0, 3.0, 4.0, 5.0];
    for dtype in ["uint8", "int16", "uint16", "int32", "float32"] {
        let bytes: Vec<u8> = values
            .iter()
            .flat_map(|&v| match dtype {
                "uint8" => vec![v as u8],
                "int16" => (v as i16 - 2).to_le_bytes().to_vec(),
                "uint16" => (v as u16 * 1000).to_le_bytes().to_vec(),
                "int32" => (v as i32 * 100_000).to_le_bytes().to_vec(),
                _ => (v as f32 * 0.5).to_le_bytes().to_vec(),
            })
            .collect();
        write(&dir, "v.raw", &bytes);
        let j = write_json(&dir, "v.json", &sidecar([3, 2, 1], dtype));
        let vol = load(&j).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(vol.dims, [3, 2, 1]);
        assert_eq!(vol.voxels.type_name(), dtype);
        assert_eq!(vol.spacing(), [1.0, 2.0, 3.0]);
        let scale = match dtype {
            "uint16" => 1000.0,
            "int32" => 100_000.0,
            "float32" => 0.5,
            _ => 1.0,
        };
        let off = if dtype == "int16" { -2.0 } else { 0.0 };
        for (i, v) in values.iter().enumerate() {
            assert_eq!(vol.voxels.get(i), v * scale + off, "{dtype}");
        }
        // Through the .raw path too.
        let vol2 = load(&dir.join("v.raw")).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(vol2.dims, vol.dims);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn raw_errors_stay_on_one_line() {
    // Found by fuzzing the raw reader: a quoted value with a newline made a two-line error.
    let dir = scratch("raw_newline");
    write(&dir, "v.raw", &[1u8; 6]);
    let mut v = sidecar([3, 2, 1], "uint8");
    v["endian"] = json!("big\nlittle");
    let j = write_json(&dir, "v.json", &v);
    let msg = match load(&j) {
        Ok(_) => panic!("a bad byte order must fail"),
        Err(e) => e.to_string(),
    };
    assert!(!msg.contains('\n'), "{msg}");
    assert!(msg.contains("unknown byte order \"big\\nlittle\""), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn raw_hostile_inputs() {
    let dir = scratch("raw_bad");
    write(&dir, "v.raw", &[1u8; 24]);

    // Wrong sizes: too short, too long, wrong dtype width.
    for (dims, dtype) in [
        ([5u64, 5, 1], "uint8"),
        ([2, 2, 2], "uint8"),
        ([2, 2, 2], "int32"),
    ] {
        let j = write_json(&dir, "v.json", &sidecar(dims, dtype));
        let raw = dir.join("v.raw");
        let msg = match load(&j) {
            Ok(_) => panic!("{dims:?} {dtype}: expected a size error"),
            Err(e) => e.to_string(),
        };
        assert!(msg.contains(&raw.display().to_string()), "{msg}");
        assert!(
            msg.contains("expected") && msg.contains("file has 24 bytes"),
            "{msg}"
        );
    }
    // Huge dims: refused before opening or allocating anything.
    let big = (1u64 << 31) - 1;
    let j = write_json(&dir, "v.json", &sidecar([big, big, big], "uint8"));
    let t = Instant::now();
    assert!(expect_err(&j, "huge").contains("too large"));
    assert!(t.elapsed() < Duration::from_secs(1));

    let base = sidecar([2, 3, 4], "uint8");
    let mut cases: Vec<(Value, &str)> = Vec::new();
    for k in ["dims", "dtype"] {
        let mut v = base.clone();
        v.as_object_mut().unwrap().remove(k);
        cases.push((v, k));
    }
    let mut v = base.clone();
    v.as_object_mut().unwrap().remove("spacing");
    cases.push((v, "spacing"));
    for (k, val, want) in [
        ("dims", json!([2, 3]), "dims"),
        ("dims", json!([2, 0, 4]), "dims"),
        ("dims", json!([2, -3, 4]), "dims"),
        ("dims", json!([2, 3.5, 4]), "dims"),
        ("dims", json!("2x3x4"), "dims"),
        ("dtype", json!("complex128"), "complex128"),
        ("dtype", json!(8), "dtype"),
        ("spacing", json!([1, 1, 0]), "spacing"),
        ("spacing", json!([1, 1]), "spacing"),
        ("spacing", json!([1, "a", 1]), "spacing"),
        ("order", json!("C (z fastest)"), "order"),
        ("file", json!(7), "file"),
        (
            "affine_voxel_centre_to_world",
            json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]),
            "singular",
        ),
        (
            "affine_voxel_centre_to_world",
            json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]),
            "4 rows",
        ),
        (
            "affine_voxel_centre_to_world",
            json!([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 1]]),
            "last row",
        ),
    ] {
        let mut v = base.clone();
        v[k] = val;
        cases.push((v, want));
    }
    for (i, (v, want)) in cases.iter().enumerate() {
        let j = write_json(&dir, &format!("c{i}.json"), v);
        let msg = expect_err(&j, want);
        assert!(msg.contains(want), "{v}: {msg}");
    }

    // Bad JSON, JSON that is not an object, empty file.
    for (i, text) in [
        "{\"dims\": [1, 2, 3",
        "[1, 2, 3]",
        "",
        "nul",
        "{\"dims\": [1,1,1],}",
    ]
    .iter()
    .enumerate()
    {
        let j = write(&dir, &format!("bad{i}.json"), text.as_bytes());
        assert!(expect_err(&j, "bad json").contains("JSON"));
    }
    // Missing raw file; a .raw without a sidecar.
    let mut v = base.clone();
    v["file"] = json!("nowhere.raw");
    let j = write_json(&dir, "missing.json", &v);
    let msg = match load(&j) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    };
    assert!(
        msg.contains("nowhere.raw") && msg.contains("cannot open"),
        "{msg}"
    );
    let lonely = write(&dir, "lonely.raw", &[0; 8]);
    assert!(expect_err(&lonely, "no sidecar").contains("lonely.json"));
    // NaN in float data.
    let mut bytes = Vec::new();
    for i in 0..24 {
        let v = if i == 7 { f32::NAN } else { 1.0 };
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    write(&dir, "v.raw", &bytes);
    let j = write_json(&dir, "f.json", &sidecar([2, 3, 4], "float32"));
    let msg = match load(&j) {
        Ok(_) => panic!("expected a NaN error"),
        Err(e) => e.to_string(),
    };
    assert!(msg.contains("NaN") && msg.contains("v.raw"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}
