//! MetaImage reader (ITK's MetaIO format): `.mha` (text header and voxel data in one file,
//! `ElementDataFile = LOCAL`) and `.mhd` (text header; data in the file named by
//! `ElementDataFile`, relative to the header's directory).
//!
//! Header lines are `Key = Value` (keys matched case-insensitively); the header ends with the
//! `ElementDataFile` line, and for `LOCAL` the data start right after it. Keys used: `NDims` (3,
//! or 4 with a last size of 1), `DimSize`, `ElementType` (`MET_UCHAR`, `MET_CHAR`, `MET_USHORT`,
//! `MET_SHORT`, `MET_UINT`, `MET_INT`, `MET_LONG`/`MET_ULONG` (4 bytes in MetaIO),
//! `MET_LONG_LONG`, `MET_FLOAT`, `MET_DOUBLE`; converted as in the NIfTI reader: int8 → int16,
//! uint32 and int64 → int32 when every value fits, double → float32), `ElementSpacing` (else
//! `ElementSize`, else 1), `Offset` (or `Position`, `Origin`), `TransformMatrix` (or
//! `Rotation`, `Orientation`), `BinaryDataByteOrderMSB` / `ElementByteOrderMSB`,
//! `CompressedData` (a zlib stream, decompressed only up to the size the header promises),
//! `CompressedDataSize`, `HeaderSize` (bytes to skip at the start of a separate data file;
//! -1: the data are its last bytes; not with `LOCAL`), `ElementNumberOfChannels` (must be 1), `BinaryData` (must be true),
//! `ObjectType` (must be `Image`). Other keys are ignored. Refused with a clear error:
//! `ElementDataFile = LIST` and numbered-file patterns, ASCII data, multi-channel and
//! uint64 images.
//!
//! # Geometry
//! As in ITK, the centre of voxel `n` (an index vector) is at `Offset + D · diag(ElementSpacing)
//! · n`, where `D` is the direction matrix. `TransformMatrix` lists `D` column by column, the
//! way ITK writes it: its first three numbers are the world direction of index axis 0, the next
//! three of axis 1, then axis 2 (so `1 0 0 0 1 0 0 0 1` is the identity, and `0 1 0 -1 0 0 0 0 1`
//! means axis 0 runs along world +y and axis 1 along world -x).
//!
//! MetaImage world coordinates are ITK's, which are LPS. They are converted to this crate's RAS
//! world as 3D Slicer does when it loads a MetaImage, and exactly as the NRRD reader converts
//! `space: left-posterior-superior`: RAS = diag(-1, -1, 1) · LPS, applied to the directions and
//! the offset. `AnatomicalOrientation` (e.g. `RAI`) only describes the index axes in that LPS
//! world; ITK derives it from `TransformMatrix` when writing and ignores it when reading, and so
//! does this reader (its value is not checked).

use super::decode::{checked_sizes, volume_from_payload, DType, Endian};
use super::geometry::{affine_in_ras, check_affine, Frame};
use super::payload::{
    open_header, parse_f64, read_payload, short, single_data_file, Compression, HeaderLines,
    Payload, Start,
};
use super::{Volume, VolumeError};
use crate::progress::Progress;
use glam::{DMat4, DVec3};
use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};

/// The keys this reader interprets (a repeated one is an error; other keys are ignored).
const KNOWN_KEYS: &[&str] = &[
    "ObjectType",
    "NDims",
    "DimSize",
    "ElementType",
    "ElementSpacing",
    "ElementSize",
    "Offset",
    "Position",
    "Origin",
    "TransformMatrix",
    "Rotation",
    "Orientation",
    "BinaryData",
    "BinaryDataByteOrderMSB",
    "ElementByteOrderMSB",
    "CompressedData",
    "CompressedDataSize",
    "HeaderSize",
    "ElementNumberOfChannels",
    "ElementDataFile",
];

/// A parsed header: values by lower-case key (with the key as written, for messages).
#[derive(Debug)]
struct Header {
    fields: HashMap<String, (String, String)>,
    /// Offset just after the `ElementDataFile` line.
    data_offset: u64,
}

impl Header {
    fn get(&self, k: &str) -> Option<&str> {
        self.fields
            .get(&k.to_ascii_lowercase())
            .map(|(_, v)| v.as_str())
    }
    /// The first of `keys` present, with the key as written.
    fn first(&self, keys: &[&str]) -> Option<(&str, &str)> {
        keys.iter().find_map(|k| {
            self.fields
                .get(&k.to_ascii_lowercase())
                .map(|(n, v)| (n.as_str(), v.as_str()))
        })
    }
    fn req(&self, k: &str) -> Result<&str, String> {
        self.get(k)
            .ok_or_else(|| format!("missing the required key \"{k}\""))
    }
}

fn read_header(file: File) -> Result<Header, String> {
    let mut lines = HeaderLines::new(file);
    if lines.peek()?.is_empty() {
        return Err("empty file: expected a MetaImage header (\"ObjectType = Image\")".into());
    }
    let mut fields: HashMap<String, (String, String)> = HashMap::new();
    loop {
        let Some(line) = lines.next_line()? else {
            return Err(
                "the header ends without an \"ElementDataFile\" line (not a MetaImage file, \
                 or truncated)"
                    .into(),
            );
        };
        let n = lines.line_no();
        if line.trim().is_empty() {
            continue;
        }
        let not_kv = || {
            format!(
                "header line {n} is not \"Key = Value\": \"{}\"{}",
                short(&line),
                if n == 1 {
                    " (not a MetaImage file)"
                } else {
                    ""
                }
            )
        };
        let Some(eq) = line.find('=') else {
            return Err(not_kv());
        };
        let key = line[..eq].trim();
        let value = line[eq + 1..].trim();
        if key.is_empty() || !key.chars().all(|c| c.is_ascii_graphic()) {
            return Err(not_kv());
        }
        let lower = key.to_ascii_lowercase();
        let known = KNOWN_KEYS.iter().any(|k| k.eq_ignore_ascii_case(key));
        if fields.contains_key(&lower) {
            if known {
                return Err(format!(
                    "header line {n}: key \"{}\" appears twice",
                    short(key)
                ));
            }
        } else {
            fields.insert(lower.clone(), (key.to_string(), value.to_string()));
        }
        if lower == "elementdatafile" {
            return Ok(Header {
                fields,
                data_offset: lines.offset(),
            });
        }
    }
}

fn parse_bool(v: &str, key: &str) -> Result<bool, String> {
    match v.to_ascii_lowercase().as_str() {
        "true" | "t" | "1" | "yes" => Ok(true),
        "false" | "f" | "0" | "no" => Ok(false),
        _ => Err(format!("{key} = \"{}\" is not True or False", short(v))),
    }
}

fn parse_ints(v: &str, key: &str) -> Result<Vec<i128>, String> {
    v.split_whitespace()
        .take(17)
        .map(|w| {
            w.parse::<i128>().map_err(|_| {
                format!(
                    "{key} = \"{}\": \"{}\" is not an integer",
                    short(v),
                    short(w)
                )
            })
        })
        .collect()
}

/// Exactly `n` finite numbers.
fn parse_floats(v: &str, key: &str, n: usize) -> Result<Vec<f64>, String> {
    let w: Vec<&str> = v.split_whitespace().take(n + 1).collect();
    if w.len() != n {
        return Err(format!("{key} = \"{}\" must have {n} numbers", short(v)));
    }
    let x = w
        .iter()
        .map(|s| parse_f64(s, key))
        .collect::<Result<Vec<_>, _>>()?;
    if !x.iter().all(|x| x.is_finite()) {
        return Err(format!("{key} = \"{}\" has non-finite values", short(v)));
    }
    Ok(x)
}

fn parse_type(v: &str) -> Result<DType, String> {
    Ok(match v.to_ascii_uppercase().as_str() {
        "MET_UCHAR" => DType::U8,
        "MET_CHAR" => DType::I8,
        "MET_USHORT" => DType::U16,
        "MET_SHORT" => DType::I16,
        "MET_UINT" | "MET_ULONG" => DType::U32,
        "MET_INT" | "MET_LONG" => DType::I32,
        "MET_LONG_LONG" => DType::I64,
        "MET_FLOAT" => DType::F32,
        "MET_DOUBLE" => DType::F64,
        _ => {
            return Err(format!(
                "unsupported ElementType \"{}\" (supported: MET_UCHAR, MET_CHAR, MET_USHORT, \
                 MET_SHORT, MET_UINT, MET_INT, MET_LONG, MET_ULONG, MET_LONG_LONG, MET_FLOAT, \
                 MET_DOUBLE)",
                short(v)
            ))
        }
    })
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
    payload: Payload,
}

fn plan(h: &Header, header_path: &Path) -> Result<Plan, String> {
    if let Some(t) = h.get("ObjectType") {
        if !t.eq_ignore_ascii_case("Image") {
            return Err(format!(
                "ObjectType = {}: only images are supported",
                short(t)
            ));
        }
    }
    let nd = match parse_ints(h.req("NDims")?, "NDims")?.as_slice() {
        [n @ (3 | 4)] => *n as usize,
        [n] => {
            return Err(format!(
                "NDims = {n}: expected a 3D volume (NDims = 3, or 4 with a last size of 1)"
            ))
        }
        _ => return Err("NDims must be one integer".into()),
    };
    let dv = h.req("DimSize")?;
    let sizes = parse_ints(dv, "DimSize")?;
    if sizes.len() != nd {
        return Err(format!(
            "DimSize = \"{}\" must have NDims = {nd} values",
            short(dv)
        ));
    }
    if sizes.iter().any(|&s| s < 1) {
        return Err(format!(
            "invalid DimSize \"{}\": each must be at least 1",
            short(dv)
        ));
    }
    if nd == 4 && sizes[3] != 1 {
        return Err(format!(
            "4D data with DimSize \"{}\": only a single 3D volume is supported (the last size \
             must be 1)",
            short(dv)
        ));
    }
    let dims64 = [0, 1, 2].map(|a| u64::try_from(sizes[a]).unwrap_or(u64::MAX));
    if let Some(c) = h.get("ElementNumberOfChannels") {
        if parse_ints(c, "ElementNumberOfChannels")?.as_slice() != [1] {
            return Err(format!(
                "ElementNumberOfChannels = {}: only one value per voxel is supported",
                short(c)
            ));
        }
    }
    let dtype = parse_type(h.req("ElementType")?)?;
    let (_, nbytes) = checked_sizes(dims64, dtype.size())?;

    if let Some(b) = h.get("BinaryData") {
        if !parse_bool(b, "BinaryData")? {
            return Err("BinaryData = False (ASCII voxel data) is not supported".into());
        }
    }
    let msb = |k: &str| h.get(k).map(|v| parse_bool(v, k)).transpose();
    let endian = match (msb("BinaryDataByteOrderMSB")?, msb("ElementByteOrderMSB")?) {
        (Some(a), Some(b)) if a != b => {
            return Err("BinaryDataByteOrderMSB and ElementByteOrderMSB disagree".into())
        }
        (Some(true), _) | (_, Some(true)) => Endian::Big,
        _ => Endian::Little,
    };
    let compressed = match h.get("CompressedData") {
        None => false,
        Some(v) => parse_bool(v, "CompressedData")?,
    };
    let compressed_len = match h.get("CompressedDataSize") {
        Some(v) if compressed => match parse_ints(v, "CompressedDataSize")?.as_slice() {
            [n] if *n >= 0 => Some(u64::try_from(*n).unwrap_or(u64::MAX)),
            _ => {
                return Err(format!(
                    "invalid CompressedDataSize = {}: must be one integer >= 0",
                    short(v)
                ))
            }
        },
        _ => None,
    };
    let header_size = match h.get("HeaderSize") {
        None => 0,
        Some(v) => match parse_ints(v, "HeaderSize")?.as_slice() {
            [n] if *n >= -1 => i64::try_from(*n).unwrap_or(i64::MAX),
            _ => {
                return Err(format!(
                    "invalid HeaderSize = {}: must be one integer >= -1",
                    short(v)
                ))
            }
        },
    };

    // Geometry (ITK: LPS world).
    let spacing = match h.first(&["ElementSpacing", "ElementSize"]) {
        None => vec![1.0; nd],
        Some((k, v)) => {
            let s = parse_floats(v, k, nd)?;
            if !s[..3].iter().all(|&x| x > 0.0) {
                return Err(format!(
                    "invalid {k} = \"{}\": each spacing must be > 0",
                    short(v)
                ));
            }
            s
        }
    };
    let origin = match h.first(&["Offset", "Position", "Origin"]) {
        None => DVec3::ZERO,
        Some((k, v)) => {
            let o = parse_floats(v, k, nd)?;
            DVec3::new(o[0], o[1], o[2])
        }
    };
    let cols = match h.first(&["TransformMatrix", "Rotation", "Orientation"]) {
        None => [DVec3::X, DVec3::Y, DVec3::Z],
        Some((k, v)) => {
            let m = parse_floats(v, k, nd * nd)?;
            // Column-wise: entries [c*nd .. c*nd+3] are the direction of index axis c.
            [0, 1, 2].map(|c| DVec3::new(m[c * nd], m[c * nd + 1], m[c * nd + 2]))
        }
    };
    let cols = [0, 1, 2].map(|c| cols[c] * spacing[c]);
    let affine = affine_in_ras(cols, origin, Frame::Lps);
    check_affine(&affine, "TransformMatrix with ElementSpacing")?;

    let df = h.req("ElementDataFile")?;
    let data_file = if df.eq_ignore_ascii_case("LOCAL") {
        None
    } else {
        single_data_file(df, "ElementDataFile")?;
        let dir = header_path.parent().unwrap_or(Path::new(""));
        Some(dir.join(df))
    };
    let start = match (header_size, &data_file) {
        (-1, _) if compressed => {
            return Err("HeaderSize = -1 is only possible with uncompressed data".into())
        }
        (-1, _) => Start::FromEnd,
        (0, None) => Start::At(h.data_offset),
        (n, None) => {
            return Err(format!(
                "HeaderSize = {n} with ElementDataFile = LOCAL is not supported"
            ))
        }
        // A positive HeaderSize is the number of bytes before the data in the data file.
        (n, Some(_)) => Start::At(n as u64),
    };
    Ok(Plan {
        dims: dims64.map(|d| d as usize),
        dtype,
        endian,
        affine,
        data_file,
        payload: Payload {
            start,
            compression: if compressed {
                Compression::Zlib
            } else {
                Compression::None
            },
            skip_decompressed: 0,
            compressed_len,
            nbytes,
            exact: false,
        },
    })
}

/// The data file a `.mhd` header names (`None`: `LOCAL` data, or a bad header).
pub fn data_file(path: &Path) -> Option<PathBuf> {
    let h = read_header(open_header(path, "MetaImage").ok()?).ok()?;
    plan(&h, path).ok()?.data_file
}

/// Read a MetaImage volume from a `.mha` or `.mhd` file.
pub fn read(path: &Path, progress: &dyn Progress) -> Result<Volume, VolumeError> {
    let herr = |m: String| VolumeError::new(path, m);
    let file = open_header(path, "MetaImage").map_err(herr)?;
    let h = read_header(file).map_err(herr)?;
    let p = plan(&h, path).map_err(herr)?;
    let data_path = p.data_file.clone().unwrap_or_else(|| path.to_path_buf());
    let data = read_payload(&data_path, &p.payload, progress).map_err(|m| match &p.data_file {
        Some(d) => VolumeError::new(path, format!("data file {}: {m}", d.display())),
        None => VolumeError::new(path, m),
    })?;
    volume_from_payload(path, p.dims, p.affine, data, p.dtype, p.endian).map_err(herr)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bools_and_types() {
        assert!(parse_bool("True", "k").unwrap());
        assert!(!parse_bool("false", "k").unwrap());
        assert!(parse_bool("maybe", "k").is_err());
        assert_eq!(parse_type("met_short").unwrap(), DType::I16);
        assert!(parse_type("MET_ULONG_LONG").is_err());
        assert!(parse_type("MET_UCHAR_ARRAY").is_err());
    }

    #[test]
    fn floats() {
        assert_eq!(
            parse_floats("1 2.5 -3", "k", 3).unwrap(),
            vec![1.0, 2.5, -3.0]
        );
        assert!(parse_floats("1 2", "k", 3).is_err());
        assert!(parse_floats("1 2 3 4", "k", 3).is_err());
        assert!(parse_floats("1 nan 3", "k", 3)
            .unwrap_err()
            .contains("non-finite"));
        assert!(parse_floats("1 x 3", "k", 3).is_err());
    }
}
