//! Voxel data as the readers find it: the on-disk element types and byte order, the size limit
//! every reader checks before allocating, the decoding into [`Voxels`] (with the conversions
//! every reader shares) and the check that float data are finite. Shared by all file readers.

use super::{Volume, Voxels};
use glam::DMat4;
use std::path::Path;

/// Largest voxel payload we agree to load (8 GiB).
pub(super) const MAX_DATA_BYTES: u64 = 8 << 30;

/// Byte order of multi-byte elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Endian {
    Little,
    Big,
}

/// On-disk element types we can read (some are converted on load, see [`decode`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum DType {
    U8,
    I8,
    I16,
    U16,
    I32,
    U32,
    I64,
    F32,
    F64,
}

impl DType {
    pub(super) fn size(self) -> usize {
        match self {
            DType::U8 | DType::I8 => 1,
            DType::I16 | DType::U16 => 2,
            DType::I32 | DType::U32 | DType::F32 => 4,
            DType::I64 | DType::F64 => 8,
        }
    }

    pub(super) fn name(self) -> &'static str {
        match self {
            DType::U8 => "uint8",
            DType::I8 => "int8",
            DType::I16 => "int16",
            DType::U16 => "uint16",
            DType::I32 => "int32",
            DType::U32 => "uint32",
            DType::I64 => "int64",
            DType::F32 => "float32",
            DType::F64 => "float64",
        }
    }
}

/// Voxel count and byte size for `dims` of `item`-byte elements, refusing anything over
/// [`MAX_DATA_BYTES`] (before any allocation).
pub(super) fn checked_sizes(dims: [u64; 3], item: usize) -> Result<(usize, usize), String> {
    let [a, b, c] = dims;
    if a == 0 || b == 0 || c == 0 {
        return Err(format!(
            "invalid dimensions {a}x{b}x{c}: each must be at least 1"
        ));
    }
    let count = (a as u128)
        .checked_mul(b as u128)
        .and_then(|ab| ab.checked_mul(c as u128));
    let Some(count) = count else {
        return Err(format!(
            "dimensions {a}x{b}x{c} are too large (the voxel count overflows)"
        ));
    };
    let bytes = count.saturating_mul(item as u128);
    if bytes > MAX_DATA_BYTES as u128 {
        return Err(format!(
            "dimensions {a}x{b}x{c} ({count} voxels) are too large: {bytes} bytes of voxel \
             data, the limit is {MAX_DATA_BYTES} bytes (8 GiB)"
        ));
    }
    match (usize::try_from(count), usize::try_from(bytes)) {
        (Ok(n), Ok(nb)) => {
            super::size_check([a as usize, b as usize, c as usize], item)?;
            Ok((n, nb))
        }
        _ => Err(format!(
            "dimensions {a}x{b}x{c} ({count} voxels) are too large for this platform"
        )),
    }
}

macro_rules! decode_as {
    ($bytes:expr, $endian:expr, $t:ty, $n:literal) => {{
        let it = $bytes.chunks_exact($n).map(|c| {
            let mut a = [0u8; $n];
            a.copy_from_slice(c);
            match $endian {
                Endian::Little => <$t>::from_le_bytes(a),
                Endian::Big => <$t>::from_be_bytes(a),
            }
        });
        it
    }};
}

/// Bytes -> voxels. int8 becomes int16, uint32/int64 become int32 (only if every value fits),
/// float64 becomes float32 (only if every finite value is within float32 range).
pub(super) fn decode(bytes: &[u8], dtype: DType, endian: Endian) -> Result<Voxels, String> {
    Ok(match dtype {
        DType::U8 => Voxels::U8(bytes.to_vec()),
        DType::I8 => Voxels::I16(bytes.iter().map(|&b| b as i8 as i16).collect()),
        DType::I16 => Voxels::I16(decode_as!(bytes, endian, i16, 2).collect()),
        DType::U16 => Voxels::U16(decode_as!(bytes, endian, u16, 2).collect()),
        DType::I32 => Voxels::I32(decode_as!(bytes, endian, i32, 4).collect()),
        DType::F32 => Voxels::F32(decode_as!(bytes, endian, f32, 4).collect()),
        DType::U32 => {
            let v: Option<Vec<i32>> = decode_as!(bytes, endian, u32, 4)
                .map(|x| i32::try_from(x).ok())
                .collect();
            Voxels::I32(v.ok_or("uint32 data has values above the int32 range (unsupported)")?)
        }
        DType::I64 => {
            let v: Option<Vec<i32>> = decode_as!(bytes, endian, i64, 8)
                .map(|x| i32::try_from(x).ok())
                .collect();
            Voxels::I32(v.ok_or("int64 data has values outside the int32 range (unsupported)")?)
        }
        DType::F64 => {
            let v: Option<Vec<f32>> = decode_as!(bytes, endian, f64, 8)
                .map(|x| {
                    if x.is_finite() && x.abs() > f32::MAX as f64 {
                        None
                    } else {
                        Some(x as f32)
                    }
                })
                .collect();
            Voxels::F32(v.ok_or("float64 data has values beyond the float32 range")?)
        }
    })
}

/// The volume of a reader's raw payload: decoded (the bytes are freed as soon as they are),
/// checked for NaN and infinity.
pub(super) fn volume_from_payload(
    path: &Path,
    dims: [usize; 3],
    affine: DMat4,
    data: Vec<u8>,
    dtype: DType,
    endian: Endian,
) -> Result<Volume, String> {
    let voxels = decode(&data, dtype, endian)?;
    drop(data);
    check_finite(&voxels)?;
    Ok(Volume {
        dims,
        voxels,
        affine,
        source: path.to_path_buf(),
    })
}

/// Float data must be finite: NaN or infinite values have no inside/outside meaning.
pub(super) fn check_finite(vox: &Voxels) -> Result<(), String> {
    if let Voxels::F32(v) = vox {
        use rayon::prelude::*;
        // One pass that vectorises (no early exit within a chunk); the counts only on failure.
        let finite = v
            .par_chunks(1 << 16)
            .all(|c| c.iter().fold(true, |ok, x| ok & x.is_finite()));
        if finite {
            return Ok(());
        }
        let nan = v.iter().filter(|x| x.is_nan()).count();
        if nan > 0 {
            return Err(format!(
                "voxel data contains NaN values ({nan} of {} voxels)",
                v.len()
            ));
        }
        let inf = v.iter().filter(|x| x.is_infinite()).count();
        if inf > 0 {
            return Err(format!(
                "voxel data contains infinite values ({inf} of {} voxels)",
                v.len()
            ));
        }
    }
    Ok(())
}
