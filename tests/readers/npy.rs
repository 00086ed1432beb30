//! NumPy `.npy` as `numpy.save` writes it (C and Fortran order, with a sidecar), then hostile
//! inputs.

use super::*;

/// A `.npy` file as `numpy.save` writes it: magic, version, header length, the dict padded
/// with spaces to a multiple of 64 bytes and ended by a newline, then the data.
pub(super) fn npy(
    descr: &str,
    fortran: bool,
    shape: &[usize],
    data: &[u8],
    version: u8,
) -> Vec<u8> {
    let shape_s = match shape {
        [a] => format!("({a},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let py_bool = if fortran { "True" } else { "False" };
    let dict = format!("{{'descr': '{descr}', 'fortran_order': {py_bool}, 'shape': {shape_s}, }}");
    npy_raw(&dict, data, version)
}

fn npy_raw(dict: &str, data: &[u8], version: u8) -> Vec<u8> {
    let prefix = if version == 1 { 10 } else { 12 };
    let mut h = dict.as_bytes().to_vec();
    while !(prefix + h.len() + 1).is_multiple_of(64) {
        h.push(b' ');
    }
    h.push(b'\n');
    let mut f = b"\x93NUMPY".to_vec();
    f.extend_from_slice(&[version, 0]);
    if version == 1 {
        f.extend_from_slice(&(h.len() as u16).to_le_bytes());
    } else {
        f.extend_from_slice(&(h.len() as u32).to_le_bytes());
    }
    f.extend_from_slice(&h);
    f.extend_from_slice(data);
    f
}

/// A non-cubic block of the sphere, dims `[40, 48, 56]`, x fastest.
fn sphere_block() -> ([usize; 3], Vec<u8>) {
    let s = sphere();
    let d = [40, 48, 56];
    let mut v = Vec::with_capacity(d[0] * d[1] * d[2]);
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                v.push(s[(i + 10) + N * ((j + 6) + N * (k + 2))]);
            }
        }
    }
    (d, v)
}

#[test]
fn npy_sphere_c_and_fortran_order() {
    let dir = scratch("npy_sphere");
    let s = sphere();
    for version in [1, 2, 3] {
        for (descr, fortran) in [("|u1", false), ("|u1", true), ("<u1", false), ("|b1", true)] {
            let p = write(&dir, "s.npy", &npy(descr, fortran, &[N, N, N], &s, version));
            let vol = load_ok(&p);
            assert_u8(&vol, [N, N, N], &s);
            assert!(vol.affine.abs_diff_eq(glam::DMat4::IDENTITY, 0.0));
        }
    }
    // Non-cubic: C order shape (Z, Y, X) and Fortran order shape (X, Y, Z) are the same bytes
    // and both load as dims [X, Y, Z].
    let (d, v) = sphere_block();
    let c = load_ok(&write(
        &dir,
        "c.npy",
        &npy("|u1", false, &[d[2], d[1], d[0]], &v, 1),
    ));
    assert_u8(&c, d, &v);
    let f = load_ok(&write(
        &dir,
        "f.npy",
        &npy("|u1", true, &[d[0], d[1], d[2]], &v, 1),
    ));
    assert_u8(&f, d, &v);
    // numpy C order: arr[z, y, x], the last index fastest. Voxel (x, y, z) = (3, 5, 7):
    let (x, y, z) = (3usize, 5usize, 7usize);
    let flat_c = (z * d[1] + y) * d[0] + x;
    assert_eq!(c.voxels.get(c.index(x, y, z)), v[flat_c] as f64);
    // A leading size-1 axis (napari's (1, Z, Y, X)), a trailing one in Fortran order, and
    // Python 2's long suffix in the shape.
    let one = load_ok(&write(
        &dir,
        "one.npy",
        &npy("|u1", false, &[1, d[2], d[1], d[0]], &v, 1),
    ));
    assert_u8(&one, d, &v);
    let one = load_ok(&write(
        &dir,
        "onef.npy",
        &npy("|u1", true, &[d[0], d[1], d[2], 1], &v, 2),
    ));
    assert_u8(&one, d, &v);
    let dict = format!(
        "{{'descr': '|u1', 'fortran_order': False, 'shape': ({}L, {}L, {}L), }}",
        d[2], d[1], d[0]
    );
    assert_u8(
        &load_ok(&write(&dir, "py2.npy", &npy_raw(&dict, &v, 1))),
        d,
        &v,
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn npy_dtypes_and_byte_order() {
    let dir = scratch("npy_types");
    for (kind, code) in [
        ("u8", "u1"),
        ("i8", "i1"),
        ("u16", "u2"),
        ("i16", "i2"),
        ("u32", "u4"),
        ("i32", "i4"),
        ("i64", "i8"),
        ("f32", "f4"),
        ("f64", "f8"),
    ] {
        for big in [false, true] {
            let (bytes, vals) = typed_values(kind, big, 24);
            let order = if code.ends_with('1') {
                "|"
            } else if big {
                ">"
            } else {
                "<"
            };
            let descr = format!("{order}{code}");
            // C order (4, 3, 2) -> dims [2, 3, 4].
            let p = write(
                &dir,
                &format!("{kind}_{big}.npy"),
                &npy(&descr, false, &[4, 3, 2], &bytes, 1),
            );
            let vol = load_ok(&p);
            assert_eq!(vol.dims, [2, 3, 4], "{descr}");
            assert_values(&vol, kind, &vals);
        }
    }
    // bool: any non-zero byte is True.
    let vol = load_ok(&write(
        &dir,
        "b.npy",
        &npy("|b1", false, &[1, 1, 4], &[0, 1, 2, 255], 1),
    ));
    assert_values(&vol, "u8", &[0.0, 1.0, 1.0, 1.0]);
    // int64 and uint32 beyond int32, NaN floats: refused.
    let p = write(
        &dir,
        "i8big.npy",
        &npy("<i8", false, &[1, 1, 1], &(1i64 << 40).to_le_bytes(), 1),
    );
    expect_err_with(&p, "int32 range");
    let p = write(
        &dir,
        "u4big.npy",
        &npy(">u4", false, &[1, 1, 1], &u32::MAX.to_be_bytes(), 1),
    );
    expect_err_with(&p, "int32 range");
    let p = write(
        &dir,
        "nan.npy",
        &npy("<f4", false, &[1, 1, 1], &f32::NAN.to_le_bytes(), 1),
    );
    expect_err_with(&p, "NaN");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn npy_sidecar_spacing_and_affine() {
    let dir = scratch("npy_side");
    let centre = DVec3::new(10.0, -20.0, 30.0);
    let g = aniso_grid(DMat3::IDENTITY, centre);
    let v = g.voxelize(centre, 20.0);
    let [x, y, z] = g.dims;
    let p = write(&dir, "ball.npy", &npy("|u1", false, &[z, y, x], &v, 1));
    let vol = load_ok(&p);
    assert_eq!(vol.spacing(), [1.0, 1.0, 1.0]); // no sidecar yet
    write(
        &dir,
        "ball.json",
        br#"{"spacing": [0.8, 0.8, 2.0], "dims": [64, 64, 26]}"#,
    );
    let vol = load_ok(&p);
    assert_u8(&vol, g.dims, &v);
    assert_eq!(vol.spacing(), [0.8, 0.8, 2.0]);
    let o = g.origin;
    let affine = format!(
        r#"{{"affine_voxel_centre_to_world": [[0.8, 0, 0, {}], [0, 0.8, 0, {}], [0, 0, 2, {}], [0, 0, 0, 1]]}}"#,
        o.x, o.y, o.z
    );
    write(&dir, "ball.json", affine.as_bytes());
    let vol = load_ok(&p);
    assert_round(&vol, centre, 20.0);
    for (side, want) in [
        (
            r#"{"spacing": [0.8, 0.8, 2.0], "dims": [26, 64, 64]}"#,
            "does not match",
        ),
        (r#"{"spacing": [0.8, 0, 2.0]}"#, "positive"),
        (r#"{"spacing": [0.8, 2.0]}"#, "3 finite numbers"),
        (
            r#"{"affine_voxel_centre_to_world": [[1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}"#,
            "singular",
        ),
        (r#"{"other": 1}"#, "neither"),
        ("[1, 2]", "object"),
        ("{", "invalid JSON"),
    ] {
        write(&dir, "ball.json", side.as_bytes());
        let m = expect_err_with(&p, want);
        assert!(m.contains("ball.json"), "{m}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn npy_truncated_lying_and_bad() {
    let dir = scratch("npy_bad");
    let b = small_ball();
    let good = npy("|u1", false, &[8, 8, 8], &b, 1);
    let whole = load_ok(&write(&dir, "whole.npy", &good));
    truncations(&dir, "t.npy", &good, 200, 5, &whole);
    let good3 = npy("|u1", true, &[8, 8, 8], &b, 3);
    truncations(&dir, "t3.npy", &good3, 200, 5, &whole);

    let mut n = 0;
    let mut check = |f: Vec<u8>, want: &str| {
        n += 1;
        let t = Instant::now();
        let p = write(&dir, &format!("b{n}.npy"), &f);
        let m = expect_err(&p, want);
        assert!(m.contains(want), "{want}: {m}");
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "{want}: {:?}",
            t.elapsed()
        );
    };
    // Lying shapes: data shorter and longer than the shape says.
    check(npy("|u1", false, &[8, 8, 9], &b, 1), "truncated");
    check(npy("|u1", false, &[8, 8, 7], &b, 1), "unexpected bytes");
    check(npy("<u2", false, &[8, 8, 8], &b, 1), "truncated");
    // Bad shapes.
    for (shape, want) in [
        ("(0, 8, 8)", "at least 1"),
        ("(8, -8, 8)", "negative"),
        ("(8, 8)", "2 dimensions"),
        ("(512,)", "1 dimensions"),
        ("()", "0 dimensions"),
        ("(2, 8, 8, 8)", "single 3D volume"),
        ("(8, 8, 8, 1, 1)", "5 dimensions"),
        ("(4294967296, 4294967296, 4294967296)", "too large"),
        ("(2049, 2048, 2048)", "too large"),
        (
            "(99999999999999999999999999999999999999999, 1, 1)",
            "bad integer",
        ),
        ("(8, 8.0, 8)", "expected ','"),
        ("'8 8 8'", "not a tuple"),
    ] {
        let dict = format!("{{'descr': '|u1', 'fortran_order': False, 'shape': {shape}, }}");
        check(npy_raw(&dict, &b, 1), want);
    }
    // Unsupported dtypes.
    for (d, want) in [
        ("<u8", "uint64"),
        ("<f2", "float16"),
        ("<c8", "complex"),
        ("|O", "objects"),
        ("<U10", "unsupported dtype"),
        ("|S3", "unsupported dtype"),
        ("|V4", "unsupported dtype"),
        ("<M8[ns]", "unsupported dtype"),
        ("|u2", "'|'"),
        ("", "unsupported dtype"),
    ] {
        check(npy(d, false, &[8, 8, 8], &b, 1), want);
    }
    check(
        npy_raw(
            "{'descr': [('a', '<u1')], 'fortran_order': False, 'shape': (8, 8, 8), }",
            &b,
            1,
        ),
        "structured",
    );
    // Garbage headers.
    for (dict, want) in [
        ("{'descr': '|u1', 'shape': (8, 8, 8), }", "fortran_order"),
        (
            "{'descr': '|u1', 'fortran_order': 1, 'shape': (8, 8, 8), }",
            "True or False",
        ),
        (
            "{'descr': '|u1', 'fortran_order': False, 'shape': (8, 8, 8), 'x': 0}",
            "unexpected key",
        ),
        (
            "{'descr': '|u1', 'fortran_order': False, 'shape': (8, 8, 8)",
            "expected",
        ),
        (
            "{'descr': '|u1, 'fortran_order': False, 'shape': (8, 8, 8)}",
            "expected",
        ),
        ("['descr', '|u1']", "not a dict"),
        ("", "unexpected character"),
        ("{descr: '|u1'}", "unexpected"),
        (
            "{'descr': '|u1', 'fortran_order': False, 'shape': (8, 8, 8)} junk",
            "after",
        ),
    ] {
        check(npy_raw(dict, &b, 1), want);
    }
    let mut f = good.clone();
    f[6] = 4;
    check(f, "version 4.0");
    let mut f = good.clone();
    f[6] = 0;
    check(f, "version 0.0");
    let mut f = npy("|u1", false, &[8, 8, 8], &b, 2);
    f[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
    check(f, "limit");
    let mut f = good.clone();
    f[8..10].copy_from_slice(&60000u16.to_le_bytes());
    check(f, "truncated header");
    let mut f = npy("|u1", false, &[8, 8, 8], &b, 3);
    f[20] = 0xff; // invalid UTF-8 in a version 3 header
    check(f, "UTF-8");
    check(Vec::new(), "empty file");
    check(b"\x93NUM".to_vec(), "truncated header");
    check(b"PK\x03\x04rest of a zip".to_vec(), ".npz");
    let mut junk = Lcg(3);
    check(
        (0..5000).map(|_| junk.next() as u8).collect(),
        "not a NumPy",
    );
    let sub = dir.join("dir.npy");
    std::fs::create_dir_all(&sub).unwrap();
    expect_err_with(&sub, "directory");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn npy_header_mutations_never_panic() {
    let dir = scratch("npy_mut");
    let b = small_ball();
    let t = Instant::now();
    for (i, version) in [1u8, 2, 3].into_iter().enumerate() {
        let f = npy("|u1", i == 1, &[8, 8, 8], &b, version);
        let hlen = f.len() - b.len();
        let ok = mutations(
            &dir.join("m.npy"),
            &f,
            hlen,
            &[
                0x00, b' ', b'\n', b'0', b'9', b'-', b'(', b')', b',', b':', b'\'', b'{', b'}',
                b'L', 0x80, 0xff,
            ],
            2000,
            31 + i as u64,
        );
        assert!(ok > 0);
    }
    let f = npy("<f8", false, &[2, 2, 2], &[0u8; 64], 1);
    mutations(&dir.join("f.npy"), &f, f.len(), &[0x7f, 0xff, 0xf0], 500, 8);
    eprintln!("npy mutations: {:?}", t.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}
