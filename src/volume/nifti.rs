//! NIfTI-1 single-file reader (`.nii`, and gzip-compressed `.nii.gz`).
//!
//! Written defensively: every size is checked before anything is allocated, the decompressed
//! stream is read through a bounded reader (so a gzip bomb costs at most the size the header
//! claims), and every problem becomes a one-line [`VolumeError`] naming the file.

use super::decode::{check_finite, checked_sizes, decode, DType, Endian};
use super::geometry::{affine_from_rows, check_affine};
use super::payload::{read_up_to, truncated, INFLATE_INITIAL_CAPACITY};
use super::ProgressReader;
use super::{Volume, VolumeError, Voxels};
use crate::progress::Progress;
use flate2::read::MultiGzDecoder;
use glam::{DMat3, DMat4, DVec3, DVec4};
use std::fs::File;
use std::io::{self, BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::Path;

/// Length of a NIfTI-1 header.
const HEADER_LEN: usize = 348;
/// Largest `vox_offset` we follow (64 MiB: bigger extensions are not plausible, and skipping
/// them in a gzip stream costs decompression time).
const MAX_VOX_OFFSET: u64 = 64 << 20;
impl DType {
    fn from_nifti_code(code: i16) -> Result<DType, String> {
        Ok(match code {
            2 => DType::U8,
            4 => DType::I16,
            8 => DType::I32,
            16 => DType::F32,
            64 => DType::F64,
            256 => DType::I8,
            512 => DType::U16,
            768 => DType::U32,
            1024 => DType::I64,
            _ => {
                return Err(format!(
                    "unsupported NIfTI datatype {code} ({}); supported: uint8 (2), int16 (4), \
                     int32 (8), float32 (16), uint16 (512), and int8 (256), float64 (64), \
                     uint32 (768), int64 (1024) by conversion",
                    nifti_type_name(code)
                ))
            }
        })
    }
}

fn nifti_type_name(code: i16) -> &'static str {
    match code {
        0 => "DT_UNKNOWN",
        1 => "binary",
        2 => "uint8",
        4 => "int16",
        8 => "int32",
        16 => "float32",
        32 => "complex64",
        64 => "float64",
        128 => "rgb24",
        256 => "int8",
        512 => "uint16",
        768 => "uint32",
        1024 => "int64",
        1280 => "uint64",
        1536 => "float128",
        1792 => "complex128",
        2048 => "complex256",
        2304 => "rgba32",
        _ => "not a NIfTI-1 datatype code",
    }
}

/// Affine from NIfTI-1 qform parameters (method 2 of the standard): rotation from the unit
/// quaternion (a, b, c, d) with a = sqrt(1 - b² - c² - d²), then scaling by the voxel sizes with
/// the k axis flipped when `qfac` < 0, then the offset.
pub(super) fn qform_affine(
    quat: [f64; 3],
    offset: [f64; 3],
    pixdim: [f64; 3],
    qfac: f64,
) -> Result<DMat4, String> {
    let [mut b, mut c, mut d] = quat;
    if !(b.is_finite() && c.is_finite() && d.is_finite()) {
        return Err(format!(
            "qform quaternion ({b}, {c}, {d}) contains non-finite values"
        ));
    }
    if !offset.iter().all(|x| x.is_finite()) {
        return Err(format!(
            "qform offset ({}, {}, {}) contains non-finite values",
            offset[0], offset[1], offset[2]
        ));
    }
    let s = b * b + c * c + d * d;
    let a = if 1.0 - s < -1e-6 {
        return Err(format!(
            "qform quaternion ({b}, {c}, {d}) is not a unit quaternion (b²+c²+d² = {s} > 1)"
        ));
    } else if 1.0 - s < 1e-7 {
        // 180° rotation: a = 0, renormalise (b, c, d) as nifti1_io does.
        let n = s.sqrt();
        b /= n;
        c /= n;
        d /= n;
        0.0
    } else {
        (1.0 - s).sqrt()
    };
    let r = DMat3::from_cols(
        DVec3::new(
            a * a + b * b - c * c - d * d,
            2.0 * (b * c + a * d),
            2.0 * (b * d - a * c),
        ),
        DVec3::new(
            2.0 * (b * c - a * d),
            a * a + c * c - b * b - d * d,
            2.0 * (c * d + a * b),
        ),
        DVec3::new(
            2.0 * (b * d + a * c),
            2.0 * (c * d - a * b),
            a * a + d * d - c * c - b * b,
        ),
    );
    let qfac = if qfac < 0.0 { -1.0 } else { 1.0 };
    let scale = DMat3::from_diagonal(DVec3::new(pixdim[0], pixdim[1], qfac * pixdim[2]));
    let lin = r * scale;
    Ok(DMat4::from_cols(
        lin.x_axis.extend(0.0),
        lin.y_axis.extend(0.0),
        lin.z_axis.extend(0.0),
        DVec4::new(offset[0], offset[1], offset[2], 1.0),
    ))
}

/// The fields of a NIfTI-1 header this reader uses.
#[derive(Debug, Clone)]
struct Header {
    endian: Endian,
    dim: [i16; 8],
    datatype: i16,
    pixdim: [f32; 8],
    vox_offset: f32,
    scl_slope: f32,
    scl_inter: f32,
    qform_code: i16,
    sform_code: i16,
    quatern: [f32; 3],
    qoffset: [f32; 3],
    srow: [[f32; 4]; 3],
}

fn parse_header(h: &[u8; HEADER_LEN]) -> Result<Header, String> {
    let le = i32::from_le_bytes([h[0], h[1], h[2], h[3]]);
    let be = i32::from_be_bytes([h[0], h[1], h[2], h[3]]);
    let endian = if le == 348 {
        Endian::Little
    } else if be == 348 {
        Endian::Big
    } else if le == 540 || be == 540 {
        return Err("NIfTI-2 files are not supported (sizeof_hdr = 540); only NIfTI-1".into());
    } else {
        return Err(format!(
            "not a NIfTI-1 file: sizeof_hdr is {le} (expected 348 in either byte order)"
        ));
    };
    let magic = &h[344..348];
    if &magic[..3] == b"ni1" {
        return Err(
            "header-only NIfTI-1 (magic 'ni1', a .hdr/.img pair) is not supported; use a \
             single-file .nii or .nii.gz"
                .into(),
        );
    }
    if &magic[..3] != b"n+1" {
        return Err(format!(
            "not a NIfTI-1 file: magic is {:?} (expected \"n+1\")",
            String::from_utf8_lossy(magic).trim_end_matches('\0')
        ));
    }
    let i16_at = |o: usize| match endian {
        Endian::Little => i16::from_le_bytes([h[o], h[o + 1]]),
        Endian::Big => i16::from_be_bytes([h[o], h[o + 1]]),
    };
    let f32_at = |o: usize| {
        let a = [h[o], h[o + 1], h[o + 2], h[o + 3]];
        match endian {
            Endian::Little => f32::from_le_bytes(a),
            Endian::Big => f32::from_be_bytes(a),
        }
    };
    let mut dim = [0i16; 8];
    for (i, d) in dim.iter_mut().enumerate() {
        *d = i16_at(40 + 2 * i);
    }
    let mut pixdim = [0f32; 8];
    for (i, p) in pixdim.iter_mut().enumerate() {
        *p = f32_at(76 + 4 * i);
    }
    let mut srow = [[0f32; 4]; 3];
    for (r, row) in srow.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = f32_at(280 + 16 * r + 4 * c);
        }
    }
    Ok(Header {
        endian,
        dim,
        datatype: i16_at(70),
        pixdim,
        vox_offset: f32_at(108),
        scl_slope: f32_at(112),
        scl_inter: f32_at(116),
        qform_code: i16_at(252),
        sform_code: i16_at(254),
        quatern: [f32_at(256), f32_at(260), f32_at(264)],
        qoffset: [f32_at(268), f32_at(272), f32_at(276)],
        srow,
    })
}

/// Everything decided from the header, before reading any voxel data.
#[derive(Debug)]
struct Plan {
    dims: [usize; 3],
    dtype: DType,
    endian: Endian,
    nbytes: usize,
    offset: u64,
    affine: DMat4,
    /// `Some((slope, inter))` when values must be scaled (to float32).
    scaling: Option<(f64, f64)>,
}

fn plan(h: &Header) -> Result<Plan, String> {
    let nd = h.dim[0];
    if !(3..=7).contains(&nd) {
        return Err(format!("dim[0] = {nd}: expected a 3D volume (dim[0] = 3)"));
    }
    let extra = &h.dim[4..=nd as usize];
    if extra.iter().any(|&d| d != 1) {
        return Err(format!(
            "{nd}D data with dim[4..] = {extra:?}: only a single 3D volume is supported"
        ));
    }
    let (a, b, c) = (h.dim[1], h.dim[2], h.dim[3]);
    if a <= 0 || b <= 0 || c <= 0 {
        return Err(format!(
            "invalid dimensions {a}x{b}x{c}: each must be at least 1"
        ));
    }
    let dtype = DType::from_nifti_code(h.datatype)?;
    let (_, nbytes) = checked_sizes([a as u64, b as u64, c as u64], dtype.size())?;

    let vo = h.vox_offset;
    let offset = if vo == 0.0 {
        // Some writers leave vox_offset at 0 in single files; the data then follows the
        // 4-byte extension flag (nibabel applies the same fix).
        352
    } else if !vo.is_finite() || vo < HEADER_LEN as f32 || vo.fract() != 0.0 {
        return Err(format!(
            "invalid vox_offset {vo}: must be a whole number of bytes, at least 348"
        ));
    } else if vo as u64 > MAX_VOX_OFFSET {
        return Err(format!("vox_offset {vo} is implausibly large"));
    } else {
        vo as u64
    };

    let pix = |what: &str| -> Result<[f64; 3], String> {
        let p = [h.pixdim[1], h.pixdim[2], h.pixdim[3]];
        if p.iter().all(|x| x.is_finite() && *x > 0.0) {
            Ok(p.map(|x| x as f64))
        } else {
            Err(format!(
                "invalid voxel size pixdim[1..3] = ({}, {}, {}) (needed for the {what}): each \
                 must be finite and > 0",
                p[0], p[1], p[2]
            ))
        }
    };
    let affine = if h.sform_code > 0 {
        let rows = h.srow.map(|r| r.map(|x| x as f64));
        let m = affine_from_rows(rows);
        check_affine(&m, &format!("sform (sform_code {})", h.sform_code))?;
        m
    } else if h.qform_code > 0 {
        let m = qform_affine(
            h.quatern.map(|x| x as f64),
            h.qoffset.map(|x| x as f64),
            pix("qform")?,
            h.pixdim[0] as f64,
        )?;
        check_affine(&m, &format!("qform (qform_code {})", h.qform_code))?;
        m
    } else {
        let p = pix("scaling-only affine (no sform or qform)")?;
        DMat4::from_diagonal(DVec4::new(p[0], p[1], p[2], 1.0))
    };

    let (slope, inter) = (h.scl_slope as f64, h.scl_inter as f64);
    let scaling = if slope.is_nan() || slope == 0.0 || (slope == 1.0 && inter == 0.0) {
        None
    } else if !slope.is_finite() || !inter.is_finite() {
        return Err(format!(
            "invalid value scaling scl_slope = {slope}, scl_inter = {inter}"
        ));
    } else {
        Some((slope, inter))
    };

    Ok(Plan {
        dims: [a as usize, b as usize, c as usize],
        dtype,
        endian: h.endian,
        nbytes,
        offset,
        affine,
        scaling,
    })
}

fn scale_voxels(vox: &Voxels, slope: f64, inter: f64) -> Result<Voxels, String> {
    let n = vox.len();
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let v = vox.get(i) * slope + inter;
        if v.is_finite() && v.abs() > f32::MAX as f64 {
            return Err(format!(
                "scaled values (scl_slope {slope}, scl_inter {inter}) exceed the float32 range"
            ));
        }
        out.push(v as f32);
    }
    Ok(Voxels::F32(out))
}

fn io_msg(e: &io::Error, gz: bool) -> String {
    if gz {
        format!("gzip decompression failed: {e}")
    } else {
        format!("read error: {e}")
    }
}

/// Read a NIfTI-1 volume from a `.nii` or `.nii.gz` file (compression is detected from the
/// content, not the name).
pub fn read(path: &Path, progress: &dyn Progress) -> Result<Volume, VolumeError> {
    let (dims, voxels, affine) =
        read_inner(path, progress).map_err(|m| VolumeError::new(path, m))?;
    Ok(Volume {
        dims,
        voxels,
        affine,
        source: path.to_path_buf(),
    })
}

type Parts = ([usize; 3], Voxels, DMat4);

fn read_inner(path: &Path, progress: &dyn Progress) -> Result<Parts, String> {
    let file = File::open(path).map_err(|e| format!("cannot open: {e}"))?;
    let meta = file.metadata().map_err(|e| format!("cannot stat: {e}"))?;
    if meta.is_dir() {
        return Err("is a directory, not a NIfTI file".into());
    }
    let mut br = BufReader::new(ProgressReader::new(file, path, meta.len(), progress));
    let head = br.fill_buf().map_err(|e| io_msg(&e, false))?;
    let gz = head.len() >= 2 && head[0] == 0x1f && head[1] == 0x8b;
    if gz {
        read_stream(MultiGzDecoder::new(br), None)
    } else {
        read_stream(br, Some(meta.len()))
    }
}

/// `file_len` is `Some` for an uncompressed, seekable file (sizes are checked against it
/// before allocating), `None` for a decompressed stream.
fn read_stream<R: Read + MaybeSeek>(mut r: R, file_len: Option<u64>) -> Result<Parts, String> {
    let gz = file_len.is_none();
    let mut hdr = [0u8; HEADER_LEN];
    let got = read_up_to(&mut r, &mut hdr).map_err(|e| io_msg(&e, gz))?;
    if got < HEADER_LEN {
        let what = if gz { " (after decompression)" } else { "" };
        return Err(if got == 0 {
            format!("empty file{what}: expected a 348-byte NIfTI-1 header")
        } else {
            format!("truncated header: expected 348 bytes, found {got}{what}")
        });
    }
    let h = parse_header(&hdr)?;
    let p = plan(&h)?;
    let skip = p.offset - HEADER_LEN as u64;

    let mut data = if let Some(len) = file_len {
        let found = len.saturating_sub(p.offset);
        if found < p.nbytes as u64 {
            return Err(truncated(p.nbytes, p.offset, found));
        }
        r.seek_to(p.offset).map_err(|e| io_msg(&e, gz))?;
        Vec::with_capacity(p.nbytes)
    } else {
        let skipped = io::copy(&mut (&mut r).take(skip), &mut io::sink());
        match skipped {
            Ok(n) if n == skip => {}
            Ok(_) => return Err(truncated(p.nbytes, p.offset, 0)),
            Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => {
                return Err(truncated(p.nbytes, p.offset, 0) + " (gzip stream ends early)")
            }
            Err(e) => return Err(io_msg(&e, gz)),
        }
        Vec::with_capacity(p.nbytes.min(INFLATE_INITIAL_CAPACITY))
    };
    // Bounded: never more than the header promised, whatever the stream holds.
    match (&mut r).take(p.nbytes as u64).read_to_end(&mut data) {
        Ok(_) => {}
        Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => {
            return Err(truncated(p.nbytes, p.offset, data.len() as u64)
                + if gz { " (gzip stream ends early)" } else { "" })
        }
        Err(e) => return Err(io_msg(&e, gz)),
    }
    if data.len() < p.nbytes {
        return Err(truncated(p.nbytes, p.offset, data.len() as u64));
    }
    let mut voxels = decode(&data, p.dtype, p.endian)?;
    drop(data);
    if let Some((slope, inter)) = p.scaling {
        voxels = scale_voxels(&voxels, slope, inter)?;
    }
    check_finite(&voxels)?;
    Ok((p.dims, voxels, p.affine))
}

/// Seeking where the stream allows it (plain files), a no-op contract otherwise.
trait MaybeSeek {
    fn seek_to(&mut self, pos: u64) -> io::Result<()>;
}

impl<R: Read + Seek> MaybeSeek for BufReader<R> {
    fn seek_to(&mut self, pos: u64) -> io::Result<()> {
        self.seek(SeekFrom::Start(pos)).map(|_| ())
    }
}

impl<R: Read> MaybeSeek for MultiGzDecoder<R> {
    fn seek_to(&mut self, _pos: u64) -> io::Result<()> {
        Err(io::Error::new(
            io::ErrorKind::Unsupported,
            "cannot seek in a gzip stream",
        ))
    }
}

#[cfg(test)]
pub(super) mod tests;
