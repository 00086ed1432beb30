//! The NRRD header: its fields as Teem spells them, read (bounded) into a [`Header`], and the
//! parsers of its values (types, integers, vectors, the space's anatomical frame).

use crate::volume::decode::DType;
use crate::volume::geometry::Frame;
use crate::volume::payload::{parse_f64, short, HeaderLines};
use glam::DVec3;
use std::collections::HashMap;
use std::fs::File;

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
pub(super) struct Header {
    fields: HashMap<&'static str, String>,
    /// `key:=value` pairs (Slicer's segment metadata), in order.
    pub(super) key_values: Vec<(String, String)>,
    /// Offset just after the blank line that ends the header; `None` when the header runs to
    /// the end of the file (a detached header).
    pub(super) data_offset: Option<u64>,
}

impl Header {
    /// The value of field `k` (normalised name), if given.
    pub(super) fn get(&self, k: &str) -> Option<&str> {
        self.fields.get(k).map(|s| s.as_str())
    }
    /// The value of a required field.
    pub(super) fn req(&self, k: &str) -> Result<&str, String> {
        self.get(k)
            .ok_or_else(|| format!("missing the required field \"{k}\""))
    }
}

pub(super) fn read_header(file: File) -> Result<Header, String> {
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

pub(super) fn parse_type(v: &str) -> Result<DType, String> {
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

pub(super) fn parse_int(v: &str, what: &str) -> Result<i64, String> {
    v.trim()
        .parse::<i64>()
        .map_err(|_| format!("{what}: \"{}\" is not an integer", short(v)))
}

/// `( a, b, c )` vectors and `none`, one per axis.
pub(super) fn parse_vectors(v: &str, what: &str) -> Result<Vec<Option<DVec3>>, String> {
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

pub(super) fn space_frame(h: &Header) -> Result<Option<Frame>, String> {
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
