use super::*;

/// A little- or big-endian NIfTI-1 header with identity sform, for building test files.
pub(crate) fn header(dims: [i16; 3], datatype: i16, bitpix: i16, endian: Endian) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    let w16 = |h: &mut Vec<u8>, o: usize, v: i16| {
        let b = match endian {
            Endian::Little => v.to_le_bytes(),
            Endian::Big => v.to_be_bytes(),
        };
        h[o..o + 2].copy_from_slice(&b);
    };
    let w32 = |h: &mut Vec<u8>, o: usize, v: i32| {
        let b = match endian {
            Endian::Little => v.to_le_bytes(),
            Endian::Big => v.to_be_bytes(),
        };
        h[o..o + 4].copy_from_slice(&b);
    };
    let wf = |h: &mut Vec<u8>, o: usize, v: f32| {
        let b = match endian {
            Endian::Little => v.to_le_bytes(),
            Endian::Big => v.to_be_bytes(),
        };
        h[o..o + 4].copy_from_slice(&b);
    };
    w32(&mut h, 0, 348);
    w16(&mut h, 40, 3);
    for (i, d) in dims.iter().enumerate() {
        w16(&mut h, 42 + 2 * i, *d);
    }
    for i in 4..8 {
        w16(&mut h, 40 + 2 * i, 1);
    }
    w16(&mut h, 70, datatype);
    w16(&mut h, 72, bitpix);
    for i in 0..4 {
        wf(&mut h, 76 + 4 * i, 1.0);
    }
    wf(&mut h, 108, 352.0);
    wf(&mut h, 112, 1.0);
    w16(&mut h, 254, 1); // sform_code
    wf(&mut h, 280, 1.0);
    wf(&mut h, 280 + 16 + 4, 1.0);
    wf(&mut h, 280 + 32 + 8, 1.0);
    h[344..348].copy_from_slice(b"n+1\0");
    h
}

fn put_f32(h: &mut [u8], o: usize, v: f32) {
    h[o..o + 4].copy_from_slice(&v.to_le_bytes());
}
fn put_i16(h: &mut [u8], o: usize, v: i16) {
    h[o..o + 2].copy_from_slice(&v.to_le_bytes());
}

fn parse(bytes: &[u8]) -> Result<Parts, String> {
    read_stream(io::Cursor::new(bytes.to_vec()), Some(bytes.len() as u64))
}

impl MaybeSeek for io::Cursor<Vec<u8>> {
    fn seek_to(&mut self, pos: u64) -> io::Result<()> {
        self.set_position(pos);
        Ok(())
    }
}

fn assert_mat(m: DMat4, rows: [[f64; 4]; 3]) {
    let want = affine_from_rows(rows);
    assert!(m.abs_diff_eq(want, 1e-6), "got {m:?}, want {want:?}");
}

#[test]
fn qform_identity() {
    let m = qform_affine([0.0; 3], [1.0, 2.0, 3.0], [1.0, 1.0, 1.0], 1.0).unwrap();
    assert_mat(m, [[1., 0., 0., 1.], [0., 1., 0., 2.], [0., 0., 1., 3.]]);
}

#[test]
fn qform_rotation_z90_qfac_minus1() {
    // 90° about z: a = cos 45°, d = sin 45°. R = [[0,-1,0],[1,0,0],[0,0,1]];
    // scaled by (2, 3, -4): columns (0,2,0), (-3,0,0), (0,0,-4).
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let m = qform_affine([0.0, 0.0, s], [10.0, -20.0, 30.0], [2.0, 3.0, 4.0], -1.0).unwrap();
    assert_mat(
        m,
        [[0., -3., 0., 10.], [2., 0., 0., -20.], [0., 0., -4., 30.]],
    );
}

#[test]
fn qform_rotation_180_about_x() {
    // b = 1 -> a = 0: 180° about x, y and z flip.
    let m = qform_affine([1.0, 0.0, 0.0], [0.0; 3], [1.0, 1.0, 1.0], 1.0).unwrap();
    assert_mat(m, [[1., 0., 0., 0.], [0., -1., 0., 0.], [0., 0., -1., 0.]]);
}

#[test]
fn qform_rejects_bad_quaternion() {
    assert!(qform_affine([1.0, 1.0, 0.0], [0.0; 3], [1.0; 3], 1.0).is_err());
    assert!(qform_affine([f64::NAN, 0.0, 0.0], [0.0; 3], [1.0; 3], 1.0).is_err());
    assert!(qform_affine([0.0; 3], [f64::INFINITY, 0.0, 0.0], [1.0; 3], 1.0).is_err());
}

#[test]
fn sform_preferred_over_qform() {
    let mut h = header([2, 2, 2], 2, 8, Endian::Little);
    // qform: 90° about z, qfac 1, offsets 5,6,7.
    put_i16(&mut h, 252, 1);
    put_f32(&mut h, 264, std::f32::consts::FRAC_1_SQRT_2);
    put_f32(&mut h, 268, 5.0);
    put_f32(&mut h, 272, 6.0);
    put_f32(&mut h, 276, 7.0);
    // sform: diag(2,3,4) + (1,2,3)
    let rows = [[2.0f32, 0., 0., 1.], [0., 3., 0., 2.], [0., 0., 4., 3.]];
    for (r, row) in rows.iter().enumerate() {
        for (c, v) in row.iter().enumerate() {
            put_f32(&mut h, 280 + 16 * r + 4 * c, *v);
        }
    }
    h.extend_from_slice(&[0u8; 8]);
    let (_, _, m) = parse(&h).unwrap();
    assert_mat(m, [[2., 0., 0., 1.], [0., 3., 0., 2.], [0., 0., 4., 3.]]);

    // Same file with sform_code 0: the qform is used.
    put_i16(&mut h, 254, 0);
    let (_, _, m) = parse(&h).unwrap();
    assert_mat(m, [[0., -1., 0., 5.], [1., 0., 0., 6.], [0., 0., 1., 7.]]);

    // Neither: scaling only from pixdim.
    put_i16(&mut h, 252, 0);
    put_f32(&mut h, 80, 0.5);
    let (_, _, m) = parse(&h).unwrap();
    assert_mat(m, [[0.5, 0., 0., 0.], [0., 1., 0., 0.], [0., 0., 1., 0.]]);
}

#[test]
fn scl_slope_converts_to_f32() {
    let mut h = header([2, 1, 1], 2, 8, Endian::Little);
    put_f32(&mut h, 112, 2.0);
    put_f32(&mut h, 116, -1.0);
    h.extend_from_slice(&[3, 7]);
    let (_, v, _) = parse(&h).unwrap();
    match v {
        Voxels::F32(v) => assert_eq!(v, vec![5.0, 13.0]),
        other => panic!("expected F32, got {other:?}"),
    }
    // slope 0 or (1, 0): no scaling, type kept.
    put_f32(&mut h, 112, 0.0);
    let (_, v, _) = parse(&h).unwrap();
    assert!(matches!(v, Voxels::U8(_)));
}

#[test]
fn big_endian_int16() {
    let mut h = header([3, 1, 1], 4, 16, Endian::Big);
    for v in [-2i16, 300, 7] {
        h.extend_from_slice(&v.to_be_bytes());
    }
    let (dims, v, m) = parse(&h).unwrap();
    assert_eq!(dims, [3, 1, 1]);
    assert!(m.abs_diff_eq(DMat4::IDENTITY, 0.0));
    match v {
        Voxels::I16(v) => assert_eq!(v, vec![-2, 300, 7]),
        other => panic!("expected I16, got {other:?}"),
    }
}

#[test]
fn int8_and_float64_are_converted() {
    let mut h = header([2, 1, 1], 256, 8, Endian::Little);
    h.extend_from_slice(&[0xff, 5]);
    let (_, v, _) = parse(&h).unwrap();
    assert!(matches!(v, Voxels::I16(ref v) if v == &vec![-1, 5]));

    let mut h = header([2, 1, 1], 64, 64, Endian::Little);
    h.extend_from_slice(&1.5f64.to_le_bytes());
    h.extend_from_slice(&(-2.0f64).to_le_bytes());
    let (_, v, _) = parse(&h).unwrap();
    assert!(matches!(v, Voxels::F32(ref v) if v == &vec![1.5, -2.0]));

    let mut h = header([1, 1, 1], 64, 64, Endian::Little);
    h.extend_from_slice(&1e300f64.to_le_bytes());
    assert!(parse(&h).unwrap_err().contains("float32 range"));
}

#[test]
fn four_d_with_one_volume_is_accepted() {
    let mut h = header([2, 1, 1], 2, 8, Endian::Little);
    put_i16(&mut h, 40, 4);
    h.extend_from_slice(&[1, 0]);
    assert!(parse(&h).is_ok());
    put_i16(&mut h, 48, 3); // dim[4] = 3
    let e = parse(&h).unwrap_err();
    assert!(e.contains("single 3D volume"), "{e}");
    put_i16(&mut h, 40, 2);
    assert!(parse(&h).unwrap_err().contains("dim[0] = 2"));
}

#[test]
fn nan_data_rejected() {
    let mut h = header([2, 1, 1], 16, 32, Endian::Little);
    h.extend_from_slice(&1.0f32.to_le_bytes());
    h.extend_from_slice(&f32::NAN.to_le_bytes());
    assert!(parse(&h).unwrap_err().contains("NaN"));
}

#[test]
fn sizes_are_checked() {
    assert!(checked_sizes([0, 1, 1], 1).is_err());
    let e = checked_sizes([32767, 32767, 32767], 4).unwrap_err();
    assert!(
        e.contains("32767x32767x32767") && e.contains("too large"),
        "{e}"
    );
    assert!(checked_sizes([u64::MAX, u64::MAX, u64::MAX], 1).is_err());
    assert_eq!(checked_sizes([2, 3, 4], 2).unwrap(), (24, 48));
    assert!(checked_sizes([2048, 2048, 2048], 1).is_ok());
    assert!(checked_sizes([2048, 2048, 2049], 1).is_err());
}

#[test]
fn singular_affines_rejected() {
    let m = affine_from_rows([[1., 0., 0., 0.], [2., 0., 0., 0.], [0., 0., 1., 0.]]);
    assert!(check_affine(&m, "sform").unwrap_err().contains("singular"));
    let m = affine_from_rows([[f64::NAN, 0., 0., 0.], [0., 1., 0., 0.], [0., 0., 1., 0.]]);
    assert!(check_affine(&m, "sform")
        .unwrap_err()
        .contains("non-finite"));
    assert!(check_affine(&DMat4::IDENTITY, "x").is_ok());
}
