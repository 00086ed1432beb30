//! The depth composite of sort-last rendering (issue 13 item 5): frames of one view drawn by
//! several renderers, each from its share of the field's bricks (`field::share`), merged by
//! keeping each pixel's nearest hit with its normal, label and colour.

use super::Frame;

/// Per pixel, the pixel of the frame with the nearest hit (the first frame's where none hit,
/// the background; the earlier frame on a tie); the counters added, the pass times of the
/// slowest frame. Errors unless the frames share one size and all or none carry labels.
pub fn nearest_of(frames: Vec<Frame>) -> Result<Frame, String> {
    let mut frames = frames.into_iter();
    let Some(mut out) = frames.next() else {
        return Err("no frames to composite".into());
    };
    for f in frames {
        if (f.width, f.height) != (out.width, out.height)
            || f.labels.is_empty() != out.labels.is_empty()
        {
            return Err(format!(
                "frames of {}x{} and {}x{} pixels, or with and without labels, do not composite",
                out.width, out.height, f.width, f.height
            ));
        }
        for (i, hit) in f.hits.iter().enumerate() {
            let Some(h) = hit else { continue };
            if out.hits[i].is_some_and(|o| o.t <= h.t) {
                continue;
            }
            out.hits[i] = Some(*h);
            out.normals[i] = f.normals[i];
            out.rgba[i] = f.rgba[i];
            if let Some(l) = out.labels.get_mut(i) {
                *l = f.labels[i];
            }
        }
        out.stats += f.stats;
        let total = |t: &[(&str, f64)]| t.iter().map(|x| x.1).sum::<f64>();
        if total(&f.timings) > total(&out.timings) {
            out.timings = f.timings;
        }
    }
    Ok(out)
}
