//! `tricast make-blob N -o FILE.npy` (hidden): an N³ mask of a blobby analytic shape (four
//! metaballs and a ripple), for the preprocessing benchmarks of BENCHMARKS.md without
//! committing big files. NumPy uint8, Fortran order (`arr[x, y, z]`).

use anyhow::{bail, Result};
use rayon::prelude::*;
use std::path::PathBuf;
use std::process::ExitCode;
use tricast::render::write_atomic;

#[derive(Debug, Clone, clap::Args)]
pub struct MakeBlobArgs {
    /// Voxels per edge (8 ..= 2048).
    pub size: usize,
    /// Output `.npy` file.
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
