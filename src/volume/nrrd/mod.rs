//! NRRD reader: `.nrrd` (header and data in one file) and `.nhdr` (header only, the voxel data
//! in the file named by `data file:`), as 3D Slicer, ITK and Teem write them.
//!
//! Supported: magic `NRRD0001` to `NRRD0005`; `dimension: 3`, or `dimension: 4` with one
//! non-spatial axis of size 1 (Slicer's single-layer segmentation written as 4D, `kinds: list
//! domain domain domain`); types (u)int8/16/32, int64, float, double (in every C spelling Teem
//! accepts; int8 becomes int16, uint32 and int64 become int32 when every value fits, double
//! becomes float32, as in the NIfTI reader); `endian`; encodings `raw` and `gzip`/`gz`;
//! `line skip` and `byte skip` (`-1`: the data are the last bytes of a raw file); detached
//! data (`data file:` or `datafile:`, one file name, relative to the header's directory).
//! Refused with a clear error: `ascii`, `hex` and `bzip2` encodings, `block` and uint64 types,
//! several values per voxel, and the multi-file forms `data file: LIST` and
//! `data file: FORMAT MIN MAX STEP`.
//!
//! # Geometry
//! `space directions` gives, for each index axis, the world vector from one sample to the next,
//! and `space origin` is the world position of the centre of the first sample, so the centre of
//! voxel (i, j, k) is at `origin + i·d₀ + j·d₁ + k·d₂`. Without `space directions`, `spacings`
//! (default 1) give a diagonal affine (plus `space origin`, if any).
//!
//! The world frame of the returned affine is RAS, the frame of NIfTI, so one image saved by
//! Slicer or ITK as `.nii.gz` and as `.nrrd` loads with the same affine. NRRD's frame is
//! converted as 3D Slicer and ITK do: for `space: left-posterior-superior` (`LPS`, what both
//! write) RAS = diag(-1, -1, 1) · LPS, applied to the directions and the origin;
//! `left-anterior-superior` (`LAS`): diag(-1, 1, 1); `right-anterior-superior` (`RAS`) as is.
//! `scanner-xyz`, `3D-right-handed`, `3D-left-handed`, or only `space dimension: 3` have no
//! anatomical frame and are taken as is.
//!
//! The bounded header and payload reading it shares with the MetaImage and NumPy readers is in
//! `payload`, the frames in `geometry`, the element types and decoding in `decode`.

mod header;

use super::decode::{checked_sizes, volume_from_payload, DType, Endian};
use super::geometry::{affine_in_ras, check_affine, Frame};
use super::payload::{
    open_header, parse_f64, read_payload, short, single_data_file, Compression, Payload, Start,
    MAX_SKIP_BYTES,
};
use super::{ColourTable, Volume, VolumeError};
use crate::progress::Progress;
use glam::{DMat4, DVec3};
use header::{parse_int, parse_type, parse_vectors, read_header, space_frame, Header};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// The label colours of a 3D Slicer segmentation (`.seg.nrrd`): per segment N its
/// `SegmentN_LabelValue`, `SegmentN_Color` (three numbers in 0..1) and `SegmentN_Name`.
/// `None` when the header has no segment colours. Layered segmentations (several segments on
/// one label value in different layers) keep the first colour of each label value.
pub fn segment_colours(path: &Path) -> Result<Option<ColourTable>, VolumeError> {
    let herr = |m: String| VolumeError::new(path, m);
    let file = File::open(path).map_err(|e| herr(format!("cannot open: {e}")))?;
    let h = read_header(file).map_err(herr)?;
    // Segment number -> (label value, colour, name).
    type Segment = (Option<i64>, Option<[f64; 3]>, String);
    let mut segments: BTreeMap<u64, Segment> = BTreeMap::new();
    for (k, v) in &h.key_values {
        let Some(rest) = k.strip_prefix("Segment") else {
            continue;
        };
        let Some((num, what)) = rest.split_once('_') else {
            continue;
        };
        let Ok(num) = num.parse::<u64>() else {
            continue;
        };
        let e = segments.entry(num).or_insert((None, None, String::new()));
        match what {
            "LabelValue" => {
                e.0 =
                    Some(v.parse().map_err(|_| {
                        herr(format!("{k}:={v}: the label value is not an integer"))
                    })?)
            }
            "Color" => {
                let c: Vec<f64> = v
                    .split_whitespace()
                    .map(|x| x.parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| herr(format!("{k}:={v}: expected three numbers")))?;
                if c.len() != 3 || c.iter().any(|x| !(0.0..=1.0).contains(x)) {
                    return Err(herr(format!("{k}:={v}: expected three numbers in 0..1")));
                }
                e.1 = Some([c[0], c[1], c[2]]);
            }
            "Name" => e.2 = v.clone(),
            _ => {}
        }
    }
    let mut table = ColourTable::default();
    for (num, (value, colour, name)) in segments {
        if let Some(c) = colour {
            // Slicer writes LabelValue since 4.11; older files number segments from 1.
            let value = value.unwrap_or(num as i64 + 1);
            table.entries.entry(value).or_insert((c, name));
        }
    }
    Ok((!table.entries.is_empty()).then_some(table))
}

/// Everything decided from the header, before reading any voxel data.
#[derive(Debug)]
struct Plan {
    dims: [usize; 3],
    dtype: DType,
    endian: Endian,
    affine: DMat4,
    /// `Some` for detached data.
    data_file: Option<PathBuf>,
    line_skip: u64,
    /// Raw data: bytes to skip in the file after the line skip.
    byte_skip: u64,
    payload: Payload,
}

fn plan(h: &Header, header_path: &Path) -> Result<Plan, String> {
    let dimension = parse_int(h.req("dimension")?, "dimension")?;
    if !(dimension == 3 || dimension == 4) {
        return Err(format!(
            "dimension {dimension}: expected a 3D volume (dimension 3, or 4 with one axis of \
             size 1)"
        ));
    }
    let nd = dimension as usize;
    let dtype = parse_type(h.req("type")?)?;

    let sv = h.req("sizes")?;
    let words: Vec<&str> = sv.split_whitespace().collect();
    if words.len() != nd {
        return Err(format!(
            "sizes \"{}\" has {} values, dimension is {nd}",
            short(sv),
            words.len()
        ));
    }
    let mut sizes = Vec::with_capacity(nd);
    for w in &words {
        let s = w.parse::<i128>().map_err(|_| {
            format!(
                "sizes \"{}\": \"{}\" is not an integer",
                short(sv),
                short(w)
            )
        })?;
        if s < 1 {
            return Err(format!(
                "invalid sizes \"{}\": each must be at least 1",
                short(sv)
            ));
        }
        sizes.push(u64::try_from(s).unwrap_or(u64::MAX));
    }

    let compression = match h.req("encoding")?.to_ascii_lowercase().as_str() {
        "raw" => Compression::None,
        "gzip" | "gz" => Compression::Gzip,
        e @ ("bzip2" | "bz2" | "ascii" | "text" | "txt" | "hex") => {
            return Err(format!(
                "unsupported encoding \"{e}\" (supported: raw, gzip)"
            ))
        }
        e => return Err(format!("unknown encoding \"{}\"", short(e))),
    };
    let endian = match h.get("endian") {
        None if dtype.size() > 1 => {
            return Err(format!(
                "missing the field \"endian\" (required for {})",
                dtype.name()
            ))
        }
        None => Endian::Little,
        Some(e) => match e.to_ascii_lowercase().as_str() {
            "little" => Endian::Little,
            "big" => Endian::Big,
            _ => return Err(format!("unknown endian \"{}\"", short(e))),
        },
    };

    let frame = space_frame(h)?;
    let dirs = match h.get("space directions") {
        None => None,
        Some(v) => {
            if frame.is_none() {
                return Err(
                    "\"space directions\" needs a \"space\" or \"space dimension\" field".into(),
                );
            }
            let d = parse_vectors(v, "space directions")?;
            if d.len() != nd {
                return Err(format!(
                    "\"space directions\" has {} entries, dimension is {nd}",
                    d.len()
                ));
            }
            Some(d)
        }
    };
    let origin = match h.get("space origin") {
        None => DVec3::ZERO,
        Some(v) => {
            if frame.is_none() {
                return Err(
                    "\"space origin\" needs a \"space\" or \"space dimension\" field".into(),
                );
            }
            match parse_vectors(v, "space origin")?.as_slice() {
                [Some(o)] => *o,
                _ => {
                    return Err(format!(
                        "\"space origin: {}\" must be one (x,y,z) vector",
                        short(v)
                    ))
                }
            }
        }
    };
    let spacings = match h.get("spacings") {
        None => None,
        Some(v) => {
            let w: Vec<&str> = v.split_whitespace().collect();
            if w.len() != nd {
                return Err(format!(
                    "spacings \"{}\" has {} values, dimension is {nd}",
                    short(v),
                    w.len()
                ));
            }
            let s = w
                .iter()
                .map(|x| parse_f64(x, "spacings"))
                .collect::<Result<Vec<_>, _>>()?;
            Some(s)
        }
    };
    let kinds = match h.get("kinds") {
        None => None,
        Some(v) => {
            let w: Vec<String> = v.split_whitespace().map(|s| s.to_string()).collect();
            if w.len() != nd {
                return Err(format!(
                    "kinds \"{}\" has {} values, dimension is {nd}",
                    short(v),
                    w.len()
                ));
            }
            Some(w)
        }
    };
    let spatial_kind = |k: &str| {
        matches!(
            k.to_ascii_lowercase().as_str(),
            "domain" | "space" | "time" | "???" | "none"
        )
    };

    // The three spatial axes; in 4D, the other one must have size 1.
    let extra = if nd == 3 {
        None
    } else {
        let e = if let Some(d) = &dirs {
            let none: Vec<usize> = (0..nd).filter(|&a| d[a].is_none()).collect();
            match none.as_slice() {
                [a] => *a,
                _ => {
                    return Err(format!(
                        "4D data must have exactly one non-spatial axis (\"none\" in space \
                         directions), found {}",
                        none.len()
                    ))
                }
            }
        } else if let Some(k) = &kinds {
            let other: Vec<usize> = (0..nd).filter(|&a| !spatial_kind(&k[a])).collect();
            match other.as_slice() {
                [a] => *a,
                _ if sizes[0] == 1 => 0,
                _ => 3,
            }
        } else if sizes[0] == 1 {
            0
        } else {
            3
        };
        if sizes[e] != 1 {
            return Err(format!(
                "4D data with sizes \"{}\": only a single 3D volume is supported (axis {e} has \
                 {} values per voxel, must be 1)",
                short(sv),
                sizes[e]
            ));
        }
        Some(e)
    };
    let axes: Vec<usize> = (0..nd).filter(|&a| Some(a) != extra).collect();
    let axes = [axes[0], axes[1], axes[2]];
    if let Some(k) = &kinds {
        for &a in &axes {
            if !spatial_kind(&k[a]) {
                return Err(format!(
                    "axis {a} has kind \"{}\": only scalar 3D volumes are supported",
                    short(&k[a])
                ));
            }
        }
    }

    let dims64 = axes.map(|a| sizes[a]);
    let (_, nbytes) = checked_sizes(dims64, dtype.size())?;

    let affine = if let Some(d) = &dirs {
        let mut cols = [DVec3::ZERO; 3];
        for (c, &a) in cols.iter_mut().zip(&axes) {
            *c = d[a].ok_or_else(|| {
                format!("space directions: axis {a} is \"none\" but is a spatial axis")
            })?;
        }
        let m = affine_in_ras(cols, origin, frame.unwrap_or(Frame::AsIs));
        check_affine(&m, "space directions")?;
        m
    } else {
        let mut s = [1.0; 3];
        if let Some(sp) = &spacings {
            for (o, &a) in s.iter_mut().zip(&axes) {
                let x = sp[a];
                if !(x.is_finite() && x > 0.0) {
                    return Err(format!(
                        "invalid spacing {x} for axis {a}: spacings must be finite and > 0"
                    ));
                }
                *o = x;
            }
        }
        let cols = [
            DVec3::new(s[0], 0.0, 0.0),
            DVec3::new(0.0, s[1], 0.0),
            DVec3::new(0.0, 0.0, s[2]),
        ];
        let m = affine_in_ras(cols, origin, frame.unwrap_or(Frame::AsIs));
        check_affine(&m, "spacings")?;
        m
    };

    let data_file = match h.get("data file") {
        Some(v) => {
            single_data_file(v, "data file")?;
            let dir = header_path.parent().unwrap_or(Path::new(""));
            Some(dir.join(v.trim()))
        }
        None if h.data_offset.is_some() => None,
        None => {
            return Err(
                "no voxel data: the header has no \"data file\" field and does not end with \
                 the blank line that precedes attached data"
                    .into(),
            )
        }
    };
    let line_skip = match h.get("line skip") {
        None => 0,
        Some(v) => {
            let n = parse_int(v, "line skip")?;
            u64::try_from(n).map_err(|_| format!("invalid line skip {n}: must be >= 0"))?
        }
    };
    let byte_skip = match h.get("byte skip") {
        None => 0,
        Some(v) => parse_int(v, "byte skip")?,
    };
    if byte_skip < -1 {
        return Err(format!("invalid byte skip {byte_skip}: must be >= -1"));
    }
    let base = if data_file.is_some() {
        0
    } else {
        h.data_offset.unwrap_or(0)
    };
    // Raw data: byte skip is an offset in the file, applied after the line skip (at read
    // time); gzip data: bytes skipped in the decompressed stream (as Teem does).
    let (start, file_skip, skip_decompressed) = match (compression, byte_skip) {
        (Compression::None, -1) => (Start::FromEnd, 0, 0),
        (Compression::None, b) => (Start::At(base), b as u64, 0),
        (_, -1) => return Err("byte skip -1 is only allowed with raw encoding".into()),
        (_, b) if b as u64 > MAX_SKIP_BYTES => {
            return Err(format!("byte skip {b} is implausibly large for gzip data"))
        }
        (_, b) => (Start::At(base), 0, b as u64),
    };
    Ok(Plan {
        dims: dims64.map(|d| d as usize),
        dtype,
        endian,
        affine,
        data_file,
        line_skip,
        byte_skip: file_skip,
        payload: Payload {
            start,
            compression,
            skip_decompressed,
            compressed_len: None,
            nbytes,
            exact: false,
        },
    })
}

/// Offset after skipping `n` lines from `start` in `path` (scanning at most
/// [`MAX_SKIP_BYTES`]).
fn skip_lines(path: &Path, start: u64, n: u64) -> Result<u64, String> {
    if n == 0 {
        return Ok(start);
    }
    let f = File::open(path).map_err(|e| format!("cannot open: {e}"))?;
    let mut r = BufReader::new(f);
    r.seek(SeekFrom::Start(start))
        .map_err(|e| format!("read error: {e}"))?;
    let mut pos = start;
    let mut left = n;
    while left > 0 {
        if pos - start > MAX_SKIP_BYTES {
            return Err(format!(
                "line skip {n}: more than {MAX_SKIP_BYTES} bytes to skip"
            ));
        }
        let buf = r.fill_buf().map_err(|e| format!("read error: {e}"))?;
        if buf.is_empty() {
            return Err(format!(
                "truncated: line skip {n}, but the data file ends after {} lines",
                n - left
            ));
        }
        let (used, newline) = match buf.iter().position(|&b| b == b'\n') {
            Some(i) => (i + 1, true),
            None => (buf.len(), false),
        };
        r.consume(used);
        pos += used as u64;
        if newline {
            left -= 1;
        }
    }
    Ok(pos)
}

/// The detached data file a `.nhdr` header names (`None`: attached data, or a bad header).
pub fn data_file(path: &Path) -> Option<PathBuf> {
    let h = read_header(open_header(path, "NRRD").ok()?).ok()?;
    plan(&h, path).ok()?.data_file
}

/// Read a NRRD volume from a `.nrrd` or `.nhdr` file.
pub fn read(path: &Path, progress: &dyn Progress) -> Result<Volume, VolumeError> {
    let herr = |m: String| VolumeError::new(path, m);
    let file = open_header(path, "NRRD").map_err(herr)?;
    let h = read_header(file).map_err(herr)?;
    let mut p = plan(&h, path).map_err(herr)?;
    let data_path = p.data_file.clone().unwrap_or_else(|| path.to_path_buf());
    let derr = |m: String| match &p.data_file {
        Some(d) => VolumeError::new(path, format!("data file {}: {m}", d.display())),
        None => VolumeError::new(path, m),
    };
    if let Start::At(base) = p.payload.start {
        let after_lines = skip_lines(&data_path, base, p.line_skip).map_err(derr)?;
        let offset = after_lines
            .checked_add(p.byte_skip)
            .ok_or_else(|| derr(format!("byte skip {} is too large", p.byte_skip)))?;
        p.payload.start = Start::At(offset);
    }
    let data = read_payload(&data_path, &p.payload, progress).map_err(derr)?;
    volume_from_payload(path, p.dims, p.affine, data, p.dtype, p.endian).map_err(herr)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectors() {
        let v = parse_vectors("none (1,0,0) ( 0, 2.5 ,0)(0,0,-3)", "x").unwrap();
        assert_eq!(v.len(), 4);
        assert!(v[0].is_none());
        assert_eq!(v[2], Some(DVec3::new(0.0, 2.5, 0.0)));
        assert_eq!(v[3], Some(DVec3::new(0.0, 0.0, -3.0)));
        assert!(parse_vectors("(1,0)", "x").unwrap_err().contains("3"));
        assert!(parse_vectors("(1,0,0", "x").is_err());
        assert!(parse_vectors("(1,nan,0)", "x")
            .unwrap_err()
            .contains("finite"));
        assert!(parse_vectors("1,0,0", "x").is_err());
    }

    #[test]
    fn types() {
        assert_eq!(parse_type("unsigned  char").unwrap(), DType::U8);
        assert_eq!(parse_type("signed short int").unwrap(), DType::I16);
        assert_eq!(parse_type("double").unwrap(), DType::F64);
        assert!(parse_type("uint64").unwrap_err().contains("uint64"));
        assert!(parse_type("block").is_err());
        assert!(parse_type("char").is_err());
    }

    #[test]
    fn data_file_forms() {
        assert!(single_data_file("a b.raw", "data file").is_ok());
        assert!(single_data_file("LIST", "data file").is_err());
        assert!(single_data_file("LIST 2", "data file").is_err());
        assert!(single_data_file("slice%03d.raw 1 10 1", "data file").is_err());
        assert!(single_data_file(" ", "data file").is_err());
    }

    #[test]
    fn lps_to_ras() {
        let m = affine_in_ras(
            [DVec3::X, DVec3::Y * 2.0, DVec3::Z * 3.0],
            DVec3::new(1.0, 2.0, 3.0),
            Frame::Lps,
        );
        let p = m.transform_point3(DVec3::new(1.0, 1.0, 1.0));
        assert_eq!(p, DVec3::new(-2.0, -4.0, 6.0));
    }
}
