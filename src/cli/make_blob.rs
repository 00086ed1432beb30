//! `tricast make-blob N -o FILE.npy` (hidden): an N³ mask of a blobby analytic shape (four
//! metaballs and a ripple), for the preprocessing benchmarks of BENCHMARKS.md without
//! committing big files. NumPy uint8, Fortran order (`arr[x, y, z]`); or, for an output named
//! `*.zarr`, a Zarr v3 array (z, y, x) of 64³ shards holding gzip-compressed 32³ chunks,
//! generated and written shard by shard (never the whole array in memory).

use anyhow::{bail, Result};
use rayon::prelude::*;
use std::path::PathBuf;
use std::process::ExitCode;
use tricast::render::write_atomic;

#[derive(Debug, Clone, clap::Args)]
pub struct MakeBlobArgs {
    /// Voxels per edge (8 ..= 2048).
    pub size: usize,
    /// Output `.npy` file (replaced if it exists), or a new `.zarr` directory.
    #[arg(short, long)]
    pub output: PathBuf,
}

/// Inside test of the blob at unit-cube coordinates `p` ∈ [0, 1]³.
pub fn blob_inside(p: [f64; 3]) -> bool {
    const BALLS: [([f64; 3], f64); 4] = [
        ([0.42, 0.45, 0.40], 0.050),
        ([0.62, 0.55, 0.55], 0.030),
        ([0.35, 0.66, 0.62], 0.020),
        ([0.58, 0.30, 0.66], 0.015),
    ];
    let mut s = 0.0;
    for (c, w) in BALLS {
        let d2 = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
        s += (-d2 / w).exp();
    }
    let ripple = 0.04 * (23.0 * p[0]).sin() * (19.0 * p[1]).sin() * (17.0 * p[2]).sin();
    s + ripple > 0.5
}

pub fn run(a: MakeBlobArgs) -> Result<ExitCode> {
    let n = a.size;
    if !(8..=2048).contains(&n) {
        bail!("size {n} must be between 8 and 2048");
    }
    let name = a.output.to_string_lossy();
    if name.ends_with(".zarr") {
        return write_zarr(n, &a.output);
    }
    if !name.ends_with(".npy") {
        bail!(
            "{}: make-blob writes a NumPy .npy file or a .zarr directory; name the output so",
            a.output.display()
        );
    }
    let header = format!("{{'descr': '|u1', 'fortran_order': True, 'shape': ({n}, {n}, {n}), }}");
    let unpadded = 10 + header.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let mut out = Vec::with_capacity(unpadded + pad + n * n * n);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&((header.len() + pad + 1) as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    let data: Vec<u8> = (0..n * n * n)
        .into_par_iter()
        .map(|v| {
            let (i, j, k) = (v % n, (v / n) % n, v / (n * n));
            let f = |x: usize| (x as f64 + 0.5) / n as f64;
            blob_inside([f(i), f(j), f(k)]) as u8
        })
        .collect();
    out.extend_from_slice(&data);
    write_atomic(&a.output, &out)?;
    let inside = data.iter().filter(|&&b| b != 0).count();
    eprintln!(
        "wrote {} ({n}³, {inside} voxels inside)",
        a.output.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Shard edge of the Zarr output, and the edge of the chunks inside a shard.
const SHARD: u64 = 64;
const CHUNK: u64 = 32;

fn write_zarr(n: usize, out: &std::path::Path) -> Result<ExitCode> {
    if out.exists() {
        bail!(
            "{}: exists; remove it first (a Zarr directory is not replaced)",
            out.display()
        );
    }
    // Written beside the target and renamed at the end: an interrupted run leaves no store
    // under the target's name.
    let name = out
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = out.with_file_name(format!(".{name}.partial-{}", std::process::id()));
    let written = write_zarr_to(n, &tmp);
    match written {
        Ok(inside) => {
            std::fs::rename(&tmp, out)?;
            eprintln!(
                "wrote {} ({n}³ Zarr v3, {inside} voxels inside)",
                out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            Err(e)
        }
    }
}

/// The blob as a Zarr array in directory `dir`; the number of voxels inside.
fn write_zarr_to(n: usize, dir: &std::path::Path) -> Result<usize> {
    use std::sync::Arc;
    use zarrs::array::{codec, data_type, ArrayBuilder};
    use zarrs::filesystem::FilesystemStore;
    let store = Arc::new(FilesystemStore::new(dir)?);
    let e = n as u64;
    let array = ArrayBuilder::new(vec![e, e, e], vec![SHARD; 3], data_type::uint8(), 0u8)
        .subchunk_shape(vec![CHUNK; 3])
        .bytes_to_bytes_codecs(vec![Arc::new(codec::GzipCodec::new(1)?)])
        .dimension_names(["z", "y", "x"].into())
        .build(store, "/")?;
    array.store_metadata()?;
    let shards = e.div_ceil(SHARD);
    let inside = (0..shards * shards * shards)
        .into_par_iter()
        .map(|s| -> Result<usize> {
            let idx = [s / (shards * shards), (s / shards) % shards, s % shards];
            let subset = array.chunk_subset_bounded(&idx)?;
            let (start, size) = (subset.start().to_vec(), subset.shape().to_vec());
            let mut data = Vec::with_capacity(size.iter().product::<u64>() as usize);
            let f = |x: u64| (x as f64 + 0.5) / n as f64;
            for z in start[0]..start[0] + size[0] {
                for y in start[1]..start[1] + size[1] {
                    for x in start[2]..start[2] + size[2] {
                        data.push(blob_inside([f(x), f(y), f(z)]) as u8);
                    }
                }
            }
            let count = data.iter().filter(|&&b| b != 0).count();
            array.store_array_subset(&subset, data)?;
            Ok(count)
        })
        .try_reduce(|| 0, |a, b| Ok(a + b))?;
    Ok(inside)
}
