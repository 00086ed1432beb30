//! NIfTI-1: hostile inputs (written at runtime by the small writer of the harness).

use super::*;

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
