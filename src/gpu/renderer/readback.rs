//! Reading a finished frame back: the per-pixel buffers into a [`Frame`], and the passes'
//! timestamps.

use super::*;

impl GpuRenderer {
    /// The last finished frame read back (`s`: the settings it was submitted with, `report`:
    /// what [`GpuRenderer::finish`] gave): hits, normals, colours and labels.
    pub fn read_frame(&self, s: &RenderSettings, report: FrameReport) -> Result<Frame> {
        let (w, h) = (s.width, s.height);
        let f = self.frame.as_ref().context("frame buffers")?;
        if (f.width, f.height) != (w, h) {
            bail!(
                "the finished frame is {}x{}, not {w}x{h}",
                f.width,
                f.height
            );
        }
        let points: &[[f32; 4]] = bytemuck::cast_slice(&f.points.read()?[..16 * w * h]);
        let normals: &[[f32; 4]] = bytemuck::cast_slice(&f.normals.read()?[..16 * w * h]);
        let rgba: &[[u8; 4]] = bytemuck::cast_slice(&f.rgba.read()?[..4 * w * h]);
        let eye = s.camera.eye;
        let hits: Vec<Option<Hit>> = points
            .iter()
            .map(|p| {
                (p[3] > 0.0).then(|| {
                    let point = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                    Hit {
                        t: (point - eye).length(),
                        point,
                    }
                })
            })
            .collect();
        let labels = match &self.field.label_values {
            Some(values) => normals
                .iter()
                .zip(&hits)
                .map(|(n, h): (&[f32; 4], &Option<Hit>)| match h {
                    Some(_) => values.get(n[3] as usize).copied().unwrap_or(0),
                    None => 0,
                })
                .collect(),
            None => Vec::new(),
        };
        let normals = normals
            .iter()
            .map(|n| DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64))
            .collect();
        let mut frame = Frame {
            width: w,
            height: h,
            hits,
            normals,
            rgba: rgba.to_vec(),
            labels,
            stats: report.stats,
            timings: report.pass_ms,
        };
        if s.rows.is_some() {
            // The passes leave the rows they do not draw as they were: empty them.
            let [_, y0, _, y1] = s.drawn_rect();
            let empty = crate::render::background(&s.shading);
            for i in (0..w * h).filter(|i| !(y0..y1).contains(&(i / w))) {
                frame.hits[i] = None;
                frame.normals[i] = DVec3::ZERO;
                frame.rgba[i] = empty;
                if let Some(l) = frame.labels.get_mut(i) {
                    *l = 0;
                }
            }
        }
        Ok(frame)
    }

    /// The time of each pass the last frame ran, in milliseconds (passes 3–4 only with
    /// translucent layers: their timestamp is written only then).
    pub(super) fn pass_times(&self) -> Option<Vec<f64>> {
        let period = self.ctx.timestamp_period?;
        let passes = if self.layers.is_some() {
            TIMED_PASSES
        } else {
            TIMED_PASSES - 1
        };
        let mut ts = vec![0u64; 2 * (passes + 1)];
        // SAFETY: the queries were written by the finished submission.
        unsafe {
            self.ctx
                .device
                .get_query_pool_results(
                    self.query_pool,
                    0,
                    &mut ts,
                    vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
                )
                .ok()?;
        }
        let ms = |a: usize| (ts[2 * a + 2].wrapping_sub(ts[2 * a])) as f64 * period * 1e-6;
        Some((0..passes).map(ms).collect())
    }
}
