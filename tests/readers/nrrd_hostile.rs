//! NRRD's hostile inputs: truncations, lying and bad headers, a gzip bomb, header mutations.

use super::*;

pub(super) fn small_nrrd_header(encoding: &str) -> String {
    format!(
        "NRRD0004\n# comment\ntype: unsigned char\ndimension: 3\n\
         space: left-posterior-superior\nsizes: 8 8 8\n\
         space directions: (0.8,0,0) (0,0.8,0) (0,0,2)\nkinds: domain domain domain\n\
         endian: little\nencoding: {encoding}\nspace origin: (-3.2,-3.2,-8)\n\
         Segment0_Name:=ball\n\n"
    )
}

#[test]
fn nrrd_truncated_everywhere() {
    let dir = scratch("nrrd_trunc");
    let b = small_ball();
    for enc in ["raw", "gzip"] {
        let body = if enc == "raw" { b.clone() } else { gzip(&b) };
        let h = small_nrrd_header(enc);
        let f = cat(&[h.as_bytes(), &body]);
        let whole = load_ok(&write(&dir, "whole.nrrd", &f));
        truncations(&dir, &format!("t_{enc}.nrrd"), &f, h.len() + 64, 3, &whole);
    }
    // Detached data truncated.
    let h = "NRRD0004\ntype: short\ndimension: 3\nsizes: 8 8 8\nendian: big\nencoding: raw\ndata file: d.raw\n";
    let p = write(&dir, "d.nhdr", h.as_bytes());
    for len in [0, 1, 511, 1023] {
        write(&dir, "d.raw", &vec![0; len]);
        let m = expect_err_with(&p, "truncated");
        assert!(
            m.contains("d.raw") && m.contains("expected 1024 bytes"),
            "{m}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nrrd_lying_and_bad_headers() {
    let dir = scratch("nrrd_bad");
    let b = small_ball();
    let base = small_nrrd_header("raw");
    let mut n = 0;
    let mut check = |header: String, body: &[u8], want: &str| {
        n += 1;
        let t = Instant::now();
        let p = write(
            &dir,
            &format!("b{n}.nrrd"),
            &cat(&[header.as_bytes(), body]),
        );
        let m = expect_err(&p, want);
        assert!(m.contains(want), "{want}: {m}\n{header}");
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "{want}: {:?}",
            t.elapsed()
        );
    };
    let with = |from: &str, to: &str| {
        assert!(base.contains(from), "{from}");
        base.replace(from, to)
    };
    let gz = gzip(&b);
    // Lying sizes: more voxels than data.
    check(with("sizes: 8 8 8", "sizes: 8 8 9"), &b, "truncated");
    check(
        with("sizes: 8 8 8", "sizes: 8 8 9").replace("raw", "gzip"),
        &gz,
        "ends early",
    );
    // Zero, negative, huge, malformed dimensions.
    for (sizes, want) in [
        ("0 8 8", "at least 1"),
        ("8 -1 8", "at least 1"),
        ("8 8", "has 2 values"),
        ("8 8 8 8", "has 4 values"),
        ("8 x 8", "not an integer"),
        ("4294967296 4294967296 4294967296", "too large"),
        (
            "99999999999999999999999999999999999999999 1 1",
            "not an integer",
        ),
        ("2048 2048 2049", "too large"),
        ("65536 65536 65536", "too large"),
    ] {
        check(with("sizes: 8 8 8", &format!("sizes: {sizes}")), &b, want);
    }
    for (d, want) in [
        ("2", "dimension 2"),
        ("5", "dimension 5"),
        ("0", "dimension 0"),
        ("-3", "dimension -3"),
        ("three", "not an integer"),
    ] {
        check(with("dimension: 3", &format!("dimension: {d}")), &b, want);
    }
    // Spacing and geometry.
    let dirs = "space directions: (0.8,0,0) (0,0.8,0) (0,0,2)";
    for (d, want) in [
        (
            "space directions: (0.8,0,0) (0,nan,0) (0,0,2)",
            "not finite",
        ),
        (
            "space directions: (0.8,0,0) (0,inf,0) (0,0,2)",
            "not finite",
        ),
        ("space directions: (0,0,0) (0,0.8,0) (0,0,2)", "singular"),
        ("space directions: (1,0,0) (2,0,0) (0,0,2)", "singular"),
        ("space directions: (0.8,0,0) (0,0.8,0)", "has 2 entries"),
        ("space directions: (0.8,0) (0,0.8,0) (0,0,2)", "components"),
        ("space directions: none (0,0.8,0) (0,0,2)", "none"),
        ("space directions: (0.8,0,0) (0,0.8,0) (0,0,2", "not a list"),
        ("space directions: 0.8 0.8 2", "not a list"),
    ] {
        check(with(dirs, d), &b, want);
    }
    check(
        with("space origin: (-3.2,-3.2,-8)", "space origin: (nan,0,0)"),
        &b,
        "not finite",
    );
    check(
        with("space origin: (-3.2,-3.2,-8)", "space origin: (1,2)"),
        &b,
        "components",
    );
    check(
        with("space: left-posterior-superior\n", ""),
        &b,
        "needs a \"space\"",
    );
    check(
        with("left-posterior-superior", "left-posterior-superior-time"),
        &b,
        "time",
    );
    check(
        with("left-posterior-superior", "up-down-sideways"),
        &b,
        "unknown space",
    );
    let plain = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nencoding: raw\n";
    for (sp, want) in [
        ("nan 1 1", "invalid spacing NaN"),
        ("1 0 1", "invalid spacing 0"),
        ("1 1 -2", "invalid spacing -2"),
        ("1 1 inf", "invalid spacing inf"),
        ("1 1", "has 2 values"),
        ("1 a 1", "not a number"),
    ] {
        check(format!("{plain}spacings: {sp}\n\n"), &b, want);
    }
    check(
        format!("{plain}space dimension: 2\n\n"),
        &b,
        "space dimension 2",
    );
    check(
        format!("{plain}kinds: RGB-color domain domain\n\n"),
        &b,
        "RGB-color",
    );
    // Types, encodings, endianness.
    for (ty, want) in [
        ("block", "unsupported type"),
        ("uint64", "uint64"),
        ("unsigned long long", "uint64"),
        ("char", "unsupported type"),
        ("complex", "unsupported type"),
        ("", "unsupported type"),
    ] {
        check(
            with("type: unsigned char", &format!("type: {ty}")),
            &b,
            want,
        );
    }
    for (e, want) in [
        ("bzip2", "unsupported encoding"),
        ("ascii", "unsupported encoding"),
        ("hex", "unsupported encoding"),
        ("zip", "unknown encoding"),
    ] {
        check(with("encoding: raw", &format!("encoding: {e}")), &b, want);
    }
    check(
        with("type: unsigned char", "type: short").replace("endian: little\n", ""),
        &[0; 1024],
        "endian",
    );
    check(
        with("endian: little", "endian: middle"),
        &b,
        "unknown endian",
    );
    // Multi-file data.
    check(
        with("encoding: raw\n", "encoding: raw\ndata file: LIST\n"),
        &[],
        "list of files",
    );
    check(
        with(
            "encoding: raw\n",
            "encoding: raw\ndata file: slice%03d.raw 0 7 1 2\n",
        ),
        &[],
        "numbered files",
    );
    // Garbage and malformed headers.
    check(with("NRRD0004", "NRRD0009"), &b, "NRRD0009");
    check(with("NRRD0004", "NRRD0004x"), &b, "magic");
    check(with("NRRD0004", "nrrd0004"), &b, "not a NRRD file");
    check(with("# comment", "whatever: 3"), &b, "unknown NRRD field");
    check(
        with("# comment", "no colon here"),
        &b,
        "not \"field: value\"",
    );
    check(with("# comment", "sizes: 8 8 8"), &b, "appears twice");
    for field in ["type", "dimension", "sizes", "encoding"] {
        let h: String = base
            .lines()
            .filter(|l| !l.starts_with(&format!("{field}:")))
            .map(|l| format!("{l}\n"))
            .collect();
        check(h, &b, &format!("missing the required field \"{field}\""));
    }
    check(base.trim_end().to_string(), &[], "no voxel data");
    check(String::new(), &[], "empty file");
    check("NRRD0004\n".to_string(), &[], "missing");
    let mut junk = Lcg(7);
    let bytes: Vec<u8> = (0..5000).map(|_| junk.next() as u8).collect();
    check(String::new(), &bytes, "not a NRRD file");
    check("NRRD0004\n".into(), &bytes, "header line");
    // A header that never ends.
    let huge = "# padding padding padding padding padding padding padding padding\n".repeat(80_000);
    check(format!("NRRD0004\n{huge}"), &[], "larger than");
    check(
        format!("NRRD0004\n{}", "x".repeat(5 << 20)),
        &[],
        "larger than",
    );
    // A directory with a NRRD name.
    let sub = dir.join("dir.nrrd");
    std::fs::create_dir_all(&sub).unwrap();
    expect_err_with(&sub, "directory");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A 64³ header over 1 GiB of zeros: only what the header promises is decompressed.
#[test]
fn nrrd_gzip_bomb_is_bounded() {
    let dir = scratch("nrrd_bomb");
    let bomb = gzip_of_deflate(&zeros_deflate(1024));
    let h = "NRRD0004\ntype: unsigned char\ndimension: 3\nsizes: 64 64 64\nencoding: gzip\n\n";
    let p = write(&dir, "bomb.nrrd", &cat(&[h.as_bytes(), &bomb]));
    let t = Instant::now();
    let vol = load_ok(&p);
    assert_eq!(vol.dims, [64, 64, 64]);
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "bomb took {:?}",
        t.elapsed()
    );
    // Behind a huge byte skip: refused before decompressing anything.
    let h = "NRRD0004\ntype: unsigned char\ndimension: 3\nsizes: 64 64 64\nencoding: gzip\n\
             byte skip: 1000000000\n\n";
    let p = write(&dir, "bomb2.nrrd", &cat(&[h.as_bytes(), &bomb[..4096]]));
    expect_err_with(&p, "implausibly large");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nrrd_header_mutations_never_panic() {
    let dir = scratch("nrrd_mut");
    let b = small_ball();
    let t = Instant::now();
    for (i, enc) in ["raw", "gzip"].iter().enumerate() {
        let h = small_nrrd_header(enc);
        let body = if *enc == "raw" { b.clone() } else { gzip(&b) };
        let f = cat(&[h.as_bytes(), &body]);
        let ok = mutations(
            &dir.join("m.nrrd"),
            &f,
            h.len(),
            TEXT_MUTATIONS,
            3000,
            11 + i as u64,
        );
        assert!(ok > 0, "no mutation loaded at all");
    }
    // A detached header over a fixed data file.
    write(&dir, "d.raw", &b);
    let h = "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 8 8 8\nspacings: 1 1 2\n\
             encoding: raw\ndata file: d.raw\nline skip: 0\nbyte skip: 0\n";
    mutations(
        &dir.join("m.nhdr"),
        h.as_bytes(),
        h.len(),
        TEXT_MUTATIONS,
        1000,
        5,
    );
    eprintln!("nrrd mutations: {:?}", t.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}
