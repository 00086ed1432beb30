//! `h`: the number of 26-neighbours with the same binary value (0..=26). Voxels beyond the grid
//! count as outside.

use crate::progress::{check, Cancelled, NoProgress, Progress};
use crate::volume::Mask;
use rayon::prelude::*;

pub fn neighbour_count(mask: &Mask) -> Vec<u8> {
    match neighbour_count_with(mask, &NoProgress) {
        Ok(h) => h,
        Err(Cancelled) => unreachable!("NoProgress never cancels"),
    }
}

/// [`neighbour_count`], z-slabs in parallel, with progress per slab and cancellation.
pub fn neighbour_count_with(mask: &Mask, p: &dyn Progress) -> Result<Vec<u8>, Cancelled> {
    let [nx, ny, nz] = mask.dims;
    let mut h = vec![0u8; nx * ny * nz];
    p.stage("neighbour count", nz as u64);
    h.par_chunks_mut(nx * ny)
        .enumerate()
        .try_for_each(|(k, slab)| {
            check(p)?;
            for j in 0..ny {
                for i in 0..nx {
                    let me = mask.get(i, j, k);
                    let mut count = 0u8;
                    for dk in -1i64..=1 {
                        for dj in -1i64..=1 {
                            for di in -1i64..=1 {
                                if di == 0 && dj == 0 && dk == 0 {
                                    continue;
                                }
                                let (a, b, c) = (i as i64 + di, j as i64 + dj, k as i64 + dk);
                                let inside = a >= 0
                                    && b >= 0
                                    && c >= 0
                                    && (a as usize) < nx
                                    && (b as usize) < ny
                                    && (c as usize) < nz
                                    && mask.get(a as usize, b as usize, c as usize);
                                if inside == me {
                                    count += 1;
                                }
                            }
                        }
                    }
                    slab[i + nx * j] = count;
                }
            }
            p.advance(1);
            Ok(())
        })?;
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat4;

    #[test]
    fn lone_voxel_and_block() {
        let m = Mask::from_fn([5, 5, 5], DMat4::IDENTITY, |i, j, k| (i, j, k) == (2, 2, 2));
        let h = neighbour_count(&m);
        assert_eq!(h[m.index(2, 2, 2)], 0);
        assert_eq!(h[m.index(1, 1, 1)], 25); // outside, one inside neighbour
        assert_eq!(h[m.index(0, 0, 0)], 26); // beyond the grid counts as outside
    }
}
