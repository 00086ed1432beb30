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
//! Also home of the helpers the MetaImage and NumPy readers share: the bounded header line
//! reader and the bounded voxel payload reader (sizes checked against the file before any
//! allocation; a compressed stream is decompressed only up to the size the header promises, so
//! a gzip bomb costs no more than an honest file of that size).

use super::nifti::{check_affine, checked_sizes, volume_from_payload, DType, Endian};
use super::ProgressReader;
use super::{ColourTable, Volume, VolumeError};
use crate::progress::Progress;
use flate2::bufread::{MultiGzDecoder, ZlibDecoder};
use glam::{DMat4, DVec3, DVec4};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{self, BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// Largest text header we read (Slicer segmentations carry a few lines of metadata per
/// segment, so a few hundred KiB is plausible; more is not).
pub(super) const MAX_HEADER_BYTES: u64 = 4 << 20;
/// Most bytes we skip before the voxel data in a decompressed stream, or while skipping lines.
const MAX_SKIP_BYTES: u64 = 64 << 20;
/// Initial buffer for decompressed data; it grows with what actually arrives.
const INFLATE_INITIAL_CAPACITY: usize = 64 << 20;

// ---------------------------------------------------------------------------------------------
// Shared helpers (NRRD, MetaImage, NumPy).

/// Reads the text lines of a header, never more than [`MAX_HEADER_BYTES`] in all.
pub(super) struct HeaderLines {
    r: BufReader<File>,
    pos: u64,
    line_no: usize,
}

impl HeaderLines {
    pub(super) fn new(file: File) -> Self {
        HeaderLines {
            r: BufReader::new(file),
            pos: 0,
            line_no: 0,
        }
    }

    /// Bytes consumed so far (the offset just after the last line returned).
    pub(super) fn offset(&self) -> u64 {
        self.pos
    }

    /// Number of the last line returned (1-based).
    pub(super) fn line_no(&self) -> usize {
        self.line_no
    }

    /// The first bytes of the file, without consuming them.
    pub(super) fn peek(&mut self) -> Result<&[u8], String> {
        self.r.fill_buf().map_err(|e| format!("read error: {e}"))
    }

    /// The next line without its `\n` or `\r\n`; `None` at the end of the file.
    pub(super) fn next_line(&mut self) -> Result<Option<String>, String> {
        let too_big = || {
            format!(
                "header is larger than {MAX_HEADER_BYTES} bytes (or the file is not in this \
                 format)"
            )
        };
        let left = MAX_HEADER_BYTES.saturating_sub(self.pos);
        if left == 0 {
            return Err(too_big());
        }
        let mut buf = Vec::new();
        let n = (&mut self.r)
            .take(left)
            .read_until(b'\n', &mut buf)
            .map_err(|e| format!("read error: {e}"))?;
        if n == 0 {
            return Ok(None);
        }
        self.pos += n as u64;
        self.line_no += 1;
        if buf.last() == Some(&b'\n') {
            buf.pop();
            if buf.last() == Some(&b'\r') {
                buf.pop();
            }
        } else if self.pos >= MAX_HEADER_BYTES {
            return Err(too_big());
        }
        Ok(Some(String::from_utf8_lossy(&buf).into_owned()))
    }
}

/// How the voxel payload is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Compression {
    None,
    Gzip,
    Zlib,
}

/// Where the voxel payload starts in its file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Start {
    /// At this byte offset.
    At(u64),
    /// The payload is the last bytes of the file (uncompressed only).
    FromEnd,
}

/// Where and how the voxel bytes are stored.
#[derive(Debug, Clone, Copy)]
pub(super) struct Payload {
    pub(super) start: Start,
    pub(super) compression: Compression,
    /// Bytes of the decompressed stream to discard before the voxel data.
    pub(super) skip_decompressed: u64,
    /// Length of the compressed stream, when the header says.
    pub(super) compressed_len: Option<u64>,
    /// Voxel bytes expected (already checked against the size limit).
    pub(super) nbytes: usize,
    /// Uncompressed only: the file must end where the voxel data end.
    pub(super) exact: bool,
}

fn truncated(nbytes: usize, offset: u64, found: u64) -> String {
    format!("truncated: expected {nbytes} bytes of voxel data after offset {offset}, found {found}")
}

/// Read the voxel bytes `p` describes from `path`. Uncompressed sizes are checked against the
/// file length before allocating; a compressed stream is decompressed only up to `p.nbytes`.
pub(super) fn read_payload(
    path: &Path,
    p: &Payload,
    progress: &dyn Progress,
) -> Result<Vec<u8>, String> {
    let file = File::open(path).map_err(|e| format!("cannot open: {e}"))?;
    let meta = file.metadata().map_err(|e| format!("cannot stat: {e}"))?;
    if meta.is_dir() {
        return Err("is a directory, not a data file".into());
    }
    let len = meta.len();
    let start = match p.start {
        Start::At(o) => o,
        Start::FromEnd => {
            if p.compression != Compression::None {
                return Err("data at the end of the file is only possible uncompressed".into());
            }
            match len.checked_sub(p.nbytes as u64) {
                Some(o) => o,
                None => {
                    return Err(format!(
                        "truncated: expected the last {} bytes of the file to be voxel data, \
                         the file has {len} bytes",
                        p.nbytes
                    ))
                }
            }
        }
    };
    if start > len {
        return Err(
            truncated(p.nbytes, start, 0) + " (the data would start after the end of the file)"
        );
    }
    let avail = len - start;
    let mut r = BufReader::new(ProgressReader::new(file, path, len, progress));
    r.seek(SeekFrom::Start(start))
        .map_err(|e| format!("read error: {e}"))?;

    if p.compression == Compression::None {
        if avail < p.nbytes as u64 {
            return Err(truncated(p.nbytes, start, avail));
        }
        if p.exact && avail > p.nbytes as u64 {
            return Err(format!(
                "{} unexpected bytes after the {} bytes of voxel data (the header's sizes do \
                 not match the file)",
                avail - p.nbytes as u64,
                p.nbytes
            ));
        }
        let mut data = vec![0u8; p.nbytes];
        return match r.read_exact(&mut data) {
            Ok(()) => Ok(data),
            Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => {
                Err(truncated(p.nbytes, start, avail) + " (the file shrank while reading)")
            }
            Err(e) => Err(format!("read error: {e}")),
        };
    }

    let what = if p.compression == Compression::Gzip {
        "gzip"
    } else {
        "zlib"
    };
    let input_len = match p.compressed_len {
        Some(c) if c > avail => {
            return Err(format!(
                "truncated: the header promises {c} bytes of compressed data after offset \
                 {start}, the file has {avail}"
            ))
        }
        Some(c) => c,
        None => avail,
    };
    let input = r.take(input_len);
    let mut dec: Box<dyn Read> = match p.compression {
        Compression::Gzip => Box::new(MultiGzDecoder::new(input)),
        _ => Box::new(ZlibDecoder::new(input)),
    };
    let fail = |e: io::Error| format!("{what} decompression failed: {e}");
    let ends_early = |found: u64| {
        format!(
            "truncated: expected {} bytes of voxel data after decompression, found {found} \
             ({what} stream ends early)",
            p.nbytes
        )
    };
    if p.skip_decompressed > 0 {
        match io::copy(&mut (&mut dec).take(p.skip_decompressed), &mut io::sink()) {
            Ok(n) if n == p.skip_decompressed => {}
            Ok(_) => return Err(ends_early(0)),
            Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => return Err(ends_early(0)),
            Err(e) => return Err(fail(e)),
        }
    }
    let mut data = Vec::with_capacity(p.nbytes.min(INFLATE_INITIAL_CAPACITY));
    // Bounded: never more than the header promised, whatever the stream holds.
    match (&mut dec).take(p.nbytes as u64).read_to_end(&mut data) {
        Ok(_) => {}
        Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => {
            return Err(ends_early(data.len() as u64))
        }
        Err(e) => return Err(fail(e)),
    }
    if data.len() < p.nbytes {
        return Err(ends_early(data.len() as u64));
    }
    Ok(data)
}

/// Anatomical frame of a header's world coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Frame {
    Ras,
    Lps,
    Las,
    /// No anatomical meaning: taken as is.
    AsIs,
}

impl Frame {
    /// The matrix taking this frame's world coordinates to RAS.
    pub(super) fn to_ras(self) -> DMat4 {
        match self {
            Frame::Ras | Frame::AsIs => DMat4::IDENTITY,
            Frame::Lps => DMat4::from_diagonal(DVec4::new(-1.0, -1.0, 1.0, 1.0)),
            Frame::Las => DMat4::from_diagonal(DVec4::new(-1.0, 1.0, 1.0, 1.0)),
        }
    }
}

/// Affine with the given index-axis columns and origin, converted from `frame` to RAS.
pub(super) fn affine_in_ras(cols: [DVec3; 3], origin: DVec3, frame: Frame) -> DMat4 {
    let m = DMat4::from_cols(
        cols[0].extend(0.0),
        cols[1].extend(0.0),
        cols[2].extend(0.0),
        origin.extend(1.0),
    );
    frame.to_ras() * m
}

/// A single file name for detached data, or an error for the multi-file forms.
pub(super) fn single_data_file(value: &str, field: &str) -> Result<(), String> {
    let v = value.trim();
    if v.is_empty() {
        return Err(format!("\"{field}\" is empty"));
    }
    let words: Vec<&str> = v.split_whitespace().collect();
    if words[0].eq_ignore_ascii_case("LIST") {
        return Err(format!(
            "\"{field}: {v}\": data split over a list of files is not supported (use one data \
             file)"
        ));
    }
    if words.len() >= 3 && words[0].contains('%') {
        return Err(format!(
            "\"{field}: {v}\": data split over numbered files is not supported (use one data \
             file)"
        ));
    }
    Ok(())
}

/// One number, finite or not (the caller decides).
pub(super) fn parse_f64(s: &str, what: &str) -> Result<f64, String> {
    s.trim()
        .parse::<f64>()
        .map_err(|_| format!("{what}: \"{}\" is not a number", short(s)))
}

/// `s` cut to a length fit for an error message, on one line.
pub(super) fn short(s: &str) -> String {
    let s: String = s
        .chars()
        .map(|c| if c.is_control() { '?' } else { c })
        .collect();
    if s.chars().count() > 80 {
        s.chars().take(77).collect::<String>() + "..."
    } else {
        s
    }
}

// ---------------------------------------------------------------------------------------------
// NRRD.

/// Field names as Teem spells them (canonical form first), normalised: lower case, no spaces.
const FIELDS: &[(&str, &str)] = &[
    ("dimension", "dimension"),
    ("type", "type"),
    ("sizes", "sizes"),
    ("endian", "endian"),
    ("encoding", "encoding"),
    ("space", "space"),
    ("spacedimension", "space dimension"),
    ("spacedirections", "space directions"),
    ("spaceorigin", "space origin"),
    ("spacings", "spacings"),
    ("kinds", "kinds"),
    ("datafile", "data file"),
    ("lineskip", "line skip"),
    ("byteskip", "byte skip"),
    // Accepted, not needed here.
    ("content", "content"),
    ("number", "number"),
    ("blocksize", "block size"),
    ("min", "min"),
    ("max", "max"),
    ("oldmin", "old min"),
    ("oldmax", "old max"),
    ("units", "units"),
    ("labels", "labels"),
    ("axismins", "axis mins"),
    ("axismaxs", "axis maxs"),
    ("thicknesses", "thicknesses"),
    ("centers", "centerings"),
    ("centerings", "centerings"),
    ("spaceunits", "space units"),
    ("measurementframe", "measurement frame"),
    ("sampleunits", "sample units"),
];

/// A parsed header: fields by canonical name, and where attached data would start.
#[derive(Debug)]
struct Header {
    fields: HashMap<&'static str, String>,
    /// `key:=value` pairs (Slicer's segment metadata), in order.
    key_values: Vec<(String, String)>,
    /// Offset just after the blank line that ends the header; `None` when the header runs to
    /// the end of the file (a detached header).
    data_offset: Option<u64>,
}

impl Header {
    fn get(&self, k: &str) -> Option<&str> {
        self.fields.get(k).map(|s| s.as_str())
    }
    fn req(&self, k: &str) -> Result<&str, String> {
        self.get(k)
            .ok_or_else(|| format!("missing the required field \"{k}\""))
    }
}

fn read_header(file: File) -> Result<Header, String> {
    let mut lines = HeaderLines::new(file);
    let head = lines.peek()?;
    if head.is_empty() {
        return Err("empty file: expected a NRRD header (\"NRRD0004\")".into());
    }
    if !head.starts_with(b"NRRD") {
        let n = head.len().min(8);
        return Err(format!(
            "not a NRRD file: it starts with {:?} (expected \"NRRD000x\")",
            String::from_utf8_lossy(&head[..n])
        ));
    }
    let magic = lines.next_line()?.unwrap_or_default();
    let version_ok = magic.len() == 8
        && magic.starts_with("NRRD000")
        && matches!(magic.as_bytes()[7], b'1'..=b'5');
    if !version_ok {
        return Err(format!(
            "unsupported NRRD magic \"{}\" (expected NRRD0001 to NRRD0005)",
            short(&magic)
        ));
    }
    let mut fields: HashMap<&'static str, String> = HashMap::new();
    let mut key_values = Vec::new();
    let data_offset = loop {
        let Some(line) = lines.next_line()? else {
            break None;
        };
        let n = lines.line_no();
        if line.is_empty() {
            break Some(lines.offset());
        }
        if line.starts_with('#') {
            continue;
        }
        let colon = line.find(':');
        let kv = line.find(":=");
        if let (Some(k), true) = (kv, kv == colon) {
            // key:=value pair (Slicer's segment metadata): kept for the label colours.
            key_values.push((
                line[..k].trim().to_string(),
                line[k + 2..].trim().to_string(),
            ));
            continue;
        }
        let Some(c) = colon else {
            return Err(format!(
                "header line {n} is not \"field: value\": \"{}\"",
                short(&line)
            ));
        };
        let (name, value) = (&line[..c], line[c + 1..].trim());
        let norm: String = name
            .chars()
            .filter(|ch| *ch != ' ')
            .collect::<String>()
            .to_ascii_lowercase();
        let Some(&(_, canon)) = FIELDS.iter().find(|(k, _)| *k == norm) else {
            return Err(format!(
                "header line {n}: unknown NRRD field \"{}\"",
                short(name)
            ));
        };
        if fields.insert(canon, value.to_string()).is_some() {
            return Err(format!("header line {n}: field \"{canon}\" appears twice"));
        }
    };
    Ok(Header {
        fields,
        key_values,
        data_offset,
    })
}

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

fn parse_type(v: &str) -> Result<DType, String> {
    let t = v
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .to_ascii_lowercase();
    Ok(match t.as_str() {
        "signed char" | "int8" | "int8_t" => DType::I8,
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => DType::U8,
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => {
            DType::I16
        }
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => DType::U16,
        "int" | "signed int" | "int32" | "int32_t" => DType::I32,
        "uint" | "unsigned int" | "uint32" | "uint32_t" => DType::U32,
        "longlong"
        | "long long"
        | "long long int"
        | "signed long long"
        | "signed long long int"
        | "int64"
        | "int64_t" => DType::I64,
        "float" => DType::F32,
        "double" => DType::F64,
        "ulonglong" | "unsigned long long" | "unsigned long long int" | "uint64" | "uint64_t" => {
            return Err(format!(
                "unsupported type \"{t}\" (uint64); supported: (u)int8/16/32, int64, float, \
                 double"
            ))
        }
        _ => {
            return Err(format!(
                "unsupported type \"{}\"; supported: (u)int8/16/32, int64, float, double",
                short(v)
            ))
        }
    })
}

fn parse_int(v: &str, what: &str) -> Result<i64, String> {
    v.trim()
        .parse::<i64>()
        .map_err(|_| format!("{what}: \"{}\" is not an integer", short(v)))
}

/// `( a, b, c )` vectors and `none`, one per axis.
fn parse_vectors(v: &str, what: &str) -> Result<Vec<Option<DVec3>>, String> {
    let bad = || format!("\"{what}: {}\" is not a list of (x,y,z) vectors", short(v));
    let mut out = Vec::new();
    let mut rest = v.trim();
    while !rest.is_empty() {
        if let Some(r) = rest.strip_prefix("none") {
            out.push(None);
            rest = r.trim_start();
        } else if let Some(r) = rest.strip_prefix('(') {
            let close = r.find(')').ok_or_else(bad)?;
            let comps: Vec<&str> = r[..close].split(',').collect();
            if comps.len() != 3 {
                return Err(format!(
                    "\"{what}\": vector ({}) has {} components, expected 3 (a 3D space)",
                    short(&r[..close]),
                    comps.len()
                ));
            }
            let mut x = [0.0; 3];
            for (o, c) in x.iter_mut().zip(&comps) {
                *o = parse_f64(c, what)?;
            }
            if !x.iter().all(|c| c.is_finite()) {
                return Err(format!(
                    "\"{what}\": vector ({}) is not finite",
                    short(&r[..close])
                ));
            }
            out.push(Some(DVec3::from_array(x)));
            rest = r[close + 1..].trim_start();
        } else {
            return Err(bad());
        }
        if out.len() > 16 {
            return Err(bad());
        }
    }
    Ok(out)
}

fn space_frame(h: &Header) -> Result<Option<Frame>, String> {
    let frame = match h.get("space") {
        None => None,
        Some(s) => Some(match s.to_ascii_lowercase().as_str() {
            "right-anterior-superior" | "ras" => Frame::Ras,
            "left-posterior-superior" | "lps" => Frame::Lps,
            "left-anterior-superior" | "las" => Frame::Las,
            "scanner-xyz" | "3d-right-handed" | "3d-left-handed" => Frame::AsIs,
            "right-anterior-superior-time"
            | "rast"
            | "left-posterior-superior-time"
            | "lpst"
            | "left-anterior-superior-time"
            | "last"
            | "scanner-xyz-time"
            | "3d-right-handed-time"
            | "3d-left-handed-time" => {
                return Err(format!(
                    "space \"{s}\" has a time axis: only 3D spaces are supported"
                ))
            }
            _ => return Err(format!("unknown space \"{}\"", short(s))),
        }),
    };
    if let Some(d) = h.get("space dimension") {
        let n = parse_int(d, "space dimension")?;
        if n != 3 {
            return Err(format!("space dimension {n}: only a 3D space is supported"));
        }
        return Ok(Some(frame.unwrap_or(Frame::AsIs)));
    }
    Ok(frame)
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

/// Read a NRRD volume from a `.nrrd` or `.nhdr` file.
pub fn read(path: &Path, progress: &dyn Progress) -> Result<Volume, VolumeError> {
    let herr = |m: String| VolumeError::new(path, m);
    let file = File::open(path).map_err(|e| herr(format!("cannot open: {e}")))?;
    let meta = file
        .metadata()
        .map_err(|e| herr(format!("cannot stat: {e}")))?;
    if meta.is_dir() {
        return Err(herr("is a directory, not a NRRD file".into()));
    }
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
