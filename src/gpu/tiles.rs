//! Tiles of the image whose bricks fit the brick pool: when a field's bricks exceed the device
//! memory budget, each pass that reads bricks runs tile by tile, with every brick whose box
//! projects onto the tile resident (`brick_pool`). A ray of a pixel only meets bricks whose box
//! projects onto that pixel, and the passes after the cast read bricks only at points on the
//! pixel's own ray (the fill pass puts its interpolated points onto it), so each pixel is drawn
//! exactly as with every brick resident.

use crate::render::RenderSettings;
use glam::DVec3;

/// Tiles are cut no smaller than this many pixels a side.
pub(super) const MIN_TILE: usize = 8;

/// The pixels (x0, y0, x1, y1, exclusive) whose rays may meet the box of world `corners` (the
/// image of an axis-aligned box under an affine map, corner `c` at bit 1 = x, 2 = y, 4 = z), for
/// `s`'s camera: the bounds of the projected part of the box in front of the eye, and a pixel
/// more; the whole image when the eye is in the box; `None` when the box is out of view.
pub(crate) fn screen_rect(corners: &[DVec3; 8], s: &RenderSettings) -> Option<[usize; 4]> {
    let (w, h) = (s.width, s.height);
    let cam = s.camera;
    let (fwd, right, up) = cam.basis();
    let tan = (cam.fov_y_deg.to_radians() * 0.5).tan();
    let aspect = w as f64 / h as f64;
    let depth = |c: DVec3| (c - cam.eye).dot(fwd);
    let in_front = corners.iter().filter(|&&c| depth(c) > 1e-9).count();
    if in_front == 0 {
        return None;
    }
    let mut points: Vec<DVec3> = corners.to_vec();
    if in_front < 8 {
        // Part of the box is behind the eye: keep the part at depth ≥ ε. What the rays see of
        // the rest lies in the pixels' cone within ε·√(1 + K²) of the eye (K: the cone's slope
        // at the image's corners), which the box does not reach when ε is half its distance
        // from the eye over that.
        let Some(distance) = distance_to_box(corners, cam.eye) else {
            return Some([0, 0, w, h]);
        };
        let slope = tan * (aspect * aspect + 1.0).sqrt();
        let eps = 0.5 * distance / (1.0 + slope * slope).sqrt();
        points.retain(|&c| depth(c) >= eps);
        for c in 0..8 {
            for bit in [1, 2, 4] {
                let (a, b) = (corners[c], corners[c | bit]);
                let (da, db) = (depth(a), depth(b));
                if c & bit == 0 && (da < eps) != (db < eps) {
                    points.push(a + (b - a) * ((eps - da) / (db - da)));
                }
            }
        }
    }
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    for &c in &points {
        let q = c - cam.eye;
        let depth = q.dot(fwd);
        let sx = q.dot(right) / (depth * tan * aspect);
        let sy = q.dot(up) / (depth * tan);
        let p = DVec3::new(
            (sx + 1.0) * 0.5 * w as f64 - 0.5,
            (1.0 - sy) * 0.5 * h as f64 - 0.5,
            0.0,
        );
        lo = lo.min(p);
        hi = hi.max(p);
    }
    let x0 = (lo.x.floor() - 1.0).max(0.0);
    let y0 = (lo.y.floor() - 1.0).max(0.0);
    let x1 = (hi.x.ceil() + 2.0).min(w as f64);
    let y1 = (hi.y.ceil() + 2.0).min(h as f64);
    (x0 < x1 && y0 < y1).then_some([x0 as usize, y0 as usize, x1 as usize, y1 as usize])
}

/// A lower bound of the distance from `p` to the box of `corners` (as for [`screen_rect`]):
/// the distance in the box's own coordinates (its edges as the unit axes) times the smallest
/// stretch of its edge map (at least one over the Frobenius norm of the inverse). `None` when
/// `p` is in the box or the box is flat: then every pixel may see it.
fn distance_to_box(corners: &[DVec3; 8], p: DVec3) -> Option<f64> {
    let o = corners[0];
    let edges = glam::DMat3::from_cols(corners[1] - o, corners[2] - o, corners[4] - o);
    if edges.determinant().abs() < 1e-12 {
        return None;
    }
    let inv = edges.inverse();
    let local = inv * (p - o);
    let gap = (local - local.clamp(DVec3::ZERO, DVec3::ONE)).length();
    let frobenius =
        (inv.x_axis.length_squared() + inv.y_axis.length_squared() + inv.z_axis.length_squared())
            .sqrt();
    (gap > 0.0).then_some(gap / frobenius)
}

/// A rectangle of the image (x0, y0, x1, y1, exclusive) and the bricks (indices into the list
/// the rectangles were planned from) whose boxes project onto it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct Tile {
    pub(super) rect: [usize; 4],
    pub(super) bricks: Vec<u32>,
}

/// The tiles of the image rectangle `root` (x0, y0, x1, y1, exclusive), each needing at most
/// `capacity` of the bricks whose screen rectangles are `rects` (`None`: out of view): the
/// rectangle whole when it fits, else cut in halves across its longer side, again and again. `Err` with the smallest tile that does not
/// fit and its brick count when a tile of [`MIN_TILE`] pixels still needs more.
pub(super) fn plan_tiles(
    rects: &[Option<[usize; 4]>],
    root: [usize; 4],
    capacity: usize,
) -> Result<Vec<Tile>, Tile> {
    let all: Vec<u32> = (0..rects.len() as u32)
        .filter(|&b| rects[b as usize].is_some())
        .collect();
    let mut tiles = Vec::new();
    split(rects, root, all, capacity, &mut tiles)?;
    Ok(tiles)
}

fn overlaps(a: &[usize; 4], b: &[usize; 4]) -> bool {
    a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3]
}

fn split(
    rects: &[Option<[usize; 4]>],
    rect: [usize; 4],
    candidates: Vec<u32>,
    capacity: usize,
    tiles: &mut Vec<Tile>,
) -> Result<(), Tile> {
    let bricks: Vec<u32> = candidates
        .into_iter()
        .filter(|&b| rects[b as usize].is_some_and(|r| overlaps(&r, &rect)))
        .collect();
    let (w, h) = (rect[2] - rect[0], rect[3] - rect[1]);
    if bricks.len() <= capacity {
        tiles.push(Tile { rect, bricks });
        return Ok(());
    }
    if w <= MIN_TILE && h <= MIN_TILE {
        return Err(Tile { rect, bricks });
    }
    // Halves on a multiple of MIN_TILE where the side allows.
    let cut = |lo: usize, len: usize| {
        let half = (len / 2).div_ceil(MIN_TILE) * MIN_TILE;
        lo + if half > 0 && half < len {
            half
        } else {
            len / 2
        }
    };
    let (a, b) = if w >= h {
        let x = cut(rect[0], w);
        (
            [rect[0], rect[1], x, rect[3]],
            [x, rect[1], rect[2], rect[3]],
        )
    } else {
        let y = cut(rect[1], h);
        (
            [rect[0], rect[1], rect[2], y],
            [rect[0], y, rect[2], rect[3]],
        )
    };
    split(rects, a, bricks.clone(), capacity, tiles)?;
    split(rects, b, bricks, capacity, tiles)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::Camera;

    #[test]
    fn tiles_cover_the_image_once_and_fit_the_pool() {
        // A 10×10 grid of bricks, each over a 10×10 pixel square of a 100×100 image.
        let rects: Vec<Option<[usize; 4]>> = (0..100)
            .map(|b| {
                let (x, y) = (10 * (b % 10), 10 * (b / 10));
                Some([x, y, x + 10, y + 10])
            })
            .chain([None])
            .collect();
        let whole = plan_tiles(&rects, [0, 0, 100, 100], 100).unwrap();
        assert_eq!(whole.len(), 1);
        assert_eq!(whole[0].rect, [0, 0, 100, 100]);
        assert_eq!(
            whole[0].bricks.len(),
            100,
            "the brick out of view is not needed"
        );
        let tiles = plan_tiles(&rects, [0, 0, 100, 100], 12).unwrap();
        assert!(tiles.len() > 8, "{}", tiles.len());
        let mut covered = vec![0u8; 100 * 100];
        for t in &tiles {
            assert!(t.bricks.len() <= 12, "{t:?}");
            for y in t.rect[1]..t.rect[3] {
                for x in t.rect[0]..t.rect[2] {
                    covered[x + 100 * y] += 1;
                }
            }
            // Every brick over the tile is in its list.
            for (b, r) in rects.iter().enumerate() {
                let over = r.is_some_and(|r| overlaps(&r, &t.rect));
                assert_eq!(over, t.bricks.contains(&(b as u32)), "{t:?} brick {b}");
            }
        }
        assert!(covered.iter().all(|&c| c == 1));
        // Nine bricks over one pixel square: no tile of MIN_TILE pixels holds them in 8.
        let piled = vec![Some([40, 40, 41, 41]); 9];
        let err = plan_tiles(&piled, [0, 0, 100, 100], 8).unwrap_err();
        assert_eq!(err.bricks.len(), 9);
        assert!(err.rect[2] - err.rect[0] <= MIN_TILE && err.rect[3] - err.rect[1] <= MIN_TILE);
    }

    #[test]
    fn a_box_in_view_covers_the_pixels_it_projects_to() {
        let s = RenderSettings::new(
            100,
            80,
            Camera {
                eye: DVec3::new(0.0, -50.0, 0.0),
                target: DVec3::ZERO,
                up: DVec3::Z,
                fov_y_deg: 30.0,
            },
        );
        let unit: [DVec3; 8] = std::array::from_fn(|c| {
            DVec3::new((c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64) * 2.0
                - DVec3::ONE
        });
        let [x0, y0, x1, y1] = screen_rect(&unit, &s).unwrap();
        // The box's centre is the image's; every ray through a pixel outside misses it.
        assert!(x0 < 50 && x1 > 50 && y0 < 40 && y1 > 40);
        let basis = s.camera.basis();
        for y in 0..80 {
            for x in 0..100 {
                let d = s.camera.ray_dir(&basis, x as f64, y as f64, 100, 80);
                let hits =
                    crate::cpu::traverse::clip_to_box(s.camera.eye, d, -DVec3::ONE, DVec3::ONE)
                        .is_some();
                let inside = (x0..x1).contains(&x) && (y0..y1).contains(&y);
                assert!(
                    !hits || inside,
                    "pixel {x},{y} sees the box outside {x0},{y0}..{x1},{y1}"
                );
            }
        }
        // Beside the eye, partly behind it: only the pixels its front part projects onto.
        let beside = unit.map(|c| c * DVec3::new(2.0, 20.0, 2.0) + DVec3::new(-4.0, -50.0, -2.0));
        let [bx0, by0, bx1, by1] = screen_rect(&beside, &s).unwrap();
        assert!(
            bx1 - bx0 < 100 || by1 - by0 < 80,
            "{bx0},{by0}..{bx1},{by1}"
        );
        let (lo, hi) = (DVec3::new(-6.0, -70.0, -4.0), DVec3::new(-2.0, -30.0, 0.0));
        for y in 0..80 {
            for x in 0..100 {
                let d = s.camera.ray_dir(&basis, x as f64, y as f64, 100, 80);
                let hits = crate::cpu::traverse::clip_to_box(s.camera.eye, d, lo, hi).is_some();
                let inside = (bx0..bx1).contains(&x) && (by0..by1).contains(&y);
                assert!(
                    !hits || inside,
                    "pixel {x},{y} sees the box beside the eye outside"
                );
            }
        }
        // Behind the eye: out of view; around the eye: the whole image.
        let behind = unit.map(|c| c + DVec3::new(0.0, -100.0, 0.0));
        assert_eq!(screen_rect(&behind, &s), None);
        let around = unit.map(|c| c * 100.0);
        assert_eq!(screen_rect(&around, &s), Some([0, 0, 100, 80]));
    }
}
