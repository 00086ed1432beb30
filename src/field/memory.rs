//! Will it fit? An estimate of the peak memory of loading and preprocessing a volume, checked
//! against the memory available (Linux `MemAvailable`, or `TRICAST_MEMORY_LIMIT_MB`), so a
//! volume too large is refused with a clear message before any large allocation.
//!
//! The estimate counts the big arrays of each phase (`N` = voxels of the padded grid, `M` =
//! voxels of the file, `A` = voxels of the active blocks near the surface): loading holds the
//! file's bytes and the decoded voxels; the mask phase the voxels, the mask and the label map;
//! preprocessing the mask, the padded mask and the field's own arrays, which are stored per
//! block (`field::block_grid`) and so cover the active blocks only — binary `4A`
//! (single-precision values), gray `5A` (g and the box counts, which become h; f replaces g),
//! smooth `5A` plus its band, which is proportional to the surface too
//! ([`SMOOTH_BYTES_PER_SURFACE_VOXEL`], measured). `A` is estimated from the surface voxels
//! ([`ACTIVE_VOXELS_PER_SURFACE_VOXEL`]) once the mask is known; before, only the mask's arrays
//! are counted. After preprocessing only the field (`4A`) and the renderer's much smaller
//! structures remain.

use super::{FieldKind, PAD};

/// Environment variable that caps the memory the estimate is checked against (MiB): for
/// tests, and for machines whose `MemAvailable` is not the real limit (containers).
pub const MEMORY_LIMIT_ENV: &str = "TRICAST_MEMORY_LIMIT_MB";

/// Bytes of the smooth field's band arrays per surface voxel (inside voxel with an outside
/// 6-neighbour): the band (|g| ≤ 3 plus a two-voxel rim) holds about 10 voxels per surface voxel,
/// each with its region index, six neighbour indices, flags and about ten f64 solver vectors.
/// Measured as peak RSS minus the dense arrays on bunny_256 and the 256³/512³ blobs
/// (BENCHMARKS.md), rounded up.
pub const SMOOTH_BYTES_PER_SURFACE_VOXEL: u64 = 1400;

/// Voxels of the active blocks per surface voxel: 54–57 measured on bunny_256 and the 512³ and
/// 1024³ blobs (session 9; a surface voxel's block and the blocks around it, which the distance
/// reaches, shared between the surface voxels of a block); rounded up for masks whose surface
/// fills its blocks less.
pub const ACTIVE_VOXELS_PER_SURFACE_VOXEL: u64 = 80;

/// Peak bytes of loading a `dims` volume of `item`-byte voxels and preprocessing it into a
/// field of `kind`; `labels` when a label map is made too; `surface_voxels` when known (the
/// field's arrays near the surface are counted only then).
pub fn preprocessing_peak(
    dims: [usize; 3],
    item: usize,
    kind: FieldKind,
    labels: bool,
    surface_voxels: Option<usize>,
) -> u64 {
    let m = dims.iter().map(|&d| d as u64).product::<u64>();
    let n = dims.iter().map(|&d| (d + 2 * PAD) as u64).product::<u64>();
    let item = item.max(1) as u64;
    let label_map = if labels { 2 * m } else { 0 };
    let load = 2 * m * item;
    let mask = m * item + m + label_map;
    let surface = surface_voxels.map_or(0, |s| s as u64);
    let active = (surface * ACTIVE_VOXELS_PER_SURFACE_VOXEL).min(n);
    let field = m
        + label_map
        + n
        + match kind {
            FieldKind::Binary => 4 * active,
            FieldKind::Gray { .. } => 5 * active,
            FieldKind::Smooth { .. } => 5 * active + surface * SMOOTH_BYTES_PER_SURFACE_VOXEL,
        };
    load.max(mask).max(field)
}

/// Inside voxels with an outside 6-neighbour (or on the grid border): what the smooth field's
/// band grows with. Row by row (z-slabs in parallel), each row against its four neighbour
/// rows as contiguous slices, so the loop vectorises.
pub fn surface_voxels(mask: &crate::volume::Mask) -> usize {
    use rayon::prelude::*;
    let [nx, ny, nz] = mask.dims;
    let row = |j: usize, k: usize| &mask.inside[nx * (j + ny * k)..][..nx];
    let count = |r: &[bool]| r.iter().filter(|&&b| b).count();
    (0..nz)
        .into_par_iter()
        .map(|k| {
            (0..ny)
                .map(|j| {
                    let c = row(j, k);
                    if j == 0 || k == 0 || j + 1 == ny || k + 1 == nz || nx < 3 {
                        return count(c);
                    }
                    let (ym, yp, zm, zp) =
                        (row(j - 1, k), row(j + 1, k), row(j, k - 1), row(j, k + 1));
                    // The row's two ends are on the border.
                    let ends = usize::from(c[0]) + usize::from(c[nx - 1]);
                    let n = nx - 2;
                    let (xm, xc, xp) = (&c[..n], &c[1..n + 1], &c[2..]);
                    let (ym, yp, zm, zp) =
                        (&ym[1..n + 1], &yp[1..n + 1], &zm[1..n + 1], &zp[1..n + 1]);
                    let inner: usize = (0..n)
                        .map(|i| {
                            let deep = xm[i] & xp[i] & ym[i] & yp[i] & zm[i] & zp[i];
                            usize::from(xc[i] & !deep)
                        })
                        .sum();
                    ends + inner
                })
                .sum::<usize>()
        })
        .sum()
}

/// Refuse a preprocessing that cannot fit: the smooth field indexes its padded grid with
/// 32 bits, and the [`preprocessing_peak`] must fit into the [`available_memory`].
pub fn check_preprocessing(
    dims: [usize; 3],
    item: usize,
    kind: FieldKind,
    labels: bool,
    surface_voxels: Option<usize>,
) -> Result<(), String> {
    let [a, b, c] = dims;
    let n: u128 = dims.iter().map(|&d| (d + 2 * PAD) as u128).product();
    if matches!(kind, FieldKind::Smooth { .. }) && n >= u32::MAX as u128 {
        return Err(format!(
            "{a}×{b}×{c} voxels are too many for the smooth field (it indexes its grid with \
             32 bits); use --field gray"
        ));
    }
    let need = preprocessing_peak(dims, item, kind, labels, surface_voxels);
    let what = format!("{a}×{b}×{c} voxels with the {} field", kind.name());
    check_fits(need, available_memory()?, &what).map_err(|e| {
        if matches!(kind, FieldKind::Smooth { .. }) {
            let gray = preprocessing_peak(dims, item, FieldKind::default(), labels, surface_voxels);
            format!(
                "{e}; the gray field (--field gray) needs about {}",
                human_bytes(gray)
            )
        } else {
            e
        }
    })
}

/// The memory available to this process and where the figure comes from: the
/// [`MEMORY_LIMIT_ENV`] variable, else `MemAvailable` of `/proc/meminfo`; `None` where
/// neither is known (other operating systems: no check).
pub fn available_memory() -> Result<Option<(u64, String)>, String> {
    if let Ok(v) = std::env::var(MEMORY_LIMIT_ENV) {
        let mb: u64 = v
            .trim()
            .parse()
            .map_err(|_| format!("{MEMORY_LIMIT_ENV}={v:?} is not a whole number of MiB"))?;
        return Ok(Some((mb << 20, format!("{MEMORY_LIMIT_ENV}={mb}"))));
    }
    Ok(std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| mem_available(&t))
        .map(|b| (b, "MemAvailable".to_string())))
}

/// `MemAvailable` of a `/proc/meminfo` text, in bytes.
fn mem_available(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Bytes in binary units for messages: `12.5 GiB`, `1.50 GiB`, `600 MiB`.
pub fn human_bytes(b: u64) -> String {
    let gib = b as f64 / (1u64 << 30) as f64;
    if gib >= 10.0 {
        format!("{gib:.1} GiB")
    } else if gib >= 1.0 {
        format!("{gib:.2} GiB")
    } else {
        format!("{:.0} MiB", b as f64 / (1u64 << 20) as f64)
    }
}

/// `Ok` when `need` bytes fit into `available` (`None`: unknown, always fits); else the
/// message: `what` needs about X, only Y available (source).
pub fn check_fits(need: u64, available: Option<(u64, String)>, what: &str) -> Result<(), String> {
    match available {
        Some((avail, source)) if need > avail => Err(format!(
            "{what} needs about {} of memory, more than the {} available ({source})",
            human_bytes(need),
            human_bytes(avail)
        )),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn surface_voxels_are_the_inside_voxels_with_an_outside_neighbour() {
        use crate::volume::Mask;
        use glam::DMat4;
        // A hashed pattern, dense enough that every case occurs, on shapes down to one
        // voxel thin along each axis.
        let inside =
            |i: usize, j: usize, k: usize| !(i * 7 + j * 13 + k * 29 + i * j * k).is_multiple_of(5);
        for dims in [[17, 9, 6], [1, 5, 4], [2, 3, 7], [3, 1, 2], [30, 2, 2]] {
            let m = Mask::from_fn(dims, DMat4::IDENTITY, inside);
            let [nx, ny, nz] = dims;
            let mut want = 0;
            for k in 0..nz {
                for j in 0..ny {
                    for i in 0..nx {
                        let at = |a: isize, b: isize, c: isize| {
                            a >= 0
                                && b >= 0
                                && c >= 0
                                && (a as usize) < nx
                                && (b as usize) < ny
                                && (c as usize) < nz
                                && m.get(a as usize, b as usize, c as usize)
                        };
                        let (a, b, c) = (i as isize, j as isize, k as isize);
                        let deep = at(a - 1, b, c)
                            && at(a + 1, b, c)
                            && at(a, b - 1, c)
                            && at(a, b + 1, c)
                            && at(a, b, c - 1)
                            && at(a, b, c + 1);
                        want += usize::from(m.get(i, j, k) && !deep);
                    }
                }
            }
            assert!(want > 0);
            assert_eq!(surface_voxels(&m), want, "{dims:?}");
        }
    }

    #[test]
    fn peak_by_phase_and_kind() {
        // 10³ of uint8: M = 1000, N = 14³ = 2744.
        let (m, n) = (1000u64, 2744u64);
        // Before the surface is known: the mask and the padded mask.
        let gray = preprocessing_peak([10, 10, 10], 1, FieldKind::default(), false, None);
        assert_eq!(gray, m + n);
        // 20 surface voxels: 1600 active voxels; 100: all 2744 of the padded grid.
        let gray = preprocessing_peak([10, 10, 10], 1, FieldKind::default(), false, Some(20));
        assert_eq!(gray, m + n + 5 * 1600);
        let bin = preprocessing_peak([10, 10, 10], 1, FieldKind::Binary, true, Some(100));
        assert_eq!(bin, m + 2 * m + n + 4 * n);
        let smooth = FieldKind::Smooth { margin: 0.03 };
        let s0 = preprocessing_peak([10, 10, 10], 1, smooth, false, None);
        assert_eq!(s0, m + n);
        let s1 = preprocessing_peak([10, 10, 10], 1, smooth, false, Some(100));
        assert_eq!(s1, m + n + 5 * n + 100 * SMOOTH_BYTES_PER_SURFACE_VOXEL);
        // A flat 1000×1000×1 float32 slab: loading (file bytes + decoded, 2·4·10⁶) is above
        // the mask phase (4·10⁶ + 10⁶) and the binary field's before the surface is known
        // (10⁶ + 1004·1004·5).
        let b = preprocessing_peak([1000, 1000, 1], 4, FieldKind::Binary, false, None);
        assert_eq!(b, 8_000_000);
        // Huge but within the reader's cap: 2000³ uint8 → 8e9 voxels; the mask and the padded
        // mask, ≈ 2 bytes each, plus 5 bytes per active voxel.
        let h = preprocessing_peak([2000, 2000, 2000], 1, FieldKind::default(), false, None);
        assert!(h > 2 * 8_000_000_000 && h < 2 * 8_100_000_000);
        let h2 = preprocessing_peak(
            [2000, 2000, 2000],
            1,
            FieldKind::default(),
            false,
            Some(10_000_000),
        );
        assert_eq!(h2, h + 5 * 800_000_000);
    }

    #[test]
    fn meminfo_and_messages() {
        let text = "MemTotal:       24567890 kB\nMemFree:  100 kB\nMemAvailable:   20000000 kB\n";
        assert_eq!(mem_available(text), Some(20_000_000 * 1024));
        assert_eq!(mem_available("MemTotal: 5 kB\n"), None);
        assert_eq!(human_bytes(3 << 29), "1.50 GiB");
        assert_eq!(human_bytes(25 << 29), "12.5 GiB");
        assert_eq!(human_bytes(600 << 20), "600 MiB");
        assert!(check_fits(10, None, "x").is_ok());
        assert!(check_fits(10, Some((10, "test".into())), "x").is_ok());
        let e = check_fits(
            3 << 30,
            Some((1 << 30, "MemAvailable".into())),
            "a 1000³ volume",
        )
        .unwrap_err();
        assert_eq!(
            e,
            "a 1000³ volume needs about 3.00 GiB of memory, more than the 1.00 GiB available (MemAvailable)"
        );
    }
}
