//! NumPy `.npy` reader (format versions 1.0, 2.0 and 3.0, as `numpy.save` writes them).
//!
//! Element types (`descr`): `|b1` (bool, read as uint8 0/1), `u1`, `i1` (→ int16), `u2`, `i2`,
//! `u4` and `i8` (→ int32 when every value fits), `i4`, `f4`, `f8` (→ float32), little-endian
//! (`<`) or big-endian (`>`); one-byte types with any of `|`, `<`, `>`. Refused with a clear
//! error: other types (uint64, float16, complex, strings, objects, structured dtypes), shapes
//! that are not 3D, headers that are not the dict `numpy.save` writes.
//!
//! # Axis order
//! The grid is indexed `[x, y, z]` with x fastest in memory, so neither order needs a copy:
//! * C order (`fortran_order: False`, numpy's default): the last index is fastest, so an array
//!   of shape `(Z, Y, X)` — indexed `arr[z, y, x]`, as napari and most numpy code do — is read
//!   as dims `[X, Y, Z]`: x = the array's last axis, z = its first.
//! * Fortran order (`fortran_order: True`): the first index is fastest, so an array of shape
//!   `(X, Y, Z)` — indexed `arr[x, y, z]`, e.g. nibabel's `get_fdata()` — is read as dims
//!   `[X, Y, Z]`: x = the array's first axis.
//!
//! A C-order array indexed `arr[x, y, z]` (e.g. `np.ascontiguousarray` of a nibabel array) is
//! therefore read with x and z swapped; save it with `np.asfortranarray` or transpose it to
//! `(Z, Y, X)`. A 4D shape is accepted when its slowest axis has size 1 (`(1, Z, Y, X)` in C
//! order, `(X, Y, Z, 1)` in Fortran order).
//!
//! # Geometry
//! A `.npy` file has none: spacing 1 and the identity affine, unless a JSON sidecar `NAME.json`
//! sits beside `NAME.npy` with `affine_voxel_centre_to_world` (4x4, rows, as for raw data) or
//! `spacing` ([sx, sy, sz], in the x, y, z order above); its optional `dims` must match.

use super::decode::{check_finite, checked_sizes, decode, DType, Endian};
use super::geometry::{affine_from_rows, check_affine};
use super::payload::{read_payload, read_up_to, short, Compression, Payload, Start};
use super::{Volume, VolumeError, Voxels};
use crate::progress::Progress;
use glam::{DMat4, DVec4};
use serde_json::Value;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

const MAGIC: &[u8; 6] = b"\x93NUMPY";
/// Largest header we parse (numpy itself refuses more than 10 000 bytes by default).
const MAX_HEADER_LEN: usize = 1 << 20;
/// Sidecars are small; refuse to parse anything bigger than this.
const MAX_JSON_BYTES: u64 = 16 << 20;
/// Deepest nesting of tuples and lists in a header.
const MAX_DEPTH: usize = 8;

/// A Python literal, as far as `.npy` headers use them.
#[derive(Debug, Clone, PartialEq)]
enum Lit {
    Str(String),
    Int(i128),
    Bool(bool),
    None,
    Seq(Vec<Lit>),
    Dict(Vec<(Lit, Lit)>),
}

struct Parser<'a> {
    s: &'a [char],
    i: usize,
}

impl Parser<'_> {
    fn ws(&mut self) {
        while self.i < self.s.len() && self.s[self.i].is_whitespace() {
            self.i += 1;
        }
    }
    fn peek(&self) -> Option<char> {
        self.s.get(self.i).copied()
    }
    fn err(&self, what: &str) -> String {
        format!("invalid .npy header: {what} at character {}", self.i)
    }
    fn expect(&mut self, c: char) -> Result<(), String> {
        self.ws();
        if self.peek() == Some(c) {
            self.i += 1;
            Ok(())
        } else {
            Err(self.err(&format!("expected '{c}'")))
        }
    }

    fn value(&mut self, depth: usize) -> Result<Lit, String> {
        if depth > MAX_DEPTH {
            return Err(self.err("nesting too deep"));
        }
        self.ws();
        match self.peek() {
            Some(q @ ('\'' | '"')) => {
                self.i += 1;
                let mut out = String::new();
                loop {
                    match self.peek() {
                        None => return Err(self.err("unterminated string")),
                        Some(c) if c == q => {
                            self.i += 1;
                            return Ok(Lit::Str(out));
                        }
                        Some('\\') => {
                            self.i += 1;
                            match self.peek() {
                                None => return Err(self.err("unterminated string")),
                                Some(c) => out.push(c),
                            }
                            self.i += 1;
                        }
                        Some(c) => {
                            out.push(c);
                            self.i += 1;
                        }
                    }
                }
            }
            Some(open @ ('(' | '[')) => {
                let close = if open == '(' { ')' } else { ']' };
                self.i += 1;
                let mut items = Vec::new();
                loop {
                    self.ws();
                    if self.peek() == Some(close) {
                        self.i += 1;
                        return Ok(Lit::Seq(items));
                    }
                    items.push(self.value(depth + 1)?);
                    self.ws();
                    match self.peek() {
                        Some(',') => self.i += 1,
                        Some(c) if c == close => {}
                        _ => return Err(self.err(&format!("expected ',' or '{close}'"))),
                    }
                }
            }
            Some('{') => {
                self.i += 1;
                let mut items = Vec::new();
                loop {
                    self.ws();
                    if self.peek() == Some('}') {
                        self.i += 1;
                        return Ok(Lit::Dict(items));
                    }
                    let k = self.value(depth + 1)?;
                    self.expect(':')?;
                    let v = self.value(depth + 1)?;
                    items.push((k, v));
                    self.ws();
                    match self.peek() {
                        Some(',') => self.i += 1,
                        Some('}') => {}
                        _ => return Err(self.err("expected ',' or '}'")),
                    }
                }
            }
            Some(c) if c == '-' || c == '+' || c.is_ascii_digit() => {
                let start = self.i;
                self.i += 1;
                while self.peek().is_some_and(|c| c.is_ascii_digit()) {
                    self.i += 1;
                }
                let text: String = self.s[start..self.i].iter().collect();
                // Python 2 long suffix, as old numpy wrote shapes: (64L, 64L, 64L).
                if matches!(self.peek(), Some('L' | 'l')) {
                    self.i += 1;
                }
                text.parse::<i128>()
                    .map(Lit::Int)
                    .map_err(|_| self.err(&format!("bad integer \"{}\"", short(&text))))
            }
            Some(c) if c.is_ascii_alphabetic() => {
                let start = self.i;
                while self.peek().is_some_and(|c| c.is_ascii_alphanumeric()) {
                    self.i += 1;
                }
                let word: String = self.s[start..self.i].iter().collect();
                match word.as_str() {
                    "True" => Ok(Lit::Bool(true)),
                    "False" => Ok(Lit::Bool(false)),
                    "None" => Ok(Lit::None),
                    _ => Err(self.err(&format!("unexpected \"{}\"", short(&word)))),
                }
            }
            _ => Err(self.err("unexpected character")),
        }
    }
}

/// What the header says.
#[derive(Debug, PartialEq)]
struct Header {
    dtype: DType,
    endian: Endian,
    is_bool: bool,
    fortran: bool,
    shape: Vec<u64>,
}

fn parse_descr(d: &str) -> Result<(DType, Endian, bool), String> {
    let (order, code) = match d.chars().next() {
        Some(c @ ('<' | '>' | '|' | '=')) => (Some(c), &d[1..]),
        _ => (None, d),
    };
    let (dtype, is_bool) = match code {
        "b1" | "?" => (DType::U8, true),
        "u1" => (DType::U8, false),
        "i1" => (DType::I8, false),
        "u2" => (DType::U16, false),
        "i2" => (DType::I16, false),
        "u4" => (DType::U32, false),
        "i4" => (DType::I32, false),
        "i8" => (DType::I64, false),
        "f4" => (DType::F32, false),
        "f8" => (DType::F64, false),
        _ => {
            let what = match code {
                "u8" => " (uint64)",
                "f2" => " (float16)",
                "c8" | "c16" => " (complex)",
                "O" => " (Python objects)",
                _ => "",
            };
            return Err(format!(
                "unsupported dtype '{}'{what}; supported: |b1, u1, i1, u2, i2, u4, i4, i8, f4, \
                 f8 (little- or big-endian)",
                short(d)
            ));
        }
    };
    let endian = match order {
        Some('>') => Endian::Big,
        Some('|') if dtype.size() > 1 => {
            return Err(format!(
                "dtype '{}': byte order '|' is only for one-byte types",
                short(d)
            ))
        }
        // numpy writes '<' or '>' explicitly; '=' (native) and none are taken as
        // little-endian, the byte order of every machine numpy writes them on in practice.
        _ => Endian::Little,
    };
    Ok((dtype, endian, is_bool))
}

fn parse_header_dict(text: &str) -> Result<Header, String> {
    let chars: Vec<char> = text.chars().collect();
    let mut p = Parser { s: &chars, i: 0 };
    let v = p.value(0)?;
    p.ws();
    if p.i != chars.len() {
        return Err(p.err("unexpected text after the header dict"));
    }
    let Lit::Dict(items) = v else {
        return Err("invalid .npy header: not a dict".into());
    };
    let mut descr = None;
    let mut fortran = None;
    let mut shape = None;
    for (k, v) in items {
        let Lit::Str(k) = k else {
            return Err("invalid .npy header: a key is not a string".into());
        };
        let slot = match k.as_str() {
            "descr" => &mut descr,
            "fortran_order" => &mut fortran,
            "shape" => &mut shape,
            _ => {
                return Err(format!(
                    "invalid .npy header: unexpected key '{}' (expected descr, fortran_order, \
                     shape)",
                    short(&k)
                ))
            }
        };
        if slot.replace(v).is_some() {
            return Err(format!("invalid .npy header: key '{k}' appears twice"));
        }
    }
    let missing = |k: &str| format!("invalid .npy header: missing the key '{k}'");
    let (dtype, endian, is_bool) = match descr.ok_or_else(|| missing("descr"))? {
        Lit::Str(d) => parse_descr(&d)?,
        Lit::Seq(_) => return Err("structured dtypes (a list of fields) are not supported".into()),
        other => return Err(format!("invalid .npy header: descr is {other:?}")),
    };
    let fortran = match fortran.ok_or_else(|| missing("fortran_order"))? {
        Lit::Bool(b) => b,
        other => {
            return Err(format!(
                "invalid .npy header: fortran_order is {}, expected True or False",
                short(&format!("{other:?}"))
            ))
        }
    };
    let shape_lit = shape.ok_or_else(|| missing("shape"))?;
    let Lit::Seq(items) = shape_lit else {
        return Err("invalid .npy header: shape is not a tuple".into());
    };
    let mut shape = Vec::with_capacity(items.len());
    for it in &items {
        match it {
            Lit::Int(n) if *n >= 0 => shape.push(u64::try_from(*n).unwrap_or(u64::MAX)),
            Lit::Int(n) => return Err(format!("invalid shape: negative size {n}")),
            _ => return Err("invalid .npy header: shape has a non-integer entry".into()),
        }
    }
    Ok(Header {
        dtype,
        endian,
        is_bool,
        fortran,
        shape,
    })
}

/// Dims `[x, y, z]` from the shape (see the module doc for the axis order).
fn dims_of(shape: &[u64], fortran: bool) -> Result<[u64; 3], String> {
    let show = || {
        let s: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        format!("({})", s.join(", "))
    };
    let order = if fortran { "Fortran" } else { "C" };
    let three: Vec<u64> = match shape.len() {
        3 => shape.to_vec(),
        4 if !fortran && shape[0] == 1 => shape[1..].to_vec(),
        4 if fortran && shape[3] == 1 => shape[..3].to_vec(),
        4 => {
            return Err(format!(
                "shape {} ({order} order): only a single 3D volume is supported (4D needs a \
                 slowest axis of size 1)",
                show()
            ))
        }
        n => {
            return Err(format!(
                "shape {} has {n} dimensions: expected a 3D array",
                show()
            ))
        }
    };
    if three.contains(&0) {
        return Err(format!(
            "invalid shape {}: each size must be at least 1",
            show()
        ));
    }
    Ok(if fortran {
        [three[0], three[1], three[2]]
    } else {
        [three[2], three[1], three[0]]
    })
}

/// The header and the offset of the data.
fn read_header(path: &Path) -> Result<(Header, u64), String> {
    let mut f = File::open(path).map_err(|e| format!("cannot open: {e}"))?;
    let meta = f.metadata().map_err(|e| format!("cannot stat: {e}"))?;
    if meta.is_dir() {
        return Err("is a directory, not a .npy file".into());
    }
    let len = meta.len();
    let mut pre = [0u8; 12];
    let got = read_up_to(&mut f, &mut pre).map_err(|e| format!("read error: {e}"))?;
    if got == 0 {
        return Err("empty file: expected a NumPy .npy header".into());
    }
    if got < 6 || &pre[..6] != MAGIC {
        if got >= 2 && &pre[..2] == b"PK" {
            return Err("this is a zip archive (.npz?), not a .npy file".into());
        }
        if got < 6 && MAGIC.starts_with(&pre[..got]) {
            return Err(format!("truncated header: {got} bytes"));
        }
        return Err("not a NumPy .npy file (no \\x93NUMPY magic)".into());
    }
    if got < 8 {
        return Err(format!("truncated header: {got} bytes"));
    }
    let (major, minor) = (pre[6], pre[7]);
    let (hlen, prefix) = match major {
        1 if got >= 10 => (u16::from_le_bytes([pre[8], pre[9]]) as usize, 10usize),
        2 | 3 if got >= 12 => (
            u32::from_le_bytes([pre[8], pre[9], pre[10], pre[11]]) as usize,
            12,
        ),
        1..=3 => return Err(format!("truncated header: {got} bytes")),
        _ => {
            return Err(format!(
                "unsupported .npy format version {major}.{minor} (supported: 1.0, 2.0, 3.0)"
            ))
        }
    };
    if hlen > MAX_HEADER_LEN {
        return Err(format!(
            "header length {hlen} is larger than the {MAX_HEADER_LEN}-byte limit"
        ));
    }
    let data_offset = (prefix + hlen) as u64;
    if data_offset > len {
        return Err(format!(
            "truncated header: {hlen} header bytes announced, the file has {len} bytes"
        ));
    }
    let mut raw = vec![0u8; prefix + hlen];
    f.seek(SeekFrom::Start(0))
        .map_err(|e| format!("read error: {e}"))?;
    f.read_exact(&mut raw)
        .map_err(|e| format!("truncated header: {e}"))?;
    let body = &raw[prefix..];
    let text: String = if major >= 3 {
        String::from_utf8(body.to_vec())
            .map_err(|_| "invalid .npy header: not UTF-8 (format 3.0)".to_string())?
    } else {
        body.iter().map(|&b| b as char).collect() // latin-1
    };
    Ok((parse_header_dict(&text)?, data_offset))
}

/// The affine from `NAME.json`, if it exists.
fn sidecar_affine(json: &Path, dims: [u64; 3]) -> Result<Option<DMat4>, String> {
    if !json.is_file() {
        return Ok(None);
    }
    let mut f = File::open(json).map_err(|e| format!("cannot open: {e}"))?;
    let len = f.metadata().map_err(|e| format!("cannot stat: {e}"))?.len();
    if len > MAX_JSON_BYTES {
        return Err(format!(
            "{len} bytes, larger than the {MAX_JSON_BYTES}-byte limit"
        ));
    }
    let mut text = String::new();
    f.read_to_string(&mut text)
        .map_err(|e| format!("cannot read: {e}"))?;
    let v: Value = serde_json::from_str(&text).map_err(|e| format!("invalid JSON: {e}"))?;
    let obj = v.as_object().ok_or("the top level must be an object")?;
    let nums = |v: &Value, n: usize, what: &str| -> Result<Vec<f64>, String> {
        let bad = || format!("\"{what}\" must be an array of {n} finite numbers");
        let a = v.as_array().filter(|a| a.len() == n).ok_or_else(bad)?;
        a.iter()
            .map(|x| x.as_f64().filter(|x| x.is_finite()).ok_or_else(bad))
            .collect()
    };
    if let Some(d) = obj.get("dims") {
        let want: Vec<Value> = dims.iter().map(|&x| Value::from(x)).collect();
        if d.as_array() != Some(&want) {
            return Err(format!(
                "\"dims\" {d} does not match the array's [x, y, z] dims {dims:?}"
            ));
        }
    }
    if let Some(av) = obj.get("affine_voxel_centre_to_world") {
        let bad = || "\"affine_voxel_centre_to_world\" must be 4 rows of 4 numbers".to_string();
        let rows = av.as_array().filter(|r| r.len() == 4).ok_or_else(bad)?;
        let mut r4 = [[0.0; 4]; 4];
        for (dst, row) in r4.iter_mut().zip(rows) {
            let x = nums(row, 4, "affine_voxel_centre_to_world").map_err(|_| bad())?;
            dst.copy_from_slice(&x);
        }
        let m = DMat4::from_cols_array_2d(&r4).transpose();
        check_affine(&m, "affine_voxel_centre_to_world")?;
        return Ok(Some(affine_from_rows([r4[0], r4[1], r4[2]])));
    }
    if let Some(sv) = obj.get("spacing") {
        let s = nums(sv, 3, "spacing")?;
        if !s.iter().all(|&x| x > 0.0) {
            return Err(format!("\"spacing\" must be 3 positive numbers, got {sv}"));
        }
        return Ok(Some(DMat4::from_diagonal(DVec4::new(
            s[0], s[1], s[2], 1.0,
        ))));
    }
    Err("has neither \"affine_voxel_centre_to_world\" nor \"spacing\"".into())
}

/// Read a NumPy `.npy` volume (see the module doc for the axis order).
pub fn read(path: &Path, progress: &dyn Progress) -> Result<Volume, VolumeError> {
    let err = |m: String| VolumeError::new(path, m);
    let (h, offset) = read_header(path).map_err(err)?;
    let dims64 = dims_of(&h.shape, h.fortran).map_err(err)?;
    let (_, nbytes) = checked_sizes(dims64, h.dtype.size()).map_err(err)?;
    let json = path.with_extension("json");
    let affine = sidecar_affine(&json, dims64)
        .map_err(|m| err(format!("JSON sidecar {}: {m}", json.display())))?
        .unwrap_or(DMat4::IDENTITY);
    let data = read_payload(
        path,
        &Payload {
            start: Start::At(offset),
            compression: Compression::None,
            skip_decompressed: 0,
            compressed_len: None,
            nbytes,
            exact: true,
        },
        progress,
    )
    .map_err(err)?;
    let mut voxels = decode(&data, h.dtype, h.endian).map_err(err)?;
    drop(data);
    if h.is_bool {
        if let Voxels::U8(v) = &mut voxels {
            for x in v.iter_mut() {
                *x = u8::from(*x != 0);
            }
        }
    }
    check_finite(&voxels).map_err(err)?;
    Ok(Volume {
        dims: dims64.map(|d| d as usize),
        voxels,
        affine,
        source: path.to_path_buf(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_dicts() {
        let h = parse_header_dict(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (3, 4, 5), }          \n",
        )
        .unwrap();
        assert_eq!(h.dtype, DType::F64);
        assert!(!h.fortran);
        assert_eq!(h.shape, vec![3, 4, 5]);
        let h = parse_header_dict(
            "{\"shape\": (2L, 3L, 4L), \"fortran_order\": True, \"descr\": \"|b1\"}",
        )
        .unwrap();
        assert!(h.is_bool && h.fortran);
        assert_eq!(h.shape, vec![2, 3, 4]);
        for (bad, want) in [
            ("{'descr': '<f8', 'fortran_order': False}", "shape"),
            (
                "{'descr': '<f8', 'fortran_order': 0, 'shape': (1,1,1)}",
                "fortran_order",
            ),
            (
                "{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (1,1,1)}",
                "structured",
            ),
            (
                "{'descr': '<c16', 'fortran_order': False, 'shape': (1,1,1)}",
                "complex",
            ),
            (
                "{'descr': '|u2', 'fortran_order': False, 'shape': (1,1,1)}",
                "'|'",
            ),
            (
                "{'descr': '<u1', 'fortran_order': False, 'shape': (1,-1,1)}",
                "negative",
            ),
            (
                "{'descr': '<u1', 'fortran_order': False, 'shape': (1,1,1), 'x': 1}",
                "'x'",
            ),
            (
                "{'descr': '<u1', 'descr': '<u1', 'fortran_order': False, 'shape': (1,1,1)}",
                "twice",
            ),
            (
                "{'descr': '<u1', 'fortran_order': False, 'shape': (1,1,1)} x",
                "after",
            ),
            (
                "{'descr': '<u1', 'fortran_order': False, 'shape': (1,1,1)",
                "expected",
            ),
            ("((((((((((((((((((((1))))))))))))))))))))", "deep"),
            ("{'descr': '<u1", "unterminated"),
        ] {
            let e = parse_header_dict(bad).unwrap_err();
            assert!(e.contains(want), "{bad}: {e}");
        }
    }

    #[test]
    fn axis_order() {
        assert_eq!(dims_of(&[2, 3, 4], false).unwrap(), [4, 3, 2]);
        assert_eq!(dims_of(&[2, 3, 4], true).unwrap(), [2, 3, 4]);
        assert_eq!(dims_of(&[1, 2, 3, 4], false).unwrap(), [4, 3, 2]);
        assert_eq!(dims_of(&[2, 3, 4, 1], true).unwrap(), [2, 3, 4]);
        assert!(dims_of(&[2, 3, 4, 1], false).is_err());
        assert!(dims_of(&[2, 3], false).is_err());
        assert!(dims_of(&[2, 0, 4], false)
            .unwrap_err()
            .contains("at least 1"));
    }
}
