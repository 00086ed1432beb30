//! The frame: which pixels are cast (by mode), object-space hit interpolation for the others,
//! edge detection, normals and shading (SPEC §5).

use super::pass1::{interp_gradient, RayCaster, RayHit};
use super::traverse::CellGrid;
use crate::field::{cell_coefficients, Field, FieldLabels};
use crate::render::EDGE_FACTOR;
use crate::render::{
    background, cap_plane, cap_tolerance, shade, Camera, Frame, Hit, IndexPlane, Mode,
    NormalMethod, RenderSettings, RenderStats,
};
use glam::{DMat4, DVec3};
use rayon::prelude::*;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Px {
    NotCast,
    Miss,
    Hit(RayHit),
}

struct View {
    camera: Camera,
    basis: (DVec3, DVec3, DVec3),
    to_index: DMat4,
    origin: DVec3,
    w: usize,
    h: usize,
}

impl View {
    fn dir(&self, x: usize, y: usize) -> DVec3 {
        self.camera
            .ray_dir(&self.basis, x as f64, y as f64, self.w, self.h)
    }
    fn world_point(&self, x: usize, y: usize, t: f64) -> DVec3 {
        self.camera.eye + self.dir(x, y) * t
    }
    fn footprint(&self, t: f64) -> f64 {
        self.camera.pixel_footprint(t, self.h)
    }
}

/// Which pixels pass 1 casts, by mode.
fn cast_first(mode: Mode, x: usize, y: usize, w: usize, h: usize) -> bool {
    match mode {
        Mode::Step | Mode::Full => true,
        Mode::HitInterp | Mode::HitInterpEdges => (x + y).is_multiple_of(2),
        Mode::Coarse3 => x == block_centre(x / 3, w) && y == block_centre(y / 3, h),
    }
}

/// Pixel coordinate of the centre of 3×3 block `b` (clamped for a partial last block).
fn block_centre(b: usize, n: usize) -> usize {
    (3 * b + 1).min(n - 1)
}

pub(super) fn render_frame(
    field: &Field,
    grid: &CellGrid,
    labels: Option<&FieldLabels>,
    s: &RenderSettings,
) -> Frame {
    let (w, h) = (s.width, s.height);
    let to_index = field.world_to_index();
    let view = View {
        camera: s.camera,
        basis: s.camera.basis(),
        to_index,
        origin: to_index.transform_point3(s.camera.eye),
        w,
        h,
    };
    let clip: Vec<IndexPlane> = s.clip.iter().map(|p| p.to_index(&to_index)).collect();
    let caster = RayCaster {
        field,
        grid,
        filter: s.filter,
        step: (s.mode == Mode::Step).then_some(s.step_size),
        clip: &clip,
    };
    let cast = |x: usize, y: usize, hint: Option<RayHit>, stats: &mut RenderStats| -> Px {
        let d = view.to_index.transform_vector3(view.dir(x, y));
        match caster.cast_ray(view.origin, d, hint, stats) {
            Some(hit) => Px::Hit(hit),
            None => Px::Miss,
        }
    };

    // Only the rows the settings draw (the rest stay empty: no hit, the background).
    let [_, y0, _, y1] = s.drawn_rect();
    let drawn = |y: usize| (y0..y1).contains(&y);

    // Pass 1: the pixels the mode casts, rows in parallel, left to right for coherence.
    let rows: Vec<(Vec<Px>, RenderStats)> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut stats = RenderStats::default();
            let mut row = vec![Px::NotCast; w];
            if !drawn(y) {
                return (row, stats);
            }
            let mut hint = None;
            for (x, px) in row.iter_mut().enumerate() {
                if cast_first(s.mode, x, y, w, h) {
                    *px = cast(x, y, hint, &mut stats);
                    hint = match *px {
                        Px::Hit(hh) => Some(hh),
                        _ => None,
                    };
                }
            }
            (row, stats)
        })
        .collect();
    let mut stats = RenderStats::default();
    let mut px: Vec<Px> = Vec::with_capacity(w * h);
    for (row, st) in rows {
        px.extend(row);
        stats += st;
    }

    // Fill the pixels not cast: interpolate hit points, or cast where an edge is suspected.
    let mut hits: Vec<Option<Hit>> = px
        .iter()
        .enumerate()
        .map(|(i, p)| match p {
            Px::Hit(hh) => Some(Hit {
                t: hh.t,
                point: view.world_point(i % w, i / w, hh.t),
            }),
            _ => None,
        })
        .collect();
    if !matches!(s.mode, Mode::Step | Mode::Full) {
        let edges = s.mode != Mode::HitInterp;
        let filled: Vec<(Option<Hit>, RenderStats)> = (0..w * h)
            .into_par_iter()
            .map(|i| {
                let mut st = RenderStats::default();
                let (x, y) = (i % w, i / w);
                if px[i] != Px::NotCast || !drawn(y) {
                    return (hits[i], st);
                }
                let interp = match s.mode {
                    Mode::Coarse3 => coarse_interpolate(&view, &px, x, y),
                    _ => checker_interpolate(&view, &px, x, y, edges),
                };
                let out = match interp {
                    Fill::Point(p) => {
                        let d = view.dir(x, y);
                        let t = (p - view.camera.eye).dot(d);
                        Some(Hit {
                            t,
                            point: view.camera.eye + d * t,
                        })
                    }
                    Fill::Miss => None,
                    Fill::Cast(hint) => match cast(x, y, hint, &mut st) {
                        Px::Hit(hh) => Some(Hit {
                            t: hh.t,
                            point: view.world_point(x, y, hh.t),
                        }),
                        _ => None,
                    },
                };
                (out, st)
            })
            .collect();
        hits = filled
            .into_iter()
            .map(|(hh, st)| {
                stats += st;
                hh
            })
            .collect();
    }

    // Normals, labels and shading.
    let shaded: Vec<(DVec3, [u8; 4], u64, i64)> = (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let Some(hit) = hits[i] else {
                return (DVec3::ZERO, background(&s.shading), 0, 0);
            };
            let dir = view.dir(x, y);
            if let Some(k) = cap_at(field, s, &view, hit) {
                // A cap: flat, facing out of the kept side, with the label of the voxel half a
                // voxel further along the ray.
                let (mut shading, mut label) = (s.shading, 0);
                if let Some(l) = labels {
                    let pi = view.to_index.transform_point3(hit.point);
                    let inward = view.to_index.transform_vector3(dir).normalize();
                    let index = l.hit_label(pi, -inward);
                    shading.colour = l.colours[index as usize];
                    label = l.map.value_of(index);
                }
                let n = s.clip[k].normal;
                return (n, shade(&shading, n, dir), 1, label);
            }
            let (mut n, mut evals) = (None, 0);
            if s.normals == NormalMethod::Image {
                n = image_space_normal(&hits, w, h, x, y, dir, view.footprint(hit.t));
            }
            let n = n.unwrap_or_else(|| {
                evals += 1;
                gradient_normal(field, s.filter, &view.to_index, hit.point, dir)
            });
            let (mut shading, mut label) = (s.shading, 0);
            if let Some(l) = labels {
                let index = hit_label(field, l, s.filter, &view.to_index, hit.point);
                shading.colour = l.colours[index as usize];
                label = l.map.value_of(index);
            }
            (n, shade(&shading, n, dir), evals, label)
        })
        .collect();
    let mut normals = Vec::with_capacity(w * h);
    let mut rgba = Vec::with_capacity(w * h);
    let mut pixel_labels = Vec::with_capacity(if labels.is_some() { w * h } else { 0 });
    for (n, c, e, l) in shaded {
        normals.push(n);
        rgba.push(c);
        stats.evaluations += e;
        if labels.is_some() {
            pixel_labels.push(l);
        }
    }
    Frame {
        width: w,
        height: h,
        hits,
        normals,
        rgba,
        labels: pixel_labels,
        stats,
        timings: Vec::new(),
    }
}

/// The clipping plane hit `hit` is the cap of, if any (see `render::clip`).
fn cap_at(field: &Field, s: &RenderSettings, view: &View, hit: Hit) -> Option<usize> {
    if s.clip.is_empty() {
        return None;
    }
    let (cell, local) = field.locate(view.to_index.transform_point3(hit.point));
    let c = cell_coefficients(field, cell[0], cell[1], cell[2]);
    let (value, _) = interp_gradient(s.filter, &c, local);
    cap_plane(
        &s.clip,
        hit.point,
        value,
        cap_tolerance(view.footprint(hit.t)),
    )
}

/// Palette index of the label at a world hit point: [`FieldLabels::hit_label`] with the
/// interpolant's index-space gradient as the outward normal (whatever the shading normal is,
/// so image-space normals, which face the eye, do not flip it). Not counted in the statistics.
pub fn hit_label(
    field: &Field,
    labels: &FieldLabels,
    filter: crate::render::Filter,
    to_index: &DMat4,
    p: DVec3,
) -> u16 {
    let pi = to_index.transform_point3(p);
    let (cell, local) = field.locate(pi);
    let c = cell_coefficients(field, cell[0], cell[1], cell[2]);
    let (_, g) = interp_gradient(filter, &c, local);
    labels.hit_label(pi, g.normalize_or_zero())
}

/// Unit outward world normal from the interpolant's gradient at a world point; if the gradient
/// vanishes, the normal faces the eye.
pub fn gradient_normal(
    field: &Field,
    filter: crate::render::Filter,
    to_index: &DMat4,
    p: DVec3,
    dir: DVec3,
) -> DVec3 {
    let (cell, local) = field.locate(to_index.transform_point3(p));
    let c = cell_coefficients(field, cell[0], cell[1], cell[2]);
    let (_, g) = interp_gradient(filter, &c, local);
    world_normal(field, g, dir)
}

/// The unit outward world normal of an index-space gradient `g` of `field`; facing the eye
/// (against the unit ray `dir`) where the gradient vanishes.
pub fn world_normal(field: &Field, g: DVec3, dir: DVec3) -> DVec3 {
    let n = field.normal_to_world(g);
    if n == DVec3::ZERO {
        -dir
    } else {
        n
    }
}

/// The paper's image-space normal at pixel (x, y): cross products of the vectors to neighbouring
/// hit points that lie on the same surface (not too far), are not too close and not collinear;
/// the valid pairs among the four 4-neighbour pairs are averaged, each turned to face the eye.
/// `None` when no pair qualifies (the caller falls back to the gradient).
pub fn image_space_normal(
    hits: &[Option<Hit>],
    w: usize,
    h: usize,
    x: usize,
    y: usize,
    dir: DVec3,
    footprint: f64,
) -> Option<DVec3> {
    let p0 = hits[y * w + x]?.point;
    let far = EDGE_FACTOR * footprint;
    let near = 1e-3 * footprint;
    let at = |dx: i64, dy: i64| -> Option<DVec3> {
        let (xx, yy) = (x as i64 + dx, y as i64 + dy);
        if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
            return None;
        }
        let p = hits[yy as usize * w + xx as usize]?.point;
        let l = (p - p0).length();
        (l > near && l < far).then_some(p - p0)
    };
    // Right, up, left, down in image order: consecutive pairs are counter-clockwise.
    let nb = [at(1, 0), at(0, -1), at(-1, 0), at(0, 1)];
    let mut sum = DVec3::ZERO;
    for q in 0..4 {
        if let (Some(a), Some(b)) = (nb[q], nb[(q + 1) % 4]) {
            let c = a.cross(b);
            if c.length() > 0.17 * a.length() * b.length() {
                let c = c.normalize();
                sum += if c.dot(dir) > 0.0 { -c } else { c };
            }
        }
    }
    (sum.length() > 1e-12).then(|| sum.normalize())
}

enum Fill {
    Point(DVec3),
    Miss,
    /// Cast the ray, optionally with a neighbour's hit as the coherence hint.
    Cast(Option<RayHit>),
}

/// Hit interpolation on the checkerboard: the four 4-neighbours were cast.
fn checker_interpolate(view: &View, px: &[Px], x: usize, y: usize, edges: bool) -> Fill {
    let w = view.w;
    let mut pts = Vec::with_capacity(4);
    let mut misses = 0;
    let mut hint = None;
    for (dx, dy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
        let (xx, yy) = (x as i64 + dx, y as i64 + dy);
        if xx < 0 || yy < 0 || xx >= w as i64 || yy >= view.h as i64 {
            continue;
        }
        match px[yy as usize * w + xx as usize] {
            Px::Hit(hh) => {
                pts.push(view.world_point(xx as usize, yy as usize, hh.t));
                hint = Some(hh);
            }
            Px::Miss => misses += 1,
            Px::NotCast => {}
        }
    }
    if pts.is_empty() {
        return Fill::Miss;
    }
    let mean = pts.iter().copied().sum::<DVec3>() / pts.len() as f64;
    if edges {
        let far = EDGE_FACTOR * 2.0 * view.footprint((mean - view.camera.eye).length());
        let spread = pts
            .iter()
            .flat_map(|a| pts.iter().map(move |b| (*a - *b).length()))
            .fold(0.0, f64::max);
        if misses > 0 || spread > far {
            return Fill::Cast(hint);
        }
    } else if misses > pts.len() {
        return Fill::Miss;
    }
    Fill::Point(mean)
}

/// Catmull–Rom weights for the four samples around fractional position `s` ∈ [0, 1).
fn catmull_rom(s: f64) -> [f64; 4] {
    let s2 = s * s;
    let s3 = s2 * s;
    [
        0.5 * (-s3 + 2.0 * s2 - s),
        0.5 * (3.0 * s3 - 5.0 * s2 + 2.0),
        0.5 * (-3.0 * s3 + 4.0 * s2 + s),
        0.5 * (s3 - s2),
    ]
}

/// Coarse 3×3: bicubic (Catmull–Rom) interpolation of the block centres' hit points; where the
/// 4×4 neighbourhood of centres is not one continuous surface, the nearest 2×2 bilinearly; where
/// that is broken too (a silhouette), cast.
fn coarse_interpolate(view: &View, px: &[Px], x: usize, y: usize) -> Fill {
    let (w, h) = (view.w, view.h);
    let (nbx, nby) = (w.div_ceil(3), h.div_ceil(3));
    // Block-centre grid coordinates of this pixel: centre b sits at pixel 3b + 1.
    let fx = (x as f64 - 1.0) / 3.0;
    let fy = (y as f64 - 1.0) / 3.0;
    let (bx, by) = (fx.floor() as i64, fy.floor() as i64);
    let (sx, sy) = (fx - bx as f64, fy - by as f64);
    let centre = |ix: i64, iy: i64| -> (Option<DVec3>, Option<RayHit>) {
        let cx = ix.clamp(0, nbx as i64 - 1) as usize;
        let cy = iy.clamp(0, nby as i64 - 1) as usize;
        let (pxx, pyy) = (block_centre(cx, w), block_centre(cy, h));
        match px[pyy * w + pxx] {
            Px::Hit(hh) => (Some(view.world_point(pxx, pyy, hh.t)), Some(hh)),
            _ => (None, None),
        }
    };
    let mut grid = [[None; 4]; 4];
    let mut hint = None;
    for (j, row) in grid.iter_mut().enumerate() {
        for (i, g) in row.iter_mut().enumerate() {
            let (p, hh) = centre(bx - 1 + i as i64, by - 1 + j as i64);
            *g = p;
            if (1..=2).contains(&i) && (1..=2).contains(&j) && hh.is_some() {
                hint = hh;
            }
        }
    }
    let inner: Vec<Option<DVec3>> = vec![grid[1][1], grid[1][2], grid[2][1], grid[2][2]];
    let inner_hits = inner.iter().flatten().count();
    if inner_hits == 0 {
        // All four nearest centres missed: background.
        return Fill::Miss;
    }
    if inner_hits < 4 {
        return Fill::Cast(hint);
    }
    let all: Vec<DVec3> = inner.iter().flatten().copied().collect();
    let mean = all.iter().copied().sum::<DVec3>() / 4.0;
    let far = EDGE_FACTOR * 3.0 * view.footprint((mean - view.camera.eye).length());
    let continuous = |a: Option<DVec3>, b: Option<DVec3>| match (a, b) {
        (Some(a), Some(b)) => (a - b).length() <= far,
        _ => false,
    };
    if !(continuous(grid[1][1], grid[1][2])
        && continuous(grid[2][1], grid[2][2])
        && continuous(grid[1][1], grid[2][1])
        && continuous(grid[1][2], grid[2][2]))
    {
        return Fill::Cast(hint);
    }
    // Every horizontally and vertically adjacent pair of the 16 centres on one surface.
    let smooth = (0..4).all(|j| {
        (0..3).all(|i| {
            continuous(grid[j][i], grid[j][i + 1]) && continuous(grid[i][j], grid[i + 1][j])
        })
    });
    if smooth {
        let (wx, wy) = (catmull_rom(sx), catmull_rom(sy));
        let mut p = DVec3::ZERO;
        for (row, wyj) in grid.iter().zip(wy) {
            for (g, wxi) in row.iter().zip(wx) {
                p += g.unwrap_or(DVec3::ZERO) * (wxi * wyj);
            }
        }
        return Fill::Point(p);
    }
    let lerp = |a: DVec3, b: DVec3, t: f64| a + (b - a) * t;
    let (a, b, c, d) = (
        grid[1][1].unwrap_or_default(),
        grid[1][2].unwrap_or_default(),
        grid[2][1].unwrap_or_default(),
        grid[2][2].unwrap_or_default(),
    );
    Fill::Point(lerp(lerp(a, b, sx), lerp(c, d, sx), sy))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catmull_rom_weights() {
        assert_eq!(catmull_rom(0.0), [0.0, 1.0, 0.0, 0.0]);
        let w = catmull_rom(0.5);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(w, [-0.0625, 0.5625, 0.5625, -0.0625]);
        // Reproduces a line exactly.
        let s = 0.3;
        let w = catmull_rom(s);
        let v: f64 = (0..4).map(|i| w[i] * (i as f64 - 1.0)).sum();
        assert!((v - s).abs() < 1e-12);
    }

    #[test]
    fn image_normal_of_a_plane() {
        // Hit points on the plane z = 0 seen from +z: the normal is +z.
        let (w, h) = (3, 3);
        let hits: Vec<Option<Hit>> = (0..9)
            .map(|i| {
                Some(Hit {
                    t: 1.0,
                    point: DVec3::new((i % 3) as f64 * 0.1, -((i / 3) as f64) * 0.1, 0.0),
                })
            })
            .collect();
        let n = image_space_normal(&hits, w, h, 1, 1, -DVec3::Z, 0.1).unwrap();
        assert!((n - DVec3::Z).length() < 1e-12);
        // A far neighbour (another surface) is ignored; with all four gone there is no normal.
        let mut hits2 = hits.clone();
        for i in [1, 3, 5, 7] {
            hits2[i] = Some(Hit {
                t: 9.0,
                point: DVec3::new(0.0, 0.0, -5.0),
            });
        }
        assert!(image_space_normal(&hits2, w, h, 1, 1, -DVec3::Z, 0.1).is_none());
    }
}
