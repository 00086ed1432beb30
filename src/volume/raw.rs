//! Raw voxel data with a JSON sidecar (the format of `tests/data/*.json` + `*.raw`).
//!
//! Sidecar keys used: `file` (raw file name, relative to the JSON), `dims` ([nx, ny, nz]),
//! `dtype` (uint8, int16, uint16, int32, float32; also int8, float64 by conversion),
//! `affine_voxel_centre_to_world` (4x4, rows) or else `spacing` ([sx, sy, sz], diagonal affine),
//! and optionally `order` (must be x fastest) and `endian` (default little).

use super::decode::{check_finite, checked_sizes, decode, DType, Endian};
use super::geometry::{affine_from_rows, check_affine};
use super::ProgressReader;
use super::{Volume, VolumeError};
use crate::progress::Progress;
use glam::{DMat4, DVec4};
use serde_json::{Map, Value};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Sidecars are small; refuse to parse anything bigger than this.
const MAX_JSON_BYTES: u64 = 16 << 20;

fn has_ext(p: &Path, ext: &str) -> bool {
    p.extension()
        .map(|e| e.to_string_lossy().eq_ignore_ascii_case(ext))
        .unwrap_or(false)
}

/// The other file of a raw volume: the data file a `.json` sidecar names, or the sidecar of
/// a `.raw` file (`None` when there is none or it cannot be read).
pub fn companion(path: &Path) -> Option<PathBuf> {
    if has_ext(path, "json") {
        parse_sidecar(path).ok().map(|s| s.file)
    } else {
        Some(path.with_extension("json")).filter(|j| j.is_file())
    }
}

/// Read a raw volume given either its `.json` sidecar or its `.raw` data file.
pub fn read(path: &Path, progress: &dyn Progress) -> Result<Volume, VolumeError> {
    let given_raw = !has_ext(path, "json");
    let json_path = if given_raw {
        let j = path.with_extension("json");
        if !j.is_file() {
            return Err(VolumeError::new(
                path,
                format!(
                    "no JSON sidecar found for raw data (looked for {})",
                    j.display()
                ),
            ));
        }
        j
    } else {
        path.to_path_buf()
    };
    let jerr = |m: String| VolumeError::new(&json_path, m);
    let side = parse_sidecar(&json_path).map_err(jerr)?;

    let raw_path = if given_raw {
        path.to_path_buf()
    } else {
        side.file.clone()
    };
    let rerr = |m: String| VolumeError::new(&raw_path, m);
    let voxels = read_raw(&raw_path, &side, progress).map_err(rerr)?;
    Ok(Volume {
        dims: side.dims,
        voxels,
        affine: side.affine,
        source: path.to_path_buf(),
    })
}

/// What the sidecar says.
#[derive(Debug)]
struct Sidecar {
    file: PathBuf,
    dims: [usize; 3],
    dtype: DType,
    endian: Endian,
    nbytes: usize,
    affine: DMat4,
}

fn parse_sidecar(json_path: &Path) -> Result<Sidecar, String> {
    let mut f = File::open(json_path).map_err(|e| format!("cannot open JSON sidecar: {e}"))?;
    let len = f
        .metadata()
        .map_err(|e| format!("cannot stat JSON sidecar: {e}"))?
        .len();
    if len > MAX_JSON_BYTES {
        return Err(format!(
            "JSON sidecar is {len} bytes, larger than the {MAX_JSON_BYTES}-byte limit"
        ));
    }
    let mut text = String::new();
    f.read_to_string(&mut text)
        .map_err(|e| format!("cannot read JSON sidecar: {e}"))?;
    let v: Value = serde_json::from_str(&text).map_err(|e| format!("invalid JSON sidecar: {e}"))?;
    let obj = v
        .as_object()
        .ok_or("invalid JSON sidecar: the top level must be an object")?;
    parse_fields(obj, json_path)
}

fn key<'a>(obj: &'a Map<String, Value>, k: &str) -> Result<&'a Value, String> {
    obj.get(k)
        .ok_or_else(|| format!("JSON sidecar is missing the key \"{k}\""))
}

fn numbers<const N: usize>(v: &Value, what: &str) -> Result<[f64; N], String> {
    let bad = || format!("\"{what}\" must be an array of {N} finite numbers, got {v}");
    let a = v.as_array().ok_or_else(bad)?;
    if a.len() != N {
        return Err(bad());
    }
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(a) {
        *o = x.as_f64().filter(|x| x.is_finite()).ok_or_else(bad)?;
    }
    Ok(out)
}

fn parse_fields(obj: &Map<String, Value>, json_path: &Path) -> Result<Sidecar, String> {
    let dir = json_path.parent().unwrap_or(Path::new(""));
    let file = match obj.get("file") {
        None => json_path.with_extension("raw"),
        Some(Value::String(s)) if !s.is_empty() => dir.join(s),
        Some(other) => return Err(format!("\"file\" must be a file name, got {other}")),
    };

    let dv = key(obj, "dims")?;
    let bad_dims = || format!("\"dims\" must be an array of 3 positive integers, got {dv}");
    let da = dv
        .as_array()
        .filter(|a| a.len() == 3)
        .ok_or_else(bad_dims)?;
    let mut dims64 = [0u64; 3];
    for (d, x) in dims64.iter_mut().zip(da) {
        *d = x.as_u64().filter(|&d| d > 0).ok_or_else(bad_dims)?;
    }

    let tv = key(obj, "dtype")?;
    let t = tv
        .as_str()
        .ok_or_else(|| format!("\"dtype\" must be a string, got {tv}"))?;
    let dtype = match t.to_ascii_lowercase().as_str() {
        "uint8" | "u8" => DType::U8,
        "int8" | "i8" => DType::I8,
        "int16" | "i16" => DType::I16,
        "uint16" | "u16" => DType::U16,
        "int32" | "i32" => DType::I32,
        "float32" | "f32" => DType::F32,
        "float64" | "f64" => DType::F64,
        _ => {
            return Err(format!(
                "unsupported dtype \"{t}\" (supported: uint8, int16, uint16, int32, float32, \
                 and int8, float64 by conversion)"
            ))
        }
    };

    let endian = match obj.get("endian").or_else(|| obj.get("byte_order")) {
        None => Endian::Little,
        Some(Value::String(s)) => match s.to_ascii_lowercase().as_str() {
            "little" | "le" | "<" => Endian::Little,
            "big" | "be" | ">" => Endian::Big,
            _ => {
                return Err(format!(
                    "unknown byte order \"{s}\" (use \"little\" or \"big\")"
                ))
            }
        },
        Some(other) => return Err(format!("byte order must be a string, got {other}")),
    };

    if let Some(o) = obj.get("order") {
        let s = o.as_str().unwrap_or("").to_ascii_lowercase();
        if !(s.contains("x fastest") || s.contains("fortran") || s == "f") {
            return Err(format!(
                "unsupported voxel order {o}: only x fastest (Fortran order) is supported"
            ));
        }
    }

    let affine = if let Some(av) = obj.get("affine_voxel_centre_to_world") {
        let bad =
            || format!("\"affine_voxel_centre_to_world\" must be 4 rows of 4 numbers, got {av}");
        let rows = av.as_array().filter(|r| r.len() == 4).ok_or_else(bad)?;
        let mut r4 = [[0.0; 4]; 4];
        for (dst, row) in r4.iter_mut().zip(rows) {
            *dst = numbers::<4>(row, "affine_voxel_centre_to_world").map_err(|_| bad())?;
        }
        let m = DMat4::from_cols_array_2d(&r4).transpose();
        check_affine(&m, "affine_voxel_centre_to_world")?;
        // Rebuild from the top three rows so the last row is exactly [0, 0, 0, 1].
        affine_from_rows([r4[0], r4[1], r4[2]])
    } else if let Some(sv) = obj.get("spacing") {
        let s = numbers::<3>(sv, "spacing")?;
        if !s.iter().all(|&x| x > 0.0) {
            return Err(format!("\"spacing\" must be 3 positive numbers, got {sv}"));
        }
        DMat4::from_diagonal(DVec4::new(s[0], s[1], s[2], 1.0))
    } else {
        return Err(
            "JSON sidecar has neither \"affine_voxel_centre_to_world\" nor \"spacing\"".into(),
        );
    };

    let (_, nbytes) = checked_sizes(dims64, dtype.size())?;
    Ok(Sidecar {
        file,
        dims: dims64.map(|d| d as usize),
        dtype,
        endian,
        nbytes,
        affine,
    })
}

fn read_raw(
    raw_path: &Path,
    side: &Sidecar,
    progress: &dyn Progress,
) -> Result<super::Voxels, String> {
    let f = File::open(raw_path).map_err(|e| format!("cannot open raw data file: {e}"))?;
    let meta = f
        .metadata()
        .map_err(|e| format!("cannot stat raw data file: {e}"))?;
    if meta.is_dir() {
        return Err("is a directory, not a raw data file".into());
    }
    let [a, b, c] = side.dims;
    if meta.len() != side.nbytes as u64 {
        return Err(format!(
            "raw data size mismatch: expected {} bytes ({a}x{b}x{c} {}), file has {} bytes",
            side.nbytes,
            side.dtype.name(),
            meta.len()
        ));
    }
    let mut data = vec![0u8; side.nbytes];
    ProgressReader::new(f, raw_path, meta.len(), progress)
        .read_exact(&mut data)
        .map_err(|e| format!("cannot read raw data file: {e}"))?;
    let voxels = decode(&data, side.dtype, side.endian)?;
    check_finite(&voxels)?;
    Ok(voxels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn fields(v: Value) -> Result<Sidecar, String> {
        parse_fields(v.as_object().unwrap(), Path::new("/d/x.json"))
    }

    #[test]
    fn spacing_and_affine() {
        let s =
            fields(json!({"dims": [2, 3, 4], "dtype": "int16", "spacing": [0.5, 1, 2]})).unwrap();
        assert_eq!(s.dims, [2, 3, 4]);
        assert_eq!(s.nbytes, 48);
        assert_eq!(s.file, PathBuf::from("/d/x.raw"));
        assert!(s
            .affine
            .abs_diff_eq(DMat4::from_diagonal(DVec4::new(0.5, 1.0, 2.0, 1.0)), 0.0));

        let s = fields(json!({"file": "y.bin", "dims": [1, 1, 1], "dtype": "float32",
            "affine_voxel_centre_to_world": [[0, -1, 0, 5], [2, 0, 0, 6], [0, 0, 3, 7], [0, 0, 0, 1]],
            "spacing": [9, 9, 9]}))
        .unwrap();
        assert_eq!(s.file, PathBuf::from("/d/y.bin"));
        let p = s.affine.transform_point3(glam::DVec3::new(1.0, 1.0, 1.0));
        assert_eq!(p, glam::DVec3::new(4.0, 8.0, 10.0));
    }

    #[test]
    fn bad_fields() {
        let cases = [
            (json!({"dtype": "uint8", "spacing": [1, 1, 1]}), "\"dims\""),
            (
                json!({"dims": [1, 1, 1], "spacing": [1, 1, 1]}),
                "\"dtype\"",
            ),
            (json!({"dims": [1, 1, 1], "dtype": "uint8"}), "spacing"),
            (
                json!({"dims": [1, 0, 1], "dtype": "uint8", "spacing": [1, 1, 1]}),
                "dims",
            ),
            (
                json!({"dims": [1, -1, 1], "dtype": "uint8", "spacing": [1, 1, 1]}),
                "dims",
            ),
            (
                json!({"dims": [1, 1], "dtype": "uint8", "spacing": [1, 1, 1]}),
                "dims",
            ),
            (
                json!({"dims": [1, 1, 1], "dtype": "complex", "spacing": [1, 1, 1]}),
                "complex",
            ),
            (
                json!({"dims": [1, 1, 1], "dtype": "uint8", "spacing": [1, 0, 1]}),
                "spacing",
            ),
            (
                json!({"dims": [1, 1, 1], "dtype": "uint8", "spacing": [1, 1, 1], "order": "C"}),
                "order",
            ),
            (
                json!({"dims": [1, 1, 1], "dtype": "uint8",
                "affine_voxel_centre_to_world": [[1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}),
                "singular",
            ),
            (
                json!({"dims": [1, 1, 1], "dtype": "uint8",
                "affine_voxel_centre_to_world": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}),
                "4 rows",
            ),
            (
                json!({"dims": [4000000000u64, 4000000000u64, 4000000000u64], "dtype": "uint8",
                "spacing": [1, 1, 1]}),
                "too large",
            ),
        ];
        for (v, want) in cases {
            let e = fields(v.clone()).unwrap_err();
            assert!(e.contains(want), "{v}: {e}");
        }
    }
}
