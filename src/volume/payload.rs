//! Bounded reading of text headers and voxel payloads (NRRD, MetaImage and NumPy; NIfTI shares
//! the buffer size and the messages): header lines are read up to [`MAX_HEADER_BYTES`], sizes
//! are checked against the file before any allocation, and a compressed stream is decompressed
//! only up to the size the header promises, so a gzip bomb costs no more than an honest file of
//! that size. Also the small text helpers of the header parsers.

use super::ProgressReader;
use crate::progress::Progress;
use flate2::bufread::{MultiGzDecoder, ZlibDecoder};
use std::fs::File;
use std::io::{self, BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::Path;

/// Largest text header we read (Slicer segmentations carry a few lines of metadata per
/// segment, so a few hundred KiB is plausible; more is not).
pub(super) const MAX_HEADER_BYTES: u64 = 4 << 20;
/// Most bytes we skip before the voxel data in a decompressed stream, or while skipping lines.
pub(super) const MAX_SKIP_BYTES: u64 = 64 << 20;
/// Initial buffer for decompressed data; it grows with what actually arrives.
pub(super) const INFLATE_INITIAL_CAPACITY: usize = 64 << 20;

/// Open a header file (`format` names it in the message when the path is a directory).
pub(super) fn open_header(path: &Path, format: &str) -> Result<File, String> {
    let file = File::open(path).map_err(|e| format!("cannot open: {e}"))?;
    let meta = file.metadata().map_err(|e| format!("cannot stat: {e}"))?;
    if meta.is_dir() {
        return Err(format!("is a directory, not a {format} file"));
    }
    Ok(file)
}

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

pub(super) fn truncated(nbytes: usize, offset: u64, found: u64) -> String {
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

/// Read into `buf` until it is full or the stream ends; returns how many bytes arrived.
pub(super) fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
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
