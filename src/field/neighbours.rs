//! `h`: the number of 26-neighbours with the same binary value (0..=26). Voxels beyond the grid
//! count as outside.
//!
//! Computed from [`box_counts`], the number of inside voxels in each 3×3×3 box, by three
//! separable passes (x, y, z) instead of 26 lookups per voxel: `h = box − 1` inside and
//! `26 − box` outside.

use super::block_grid::BlockGrid;
use super::blocks::{ActiveBlocks, BLOCK};
use crate::progress::{check, Cancelled, NoProgress, Progress};
use crate::volume::Mask;
use rayon::prelude::*;

pub fn neighbour_count(mask: &Mask) -> Vec<u8> {
    match neighbour_count_with(mask, &NoProgress) {
        Ok(h) => h,
        Err(Cancelled) => unreachable!("NoProgress never cancels"),
    }
}

/// Inside voxels in the 3×3×3 box around each voxel (itself included, beyond the grid
/// counting as outside): 0..=27. Three separable passes, z-slabs in parallel; progress in
/// slabs (3 per z-slab).
pub fn box_counts(mask: &Mask, p: &dyn Progress) -> Result<Vec<u8>, Cancelled> {
    let [nx, ny, nz] = mask.dims;
    let slab = nx * ny;
    let mut a = vec![0u8; nx * ny * nz];
    // x: a = m[i−1] + m[i] + m[i+1].
    a.par_chunks_mut(slab)
        .enumerate()
        .try_for_each(|(k, out)| {
            check(p)?;
            for j in 0..ny {
                let row = &mask.inside[slab * k + nx * j..slab * k + nx * (j + 1)];
                let o = &mut out[nx * j..nx * (j + 1)];
                for i in 0..nx {
                    let mut s = row[i] as u8;
                    if i > 0 {
                        s += row[i - 1] as u8;
                    }
                    if i + 1 < nx {
                        s += row[i + 1] as u8;
                    }
                    o[i] = s;
                }
            }
            p.advance(1);
            Ok(())
        })?;
    // y: b = a[j−1] + a[j] + a[j+1], within each slab.
    let mut b = vec![0u8; nx * ny * nz];
    b.par_chunks_mut(slab)
        .zip(a.par_chunks(slab))
        .try_for_each(|(out, src)| {
            check(p)?;
            for j in 0..ny {
                for i in 0..nx {
                    let mut s = src[i + nx * j];
                    if j > 0 {
                        s += src[i + nx * (j - 1)];
                    }
                    if j + 1 < ny {
                        s += src[i + nx * (j + 1)];
                    }
                    out[i + nx * j] = s;
                }
            }
            p.advance(1);
            Ok(())
        })?;
    // z: a = b[k−1] + b[k] + b[k+1].
    a.par_chunks_mut(slab)
        .enumerate()
        .try_for_each(|(k, out)| {
            check(p)?;
            out.copy_from_slice(&b[slab * k..slab * (k + 1)]);
            for kk in [k.wrapping_sub(1), k + 1] {
                if kk < nz {
                    for (o, &v) in out.iter_mut().zip(&b[slab * kk..slab * (kk + 1)]) {
                        *o += v;
                    }
                }
            }
            p.advance(1);
            Ok(())
        })?;
    Ok(a)
}

/// [`neighbour_count`] with progress and cancellation.
pub fn neighbour_count_with(mask: &Mask, p: &dyn Progress) -> Result<Vec<u8>, Cancelled> {
    p.stage("neighbour count", 3 * mask.dims[2] as u64);
    Ok(neighbour_count_from_boxes(box_counts(mask, p)?, mask))
}

/// The box counts on the active blocks only, stored per block ([`BlockGrid`]); every other
/// block holds 27 inside and 0 outside (a voxel outside them has a uniform neighbourhood, the
/// grid's outside counting as outside), so equal to the whole-grid counts everywhere (pinned by
/// a test). Per block, three separable sums over the block and a one-voxel apron.
pub fn box_counts_sparse(
    mask: &Mask,
    blocks: &ActiveBlocks,
    p: &dyn Progress,
) -> Result<BlockGrid<u8>, Cancelled> {
    let [nx, ny, nz] = mask.dims;
    p.stage("box counts", nz as u64);
    // An inactive block is uniform: its origin gives its side.
    let mut counts = BlockGrid::new(blocks, 0u8, |b| {
        27 * u8::from(mask.get(b[0] * BLOCK, b[1] * BLOCK, b[2] * BLOCK))
    });
    check(p)?;
    // Per block: its voxels and a one-voxel apron (outside beyond the grid) in a tile, then
    // the three separable sums within the tile.
    const T: usize = BLOCK + 2;
    counts.for_each_block_mut(|o, block| {
        let mut tile = [0u8; T * T * T];
        for tz in 0..T {
            for ty in 0..T {
                let (j, k) = ((o[1] + ty).wrapping_sub(1), (o[2] + tz).wrapping_sub(1));
                if j >= ny || k >= nz {
                    continue;
                }
                let row = &mask.inside[nx * (j + ny * k)..nx * (j + ny * k + 1)];
                for tx in 0..T {
                    let i = (o[0] + tx).wrapping_sub(1);
                    if i < nx {
                        tile[tx + T * (ty + T * tz)] = u8::from(row[i]);
                    }
                }
            }
        }
        let mut sx = [0u8; BLOCK * T * T];
        for r in 0..T * T {
            for x in 0..BLOCK {
                let t = &tile[T * r + x..T * r + x + 3];
                sx[x + BLOCK * r] = t[0] + t[1] + t[2];
            }
        }
        let mut sy = [0u8; BLOCK * BLOCK * T];
        for z in 0..T {
            for y in 0..BLOCK {
                for x in 0..BLOCK {
                    let at = |yy: usize| sx[x + BLOCK * (yy + T * z)];
                    sy[x + BLOCK * (y + BLOCK * z)] = at(y) + at(y + 1) + at(y + 2);
                }
            }
        }
        for z in 0..BLOCK {
            for yx in 0..BLOCK * BLOCK {
                let at = |zz: usize| sy[yx + BLOCK * BLOCK * zz];
                block[yx + BLOCK * BLOCK * z] = at(z) + at(z + 1) + at(z + 2);
            }
        }
    });
    p.advance(nz as u64);
    Ok(counts)
}

/// `h` from the box counts: the box minus the voxel itself inside, the box's outside voxels
/// outside.
pub fn neighbour_count_from_boxes(mut boxes: Vec<u8>, mask: &Mask) -> Vec<u8> {
    boxes
        .par_iter_mut()
        .zip(mask.inside.par_iter())
        .for_each(|(c, &inside)| *c = if inside { *c - 1 } else { 26 - *c });
    boxes
}

/// [`neighbour_count_from_boxes`] on the block grid of [`box_counts_sparse`].
pub fn neighbour_count_from_box_grid(mut boxes: BlockGrid<u8>, mask: &Mask) -> BlockGrid<u8> {
    boxes.map_in_place(|c, i, j, k| if mask.get(i, j, k) { c - 1 } else { 26 - c });
    boxes
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat4;

    /// 26 lookups per voxel: the definition.
    fn brute_force(mask: &Mask) -> Vec<u8> {
        let [nx, ny, nz] = mask.dims;
        let mut h = Vec::with_capacity(nx * ny * nz);
        for k in 0..nz as i64 {
            for j in 0..ny as i64 {
                for i in 0..nx as i64 {
                    let me = mask.get(i as usize, j as usize, k as usize);
                    let mut count = 0u8;
                    for dk in -1..=1 {
                        for dj in -1..=1 {
                            for di in -1..=1 {
                                if (di, dj, dk) == (0, 0, 0) {
                                    continue;
                                }
                                let (a, b, c) = (i + di, j + dj, k + dk);
                                let inside = a >= 0
                                    && b >= 0
                                    && c >= 0
                                    && a < nx as i64
                                    && b < ny as i64
                                    && c < nz as i64
                                    && mask.get(a as usize, b as usize, c as usize);
                                count += (inside == me) as u8;
                            }
                        }
                    }
                    h.push(count);
                }
            }
        }
        h
    }

    #[test]
    fn lone_voxel_and_block() {
        let m = Mask::from_fn([5, 5, 5], DMat4::IDENTITY, |i, j, k| (i, j, k) == (2, 2, 2));
        let h = neighbour_count(&m);
        assert_eq!(h[m.index(2, 2, 2)], 0);
        assert_eq!(h[m.index(1, 1, 1)], 25); // outside, one inside neighbour
        assert_eq!(h[m.index(0, 0, 0)], 26); // beyond the grid counts as outside
        let full = Mask::from_fn([3, 3, 3], DMat4::IDENTITY, |_, _, _| true);
        let h = neighbour_count(&full);
        assert_eq!(h[full.index(1, 1, 1)], 26);
        assert_eq!(h[full.index(0, 0, 0)], 7); // a corner: 7 neighbours in the grid
    }

    #[test]
    fn separable_counts_equal_the_definition() {
        for dims in [[13, 9, 7], [1, 1, 1], [1, 6, 5], [8, 1, 3], [4, 4, 1]] {
            let m = Mask::from_fn(dims, DMat4::IDENTITY, |i, j, k| {
                (i * 7 + j * 13 + k * 29) % 5 < 2 || i == 0
            });
            assert_eq!(neighbour_count(&m), brute_force(&m), "{dims:?}");
        }
    }

    #[test]
    fn sparse_box_counts_equal_the_whole_grid_counts() {
        // A ball well inside a 40³ grid, one touching its border, and scattered voxels.
        let cases: [fn(usize, usize, usize) -> bool; 3] = [
            |i, j, k| {
                (i as f64 - 20.2)
                    .hypot(j as f64 - 19.6)
                    .hypot(k as f64 - 21.0)
                    < 6.3
            },
            |i, j, k| {
                (i as f64 - 2.0)
                    .hypot(j as f64 - 19.6)
                    .hypot(k as f64 - 21.0)
                    < 9.0
            },
            |i, j, k| (i * 7 + j * 13 + k * 29) % 97 == 0,
        ];
        for (n, f) in cases.iter().enumerate() {
            let m = Mask::from_fn([40, 40, 40], DMat4::IDENTITY, f);
            let blocks = ActiveBlocks::new(&m, 3);
            let sparse = box_counts_sparse(&m, &blocks, &NoProgress).unwrap();
            assert_eq!(
                sparse.to_dense(),
                box_counts(&m, &NoProgress).unwrap(),
                "case {n}"
            );
            if n == 0 {
                assert!(blocks.count() < blocks.active.len());
            }
        }
    }
}
