//! MetaImage: `.mha` and `.mhd` as ITK writes them, then hostile inputs.

use super::*;

/// A MetaImage header as ITK's MetaImageIO writes it (keys in ITK's order).
#[allow(clippy::too_many_arguments)]
fn itk_mha_header(
    g: &Grid,
    rot: DMat3,
    spacing: [f64; 3],
    element_type: &str,
    msb: bool,
    compressed: Option<usize>,
    data_file: &str,
) -> String {
    // TransformMatrix: column by column (the direction of index axis 0 first).
    let m: Vec<String> = (0..3)
        .flat_map(|c| rot.col(c).to_array())
        .map(|x| x.to_string())
        .collect();
    let comp = match compressed {
        Some(n) => format!("CompressedData = True\nCompressedDataSize = {n}\n"),
        None => "CompressedData = False\n".into(),
    };
    format!(
        "ObjectType = Image\n\
         NDims = 3\n\
         BinaryData = True\n\
         BinaryDataByteOrderMSB = {}\n\
         {comp}\
         TransformMatrix = {}\n\
         Offset = {} {} {}\n\
         CenterOfRotation = 0 0 0\n\
         AnatomicalOrientation = RAI\n\
         ElementSpacing = {} {} {}\n\
         DimSize = {} {} {}\n\
         ElementType = {element_type}\n\
         ElementDataFile = {data_file}\n",
        if msb { "True" } else { "False" },
        m.join(" "),
        g.origin.x,
        g.origin.y,
        g.origin.z,
        spacing[0],
        spacing[1],
        spacing[2],
        g.dims[0],
        g.dims[1],
        g.dims[2],
    )
}

fn sphere_mha_grid() -> Grid {
    Grid {
        dims: [N, N, N],
        steps: [DVec3::X, DVec3::Y, DVec3::Z],
        origin: DVec3::ZERO,
    }
}

#[test]
fn mha_and_mhd_sphere() {
    let dir = scratch("mha_sphere");
    let s = sphere();
    let g = sphere_mha_grid();
    let check = |vol: &Volume| {
        assert_u8(vol, [N, N, N], &s);
        assert_eq!(vol.spacing(), [1.0, 1.0, 1.0]);
        assert_world(vol, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]);
        assert_world(vol, [1.0, 2.0, 3.0], [-1.0, -2.0, 3.0]); // ITK's LPS -> RAS
    };
    let z = zlib(&s);
    let id = DMat3::IDENTITY;
    let sp = [1.0; 3];
    let h = itk_mha_header(&g, id, sp, "MET_UCHAR", false, Some(z.len()), "LOCAL");
    check(&load_ok(&write(&dir, "c.mha", &cat(&[h.as_bytes(), &z]))));
    let h = itk_mha_header(&g, id, sp, "MET_UCHAR", false, None, "LOCAL");
    check(&load_ok(&write(&dir, "u.mha", &cat(&[h.as_bytes(), &s]))));
    // Without CompressedDataSize (older writers), with CRLF lines.
    let h = itk_mha_header(&g, id, sp, "MET_UCHAR", false, Some(0), "LOCAL")
        .replace("CompressedDataSize = 0\n", "")
        .replace('\n', "\r\n");
    check(&load_ok(&write(
        &dir,
        "crlf.mha",
        &cat(&[h.as_bytes(), &z]),
    )));
    // .mhd + .raw, .mhd + .zraw (ITK names compressed data .zraw), in a subdirectory.
    std::fs::create_dir_all(dir.join("d")).unwrap();
    write(&dir, "d/sphere.raw", &s);
    write(&dir, "d/sphere.zraw", &z);
    let h = itk_mha_header(&g, id, sp, "MET_UCHAR", false, None, "d/sphere.raw");
    check(&load_ok(&write(&dir, "u.mhd", h.as_bytes())));
    let h = itk_mha_header(
        &g,
        id,
        sp,
        "MET_UCHAR",
        false,
        Some(z.len()),
        "d/sphere.zraw",
    );
    check(&load_ok(&write(&dir, "c.mhd", h.as_bytes())));
    let h = itk_mha_header(&g, id, sp, "MET_UCHAR", false, None, "nowhere.raw");
    let m = expect_err(&write(&dir, "missing.mhd", h.as_bytes()), "missing");
    assert!(
        m.contains("nowhere.raw") && m.contains("cannot open"),
        "{m}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mha_anisotropic_rotated_sphere_renders_round() {
    let dir = scratch("mha_round");
    let centre = DVec3::new(10.0, -20.0, 30.0); // ITK's LPS
    for (name, rot) in [("axis", DMat3::IDENTITY), ("oblique", oblique())] {
        let g = aniso_grid(rot, centre);
        let v = g.voxelize(centre, 20.0);
        let z = zlib(&v);
        let sp = [0.8, 0.8, 2.0];
        for compressed in [false, true] {
            let (h, body) = if compressed {
                (
                    itk_mha_header(&g, rot, sp, "MET_UCHAR", false, Some(z.len()), "LOCAL"),
                    &z,
                )
            } else {
                (
                    itk_mha_header(&g, rot, sp, "MET_UCHAR", false, None, "LOCAL"),
                    &v,
                )
            };
            let p = write(
                &dir,
                &format!("{name}_{compressed}.mha"),
                &cat(&[h.as_bytes(), body]),
            );
            let vol = load_ok(&p);
            assert_u8(&vol, g.dims, &v);
            assert_world(&vol, [0.0; 3], ras(g.origin).to_array());
            assert_world(&vol, [5.0, 7.0, 11.0], ras(g.world(5, 7, 11)).to_array());
            assert_round(&vol, ras(centre), 20.0);
        }
    }
    // TransformMatrix is column-wise: "0 1 0 -1 0 0 0 0 1" sends index axis 0 along LPS +y.
    let b = small_ball();
    let h = "ObjectType = Image\nNDims = 3\nTransformMatrix = 0 1 0 -1 0 0 0 0 1\n\
             Offset = 1 2 3\nElementSpacing = 2 3 4\nDimSize = 8 8 8\n\
             ElementType = MET_UCHAR\nElementDataFile = LOCAL\n";
    let vol = load_ok(&write(&dir, "cols.mha", &cat(&[h.as_bytes(), &b])));
    // LPS: (1,2,3) + 1·2·(0,1,0) + 1·3·(-1,0,0) + 1·4·(0,0,1) = (-2, 4, 7) -> RAS (2, -4, 7).
    assert_world(&vol, [1.0, 1.0, 1.0], [2.0, -4.0, 7.0]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mha_types_byte_order_and_keys() {
    let dir = scratch("mha_types");
    let g = Grid {
        dims: [3, 2, 2],
        steps: [DVec3::X, DVec3::Y, DVec3::Z],
        origin: DVec3::ZERO,
    };
    for (kind, met) in [
        ("u8", "MET_UCHAR"),
        ("i8", "MET_CHAR"),
        ("u16", "MET_USHORT"),
        ("i16", "MET_SHORT"),
        ("u32", "MET_UINT"),
        ("i32", "MET_INT"),
        ("u32", "MET_ULONG"),
        ("i32", "MET_LONG"),
        ("i64", "MET_LONG_LONG"),
        ("f32", "MET_FLOAT"),
        ("f64", "MET_DOUBLE"),
    ] {
        for msb in [false, true] {
            for compressed in [false, true] {
                let (bytes, vals) = typed_values(kind, msb, 12);
                let body = if compressed { zlib(&bytes) } else { bytes };
                let size = compressed.then_some(body.len());
                let h = itk_mha_header(&g, DMat3::IDENTITY, [1.0; 3], met, msb, size, "LOCAL");
                let p = write(
                    &dir,
                    &format!("{met}_{msb}_{compressed}.mha"),
                    &cat(&[h.as_bytes(), &body]),
                );
                let vol = load_ok(&p);
                assert_eq!(vol.dims, [3, 2, 2]);
                assert_values(&vol, kind, &vals);
            }
        }
    }
    let (bytes, vals) = typed_values("i16", true, 12);
    // ElementByteOrderMSB, ElementSize instead of ElementSpacing, Position instead of Offset,
    // lower-case keys, NDims 4 with a last size of 1.
    let h = "objecttype = image\nNDims = 4\nDimSize = 3 2 2 1\nElementByteOrderMSB = True\n\
             ElementSize = 0.5 1 2 9\nPosition = 1 2 3 0\n\
             TransformMatrix = 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n\
             ElementType = MET_SHORT\nelementdatafile = LOCAL\n";
    let vol = load_ok(&write(&dir, "keys.mha", &cat(&[h.as_bytes(), &bytes])));
    assert_values(&vol, "i16", &vals);
    assert_world(&vol, [2.0, 1.0, 1.0], [-2.0, -3.0, 5.0]);
    // HeaderSize in a separate data file, and -1 (the data are the last bytes).
    write(&dir, "hs.raw", &cat(&[b"0123456789", &bytes]));
    for hs in ["10", "-1"] {
        let h = format!(
            "NDims = 3\nDimSize = 3 2 2\nElementType = MET_SHORT\nBinaryDataByteOrderMSB = True\n\
             HeaderSize = {hs}\nElementDataFile = hs.raw\n"
        );
        let vol = load_ok(&write(&dir, "hs.mhd", h.as_bytes()));
        assert_values(&vol, "i16", &vals);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

pub(super) fn small_mha(compressed: bool) -> (String, Vec<u8>) {
    let b = small_ball();
    let body = if compressed { zlib(&b) } else { b };
    let comp = if compressed {
        format!(
            "CompressedData = True\nCompressedDataSize = {}\n",
            body.len()
        )
    } else {
        "CompressedData = False\n".into()
    };
    let h = format!(
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n\
         {comp}TransformMatrix = 1 0 0 0 1 0 0 0 1\nOffset = -3.2 -3.2 -8\n\
         CenterOfRotation = 0 0 0\nAnatomicalOrientation = RAI\nElementSpacing = 0.8 0.8 2\n\
         DimSize = 8 8 8\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n"
    );
    (h, body)
}

#[test]
fn mha_truncated_everywhere() {
    let dir = scratch("mha_trunc");
    for compressed in [false, true] {
        let (h, body) = small_mha(compressed);
        let f = cat(&[h.as_bytes(), &body]);
        let whole = load_ok(&write(&dir, "whole.mha", &f));
        truncations(
            &dir,
            &format!("t_{compressed}.mha"),
            &f,
            h.len() + 64,
            3,
            &whole,
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mha_lying_and_bad_headers() {
    let dir = scratch("mha_bad");
    let (base, body) = small_mha(false);
    let (cbase, cbody) = small_mha(true);
    let mut n = 0;
    let mut check = |header: String, body: &[u8], want: &str| {
        n += 1;
        let t = Instant::now();
        let p = write(&dir, &format!("b{n}.mha"), &cat(&[header.as_bytes(), body]));
        let m = expect_err(&p, want);
        assert!(m.contains(want), "{want}: {m}\n{header}");
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "{want}: {:?}",
            t.elapsed()
        );
    };
    let with = |base: &str, from: &str, to: &str| {
        assert!(base.contains(from), "{from}");
        base.replace(from, to)
    };
    // Lying sizes.
    check(
        with(&base, "DimSize = 8 8 8", "DimSize = 8 8 9"),
        &body,
        "truncated",
    );
    check(
        with(&cbase, "DimSize = 8 8 8", "DimSize = 8 8 9"),
        &cbody,
        "ends early",
    );
    let big = format!("CompressedDataSize = {}", cbody.len() + 10);
    check(
        with(
            &cbase,
            &format!("CompressedDataSize = {}", cbody.len()),
            &big,
        ),
        &cbody,
        "truncated",
    );
    check(
        with(
            &cbase,
            &format!("CompressedDataSize = {}", cbody.len()),
            "CompressedDataSize = 10",
        ),
        &cbody,
        "ends early",
    );
    for (d, want) in [
        ("0 8 8", "at least 1"),
        ("8 -8 8", "at least 1"),
        ("8 8", "NDims = 3"),
        ("8 8 8 8", "NDims = 3"),
        ("8 eight 8", "not an integer"),
        ("4294967296 4294967296 4294967296", "too large"),
        ("2048 2048 2049", "too large"),
    ] {
        check(
            with(&base, "DimSize = 8 8 8", &format!("DimSize = {d}")),
            &body,
            want,
        );
    }
    for (nd, want) in [
        ("2", "NDims = 2"),
        ("5", "NDims = 5"),
        ("-1", "NDims = -1"),
        ("x", "not an integer"),
    ] {
        check(
            with(&base, "NDims = 3", &format!("NDims = {nd}")),
            &body,
            want,
        );
    }
    check(
        with(&base, "NDims = 3", "NDims = 4").replace("DimSize = 8 8 8", "DimSize = 8 8 2 4"),
        &body,
        "single 3D volume",
    );
    for (s, want) in [
        ("0.8 nan 2", "non-finite"),
        ("0.8 0 2", "must be > 0"),
        ("0.8 -0.8 2", "must be > 0"),
        ("0.8 0.8", "3 numbers"),
        ("0.8 0.8 inf", "non-finite"),
    ] {
        check(
            with(
                &base,
                "ElementSpacing = 0.8 0.8 2",
                &format!("ElementSpacing = {s}"),
            ),
            &body,
            want,
        );
    }
    let tm = "TransformMatrix = 1 0 0 0 1 0 0 0 1";
    check(
        with(&base, tm, "TransformMatrix = 1 0 0 1 0 0 0 0 1"),
        &body,
        "singular",
    );
    check(
        with(&base, tm, "TransformMatrix = 1 0 0 0 nan 0 0 0 1"),
        &body,
        "non-finite",
    );
    check(
        with(&base, tm, "TransformMatrix = 1 0 0 0 1 0"),
        &body,
        "9 numbers",
    );
    check(
        with(&base, "Offset = -3.2 -3.2 -8", "Offset = 1 2 inf"),
        &body,
        "non-finite",
    );
    for (t, want) in [
        ("MET_ULONG_LONG", "unsupported ElementType"),
        ("MET_UCHAR_ARRAY", "unsupported ElementType"),
        ("MET_STRING", "unsupported ElementType"),
        ("MET_OTHER", "unsupported ElementType"),
        ("", "unsupported ElementType"),
    ] {
        check(
            with(
                &base,
                "ElementType = MET_UCHAR",
                &format!("ElementType = {t}"),
            ),
            &body,
            want,
        );
    }
    check(
        with(&base, "NDims = 3", "NDims = 3\nElementNumberOfChannels = 3"),
        &body,
        "one value per voxel",
    );
    check(
        with(&base, "BinaryData = True", "BinaryData = False"),
        &body,
        "ASCII",
    );
    check(
        with(&base, "BinaryData = True", "BinaryData = Maybe"),
        &body,
        "True or False",
    );
    check(
        with(&base, "ObjectType = Image", "ObjectType = Tube"),
        &body,
        "only images",
    );
    check(
        with(
            &base,
            "BinaryDataByteOrderMSB = False",
            "BinaryDataByteOrderMSB = False\nElementByteOrderMSB = True",
        ),
        &body,
        "disagree",
    );
    check(
        with(&base, "ElementDataFile = LOCAL", "ElementDataFile = LIST"),
        &body,
        "list of files",
    );
    check(
        with(
            &base,
            "ElementDataFile = LOCAL",
            "ElementDataFile = slice%03d.raw 1 8 1",
        ),
        &body,
        "numbered files",
    );
    check(
        with(&base, "ElementDataFile = LOCAL", "ElementDataFile ="),
        &body,
        "empty",
    );
    check(
        with(&base, "NDims = 3", "NDims = 3\nHeaderSize = 12"),
        &body,
        "HeaderSize",
    );
    check(
        with(&base, "NDims = 3", "NDims = 3\nHeaderSize = -2"),
        &body,
        "HeaderSize",
    );
    check(
        with(&cbase, "NDims = 3", "NDims = 3\nHeaderSize = -1"),
        &cbody,
        "HeaderSize = -1",
    );
    check(
        with(&base, "NDims = 3", "NDims = 3\nNDims = 3"),
        &body,
        "appears twice",
    );
    check(with(&base, "NDims = 3", "NDims 3"), &body, "Key = Value");
    for key in ["NDims", "DimSize", "ElementType"] {
        let h: String = base
            .lines()
            .filter(|l| !l.starts_with(&format!("{key} =")))
            .map(|l| format!("{l}\n"))
            .collect();
        check(h, &body, &format!("missing the required key \"{key}\""));
    }
    check(
        with(&base, "ElementDataFile = LOCAL\n", ""),
        &[],
        "ElementDataFile",
    );
    check(String::new(), &[], "empty file");
    let mut junk = Lcg(9);
    let bytes: Vec<u8> = (0..5000).map(|_| junk.next() as u8).collect();
    check(String::new(), &bytes, "not a MetaImage file");
    let mut nan = vec![0u8; 2048];
    nan[4..8].copy_from_slice(&f32::NAN.to_le_bytes());
    check(with(&base, "MET_UCHAR", "MET_FLOAT"), &nan, "NaN");
    check(
        format!(
            "ObjectType = Image\n{}",
            "Comment = padding padding\n".repeat(200_000)
        ),
        &[],
        "larger than",
    );
    let sub = dir.join("dir.mha");
    std::fs::create_dir_all(&sub).unwrap();
    expect_err_with(&sub, "directory");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mha_zlib_bomb_is_bounded() {
    let dir = scratch("mha_bomb");
    let bomb = zlib_of_deflate(&zeros_deflate(1024));
    let h = "ObjectType = Image\nNDims = 3\nCompressedData = True\nDimSize = 64 64 64\n\
             ElementType = MET_UCHAR\nElementDataFile = LOCAL\n";
    let p = write(&dir, "bomb.mha", &cat(&[h.as_bytes(), &bomb]));
    let t = Instant::now();
    assert_eq!(load_ok(&p).dims, [64, 64, 64]);
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "bomb took {:?}",
        t.elapsed()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mha_header_mutations_never_panic() {
    let dir = scratch("mha_mut");
    let t = Instant::now();
    for (i, compressed) in [false, true].into_iter().enumerate() {
        let (h, body) = small_mha(compressed);
        let f = cat(&[h.as_bytes(), &body]);
        let ok = mutations(
            &dir.join("m.mha"),
            &f,
            h.len(),
            TEXT_MUTATIONS,
            3000,
            21 + i as u64,
        );
        assert!(ok > 0);
    }
    let b = small_ball();
    write(&dir, "d.raw", &b);
    let h = "NDims = 3\nDimSize = 8 8 8\nElementSpacing = 1 1 2\nHeaderSize = 0\n\
             ElementType = MET_UCHAR\nElementDataFile = d.raw\n";
    mutations(
        &dir.join("m.mhd"),
        h.as_bytes(),
        h.len(),
        TEXT_MUTATIONS,
        1000,
        6,
    );
    eprintln!("mha mutations: {:?}", t.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}
