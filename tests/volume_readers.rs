//! Volume readers: the shipped data files, the raw + JSON format, and hostile inputs (written
//! at runtime to a temporary directory) that must give a one-line error naming the file, never
//! a panic, a hang, or a huge allocation.

use flate2::write::GzEncoder;
use flate2::Compression;
use serde_json::{json, Value};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tricast::volume::{load, MaskRule, Volume, VolumeInfo, Voxels};

mod common;
use common::{expect_err, gzip, root, write};

/// A fresh, empty scratch directory for one test of this file.
fn scratch(name: &str) -> PathBuf {
    common::scratch("volume_readers", name)
}

fn data_files() -> Vec<PathBuf> {
    let mut v = Vec::new();
    for dir in ["tests/data", "assets"] {
        for e in std::fs::read_dir(root().join(dir)).expect("read data dir") {
            let p = e.expect("dir entry").path();
            if p.to_string_lossy().ends_with(".nii.gz") {
                v.push(p);
            }
        }
    }
    v.sort();
    v
}

fn sidecar_of(nii_gz: &Path) -> Value {
    let s = nii_gz.to_string_lossy();
    let json = PathBuf::from(s.trim_end_matches(".nii.gz").to_string() + ".json");
    serde_json::from_str(&std::fs::read_to_string(&json).expect("read sidecar"))
        .expect("parse sidecar")
}

// ---------------------------------------------------------------------------------------------
// A minimal little-endian NIfTI-1 writer for building test files.

fn set_i16(h: &mut [u8], o: usize, v: i16) {
    h[o..o + 2].copy_from_slice(&v.to_le_bytes());
}
fn set_i32(h: &mut [u8], o: usize, v: i32) {
    h[o..o + 4].copy_from_slice(&v.to_le_bytes());
}
fn set_f32(h: &mut [u8], o: usize, v: f32) {
    h[o..o + 4].copy_from_slice(&v.to_le_bytes());
}

/// 352 bytes: header with identity sform, unit pixdim, vox_offset 352, then the 4-byte
/// extension flag (zero).
fn header(dims: [i16; 3], datatype: i16, bitpix: i16) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    set_i32(&mut h, 0, 348);
    set_i16(&mut h, 40, 3);
    for (i, d) in dims.iter().enumerate() {
        set_i16(&mut h, 42 + 2 * i, *d);
    }
    for i in 4..8 {
        set_i16(&mut h, 40 + 2 * i, 1);
    }
    set_i16(&mut h, 70, datatype);
    set_i16(&mut h, 72, bitpix);
    for i in 0..4 {
        set_f32(&mut h, 76 + 4 * i, 1.0);
    }
    set_f32(&mut h, 108, 352.0);
    set_f32(&mut h, 112, 1.0);
    set_i16(&mut h, 254, 1);
    set_f32(&mut h, 280, 1.0);
    set_f32(&mut h, 300, 1.0);
    set_f32(&mut h, 320, 1.0);
    h[344..348].copy_from_slice(b"n+1\0");
    h
}

/// An 8x8x8 uint8 ball, as a complete `.nii` byte string.
fn small_nii() -> Vec<u8> {
    let mut f = header([8, 8, 8], 2, 8);
    for k in 0..8i32 {
        for j in 0..8i32 {
            for i in 0..8i32 {
                let r2 = (i - 4).pow(2) + (j - 4).pow(2) + (k - 4).pow(2);
                f.push(u8::from(r2 <= 6));
            }
        }
    }
    f
}

// ---------------------------------------------------------------------------------------------
// Shipped data.

#[test]
fn every_data_file_matches_its_sidecar() {
    let files = data_files();
    assert!(
        files.len() >= 6,
        "expected the shipped .nii.gz files, found {files:?}"
    );
    for p in files {
        let side = sidecar_of(&p);
        let vol = load(&p).unwrap_or_else(|e| panic!("{e}"));
        let dims: Vec<usize> = side["dims"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(vol.dims.to_vec(), dims, "{}", p.display());
        assert_eq!(vol.voxels.len(), vol.len());
        let rows = side["affine_voxel_centre_to_world"].as_array().unwrap();
        for (r, row) in rows.iter().enumerate() {
            for (c, want) in row.as_array().unwrap().iter().enumerate() {
                let got = vol.affine.row(r)[c];
                let want = want.as_f64().unwrap();
                assert!(
                    (got - want).abs() < 1e-4,
                    "{}: affine[{r}][{c}] = {got}, sidecar says {want}",
                    p.display()
                );
            }
        }
        let mask = vol
            .mask(MaskRule::NonZero)
            .unwrap_or_else(|e| panic!("{e}"));
        let frac = side["fraction_nonzero"].as_f64().unwrap();
        let expected = frac * vol.len() as f64;
        let got = mask.count_inside() as f64;
        assert!(
            (got - expected).abs() <= 0.5 + 1e-9 * expected,
            "{}: {got} inside, sidecar says {expected}",
            p.display()
        );

        let info = VolumeInfo::of(&vol, MaskRule::NonZero);
        assert_eq!(info.inside, mask.count_inside());
        assert!(info.surface_voxels > 0 && info.surface_voxels < info.inside);
        assert!(info.bbox_index.is_some());
        let text = info.to_string();
        assert!(
            text.contains(&format!("{} x {} x {}", dims[0], dims[1], dims[2])),
            "{text}"
        );
    }
}

#[test]
fn atlas_labels_are_listed() {
    let p = root().join("tests/data/dk_atlas_labels_1mm.nii.gz");
    let vol = load(&p).unwrap_or_else(|e| panic!("{e}"));
    assert!(matches!(vol.voxels, Voxels::U8(_)));
    let info = VolumeInfo::of(&vol, MaskRule::Label(17));
    let labels: Vec<i64> = info.labels().iter().map(|l| l.0).collect();
    assert_eq!(labels, (0..=83).collect::<Vec<i64>>());
    let total: usize = info.labels().iter().map(|l| l.1).sum();
    assert_eq!(total, vol.len());
    let n17 = info.labels().iter().find(|l| l.0 == 17).unwrap().1;
    assert_eq!(info.inside, n17);
    assert_eq!(vol.mask(MaskRule::Label(17)).unwrap().count_inside(), n17);
    assert!(vol.mask(MaskRule::Label(84)).is_err());
}

fn same_masks(a: &Volume, b: &Volume) {
    assert_eq!(a.dims, b.dims);
    assert!(a.affine.abs_diff_eq(b.affine, 1e-6));
    let ma = a.mask(MaskRule::NonZero).unwrap();
    let mb = b.mask(MaskRule::NonZero).unwrap();
    assert!(
        ma.inside == mb.inside,
        "{} and {} differ",
        a.source.display(),
        b.source.display()
    );
}

#[test]
fn nifti_and_raw_give_identical_masks() {
    for stem in ["analytic_sphere_64", "analytic_torus_64"] {
        let d = root().join("tests/data");
        let nii = load(&d.join(format!("{stem}.nii.gz"))).unwrap_or_else(|e| panic!("{e}"));
        let from_json = load(&d.join(format!("{stem}.json"))).unwrap_or_else(|e| panic!("{e}"));
        let from_raw = load(&d.join(format!("{stem}.raw"))).unwrap_or_else(|e| panic!("{e}"));
        same_masks(&nii, &from_json);
        same_masks(&nii, &from_raw);
    }
}

#[test]
fn plain_gzip_and_big_endian_agree() {
    let dir = scratch("variants");
    let le = small_nii();
    let a = load(&write(&dir, "a.nii", &le)).unwrap();
    let b = load(&write(&dir, "b.nii.gz", &gzip(&le))).unwrap();
    // Compression is detected from the content: a plain file named .nii.gz still reads.
    let c = load(&write(&dir, "c.nii.gz", &le)).unwrap();
    // Big-endian copy: swap the header fields we set (all 2- or 4-byte), data is uint8.
    let mut be = le.clone();
    for o in [0usize, 108, 112, 280, 300, 320] {
        be[o..o + 4].reverse();
    }
    for o in (40..56).step_by(2).chain([70, 72, 254]) {
        be[o..o + 2].reverse();
    }
    for o in (76..92).step_by(4) {
        be[o..o + 4].reverse();
    }
    let d = load(&write(&dir, "d.nii", &be)).unwrap();
    for v in [&b, &c, &d] {
        same_masks(&a, v);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// Hostile NIfTI inputs.

#[test]
fn truncated_files() {
    let dir = scratch("truncated");
    let full = small_nii();
    for cut in [
        0usize,
        1,
        10,
        100,
        347,
        348,
        351,
        352,
        353,
        352 + 256,
        full.len() - 1,
    ] {
        let p = write(&dir, &format!("cut{cut}.nii"), &full[..cut]);
        let msg = expect_err(&p, "truncated .nii");
        assert!(msg.contains("truncated") || msg.contains("empty"), "{msg}");
        if cut >= 348 {
            assert!(
                msg.contains("expected 512 bytes of voxel data after offset 352"),
                "{msg}"
            );
        }
        let p = write(&dir, &format!("cut{cut}.nii.gz"), &gzip(&full[..cut]));
        let msg = expect_err(&p, "truncated .nii.gz content");
        assert!(msg.contains("truncated") || msg.contains("empty"), "{msg}");
    }
    // Truncated compressed stream (cut inside the gzip data or its trailer).
    let gz = gzip(&full);
    for cut in [1usize, 5, 10, 20, gz.len() / 2, gz.len() - 20] {
        let p = write(&dir, &format!("gzcut{cut}.nii.gz"), &gz[..cut]);
        expect_err(&p, "truncated gzip stream");
    }
    // Only the 8-byte trailer (CRC, size) missing: all the data is there, and the reader stops
    // after the bytes the header promised, so this may load; it must not panic.
    for cut in [gz.len() - 8, gz.len() - 1] {
        let p = write(&dir, &format!("gzcut{cut}.nii.gz"), &gz[..cut]);
        if let Err(e) = load(&p) {
            assert!(e.to_string().contains(&p.display().to_string()));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn lying_header_data_shorter_than_dims() {
    let dir = scratch("lying");
    let mut f = header([64, 64, 64], 2, 8);
    f.extend(std::iter::repeat_n(1u8, 1000));
    let p = write(&dir, "lie.nii", &f);
    let msg = expect_err(&p, "lying .nii");
    assert!(
        msg.contains("truncated: expected 262144 bytes of voxel data after offset 352, found 1000"),
        "{msg}"
    );
    let p = write(&dir, "lie.nii.gz", &gzip(&f));
    let msg = expect_err(&p, "lying .nii.gz");
    assert!(msg.contains("found 1000"), "{msg}");
    // vox_offset beyond the end of the file.
    let mut f = small_nii();
    set_f32(&mut f, 108, 4096.0);
    let p = write(&dir, "offset.nii", &f);
    assert!(expect_err(&p, "vox_offset past end").contains("truncated"));
    let p = write(&dir, "offset.nii.gz", &gzip(&f));
    assert!(expect_err(&p, "vox_offset past end gz").contains("truncated"));
    // Trailing bytes after the data are ignored.
    let mut f = small_nii();
    f.extend_from_slice(&[9; 100]);
    assert!(load(&write(&dir, "long.nii", &f)).is_ok());
    assert!(load(&write(&dir, "long.nii.gz", &gzip(&f))).is_ok());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_dimensions_fail_fast() {
    let dir = scratch("dims");
    let cases: [([i16; 3], &str); 6] = [
        ([0, 8, 8], "at least 1"),
        ([8, -1, 8], "at least 1"),
        ([8, 8, -32768], "at least 1"),
        ([32767, 32767, 32767], "too large"),
        ([32767, 32767, 16], "too large"),
        ([4096, 4096, 1024], "too large"),
    ];
    for (i, (dims, want)) in cases.iter().enumerate() {
        for dt in [(2i16, 8i16), (16, 32)] {
            let mut f = header(*dims, dt.0, dt.1);
            f.extend_from_slice(&[0; 64]);
            let t = Instant::now();
            let p = write(&dir, &format!("d{i}_{}.nii", dt.0), &f);
            let msg = expect_err(&p, "bad dims");
            assert!(msg.contains(want), "{dims:?}: {msg}");
            let p = write(&dir, &format!("d{i}_{}.nii.gz", dt.0), &gzip(&f));
            let msg = expect_err(&p, "bad dims gz");
            assert!(msg.contains(want), "{dims:?}: {msg}");
            assert!(
                t.elapsed() < Duration::from_secs(2),
                "{dims:?} took {:?}",
                t.elapsed()
            );
        }
    }
    let mut f = small_nii();
    set_i16(&mut f, 42, 32767);
    set_i16(&mut f, 44, 32767);
    set_i16(&mut f, 46, 32767);
    let msg = expect_err(&write(&dir, "huge.nii", &f), "huge");
    assert!(
        msg.contains("32767x32767x32767 (35181150961663 voxels) are too large"),
        "{msg}"
    );
    // dim[0] and extra dimensions.
    for (nd, d4, want) in [
        (2i16, 1i16, "dim[0] = 2"),
        (0, 1, "dim[0] = 0"),
        (8, 1, "dim[0] = 8"),
        (-3, 1, "dim[0] = -3"),
        (4, 5, "single 3D volume"),
        (4, 0, "single 3D volume"),
    ] {
        let mut f = small_nii();
        set_i16(&mut f, 40, nd);
        set_i16(&mut f, 48, d4);
        let msg = expect_err(&write(&dir, &format!("nd{nd}_{d4}.nii"), &f), "dim[0]");
        assert!(msg.contains(want), "{msg}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unsupported_datatypes() {
    let dir = scratch("dtype");
    for (code, name) in [
        (0i16, "DT_UNKNOWN"),
        (1, "binary"),
        (32, "complex64"),
        (128, "rgb24"),
        (1280, "uint64"),
        (1536, "float128"),
        (2304, "rgba32"),
        (-5, "not a NIfTI"),
        (3, "not a NIfTI"),
    ] {
        let mut f = header([2, 2, 2], code, 8);
        f.extend_from_slice(&[0; 256]);
        let msg = expect_err(&write(&dir, &format!("t{code}.nii"), &f), "datatype");
        assert!(
            msg.contains(&format!("datatype {code}")) && msg.contains(name),
            "{msg}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_voxel_sizes_and_affines() {
    let dir = scratch("affine");
    let mut n = 0;
    let mut check = |f: &[u8], want: &str| {
        n += 1;
        let msg = expect_err(&write(&dir, &format!("a{n}.nii"), f), want);
        assert!(msg.contains(want), "{want}: {msg}");
    };
    for (qform, bad) in [
        (0i16, f32::NAN),
        (0, 0.0),
        (0, -1.0),
        (1, f32::NAN),
        (1, 0.0),
        (1, f32::INFINITY),
    ] {
        let mut f = small_nii();
        set_i16(&mut f, 254, 0); // no sform: pixdim is used
        set_i16(&mut f, 252, qform);
        set_f32(&mut f, 84, bad); // pixdim[2]
        check(&f, "pixdim");
    }
    // A NaN pixdim is harmless when the sform supplies the affine.
    let mut f = small_nii();
    set_f32(&mut f, 84, f32::NAN);
    assert!(load(&write(&dir, "sform_ok.nii", &f)).is_ok());

    let mut f = small_nii();
    set_f32(&mut f, 296, f32::NAN); // srow_y[0]
    check(&f, "non-finite");
    let mut f = small_nii();
    set_f32(&mut f, 300, 0.0); // srow_y[1] = 0: singular
    check(&f, "singular");
    let mut f = small_nii();
    set_i16(&mut f, 254, 0);
    set_i16(&mut f, 252, 1);
    set_f32(&mut f, 256, 0.9);
    set_f32(&mut f, 260, 0.9); // b² + c² > 1
    check(&f, "quaternion");
    let mut f = small_nii();
    set_i16(&mut f, 254, 0);
    set_i16(&mut f, 252, 1);
    set_f32(&mut f, 268, f32::INFINITY);
    check(&f, "qform offset");
    let mut f = small_nii();
    set_f32(&mut f, 108, 100.0);
    check(&f, "vox_offset");
    let mut f = small_nii();
    set_f32(&mut f, 108, f32::NAN);
    check(&f, "vox_offset");
    let mut f = small_nii();
    set_f32(&mut f, 108, 1e30);
    check(&f, "vox_offset");
    let mut f = small_nii();
    set_f32(&mut f, 112, f32::INFINITY);
    check(&f, "scl_slope");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn not_nifti_at_all() {
    let dir = scratch("garbage");
    let mut f = small_nii();
    f[344..348].copy_from_slice(b"ni1\0");
    assert!(expect_err(&write(&dir, "pair.nii", &f), "ni1").contains("ni1"));
    let mut f = small_nii();
    f[344..348].copy_from_slice(b"abcd");
    assert!(expect_err(&write(&dir, "magic.nii", &f), "magic").contains("magic"));
    let mut f = small_nii();
    set_i32(&mut f, 0, 540);
    assert!(expect_err(&write(&dir, "n2.nii", &f), "nifti2").contains("NIfTI-2"));
    let mut f = small_nii();
    set_i32(&mut f, 0, 12345);
    assert!(expect_err(&write(&dir, "size.nii", &f), "sizeof_hdr").contains("sizeof_hdr"));
    // Pseudo-random bytes, zeros, and a gzip magic followed by junk.
    let mut x: u32 = 12345;
    let junk: Vec<u8> = (0..5000)
        .map(|_| {
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
            (x >> 16) as u8
        })
        .collect();
    expect_err(&write(&dir, "junk.nii", &junk), "junk");
    expect_err(&write(&dir, "junk.nii.gz", &junk), "junk gz");
    expect_err(&write(&dir, "zeros.nii", &[0; 1000]), "zeros");
    let mut gzjunk = vec![0x1f, 0x8b];
    gzjunk.extend_from_slice(&junk);
    expect_err(&write(&dir, "gzjunk.nii.gz", &gzjunk), "gz junk");
    // A directory with a NIfTI name.
    let sub = dir.join("dir.nii");
    std::fs::create_dir_all(&sub).unwrap();
    expect_err(&sub, "directory");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every header byte set to a few extreme values: each file must load or fail cleanly.
#[test]
fn header_byte_mutations_never_panic() {
    let dir = scratch("mutate");
    let base = small_nii();
    let p = dir.join("m.nii");
    let t = Instant::now();
    for o in 0..352 {
        for v in [0x00u8, 0x7f, 0x80, 0xff] {
            let mut f = base.clone();
            f[o] = v;
            std::fs::write(&p, &f).unwrap();
            if let Err(e) = load(&p) {
                assert!(e.to_string().contains(&p.display().to_string()));
            }
        }
    }
    assert!(
        t.elapsed() < Duration::from_secs(30),
        "took {:?}",
        t.elapsed()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nan_and_inf_voxels_rejected() {
    let dir = scratch("nan");
    for (name, bad, want) in [
        ("nan", f32::NAN, "NaN"),
        ("inf", f32::NEG_INFINITY, "infinite"),
    ] {
        let mut f = header([2, 2, 2], 16, 32);
        for i in 0..8 {
            let v = if i == 5 { bad } else { i as f32 };
            f.extend_from_slice(&v.to_le_bytes());
        }
        let msg = expect_err(&write(&dir, &format!("{name}.nii.gz"), &gzip(&f)), name);
        assert!(msg.contains(want), "{msg}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Header says 64³ uint8, the stream decompresses to 1 GiB: only what the header promises is
/// ever decompressed, so this reads quickly with bounded memory.
#[test]
fn gzip_bomb_is_bounded() {
    let dir = scratch("bomb");
    let p = dir.join("bomb.nii.gz");
    {
        let file = std::fs::File::create(&p).unwrap();
        let mut e = GzEncoder::new(std::io::BufWriter::new(file), Compression::fast());
        e.write_all(&header([64, 64, 64], 2, 8)).unwrap();
        let zeros = vec![0u8; 1 << 20];
        for _ in 0..1024 {
            e.write_all(&zeros).unwrap();
        }
        e.finish().unwrap().flush().unwrap();
    }
    let t = Instant::now();
    match load(&p) {
        Ok(v) => {
            assert_eq!(v.dims, [64, 64, 64]);
            assert_eq!(v.voxels.len(), 64 * 64 * 64);
        }
        Err(e) => assert!(e.to_string().contains(&p.display().to_string())),
    }
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "bomb took {:?}",
        t.elapsed()
    );

    // Same bomb behind a huge vox_offset: refused before decompressing anything.
    let mut h = header([64, 64, 64], 2, 8);
    set_f32(&mut h, 108, 1.0e9);
    let mut e = GzEncoder::new(Vec::new(), Compression::fast());
    e.write_all(&h).unwrap();
    e.write_all(&vec![0u8; 1 << 20]).unwrap();
    let p2 = write(&dir, "bomb2.nii.gz", &e.finish().unwrap());
    assert!(expect_err(&p2, "huge vox_offset").contains("vox_offset"));
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// Raw + JSON sidecar.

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
