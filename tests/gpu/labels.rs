//! Label maps on the GPU: its label rule against the CPU's, and new colours without a new upload.

use super::*;
use tricast::analysis::frame_diff;
use tricast::cpu::CpuRenderer;
use tricast::render::{Mode, NormalMethod, Renderer};

/// Label maps: the atlas with every label, each coloured by its label; the GPU's label rule
/// (reading the label bricks) agrees with the CPU's (reading the dense map), so the colours
/// pass the compare thresholds in every mode, for both normal methods, with 8- and 16-bit label
/// packing.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn gpu_labels_match_cpu_on_the_atlas() {
    for set in ["all", "3,17"] {
        let (field, mut labels) = atlas_with_labels(set);
        if set == "3,17" {
            // Pad the palette past 255 entries: the 16-bit packing, same geometry and labels.
            labels.map.values.resize(300, 0);
            labels.colours.resize(300, [0.0; 3]);
        }
        let mut g = gpu_with_labels(&field, Some(&labels));
        let cpu = CpuRenderer::with_labels(field.clone(), Some(labels.clone()));
        let to_index = field.world_to_index();
        for mode in Mode::ALL {
            for normals in [NormalMethod::Gradient, NormalMethod::Image] {
                let mut s = framed(&field, 112);
                s.mode = mode;
                s.normals = normals;
                let a = g.render(&s).expect("gpu frame");
                let b = cpu.render(&s);
                let d = frame_diff(&a, &b, &to_index);
                let what = format!("--labels {set} {} {}: {d:?}", mode.name(), normals.name());
                assert!(d.passes(), "{what}");
                assert!(d.label_agreement.expect("labelled frames") > 0.99, "{what}");
                assert!(a.hit_count() > 1500, "{what}: {} hits", a.hit_count());
                let distinct: std::collections::BTreeSet<i64> =
                    a.labels.iter().copied().filter(|&l| l != 0).collect();
                if set == "all" {
                    assert!(distinct.len() >= 10, "{what}: {distinct:?}");
                } else {
                    assert_eq!(
                        distinct.into_iter().collect::<Vec<_>>(),
                        vec![3, 17],
                        "{what}"
                    );
                }
            }
        }
        assert_eq!(g.ctx.validation_errors(), 0);
    }
}

/// New label colours reach the GPU without a new upload: the recoloured frame equals the CPU
/// reference's with the same colours, and the geometry is unchanged.
#[test]
#[cfg_attr(
    skip_gpu,
    ignore = "TRICAST_SKIP_GPU=1 was set when the tests were built"
)]
fn gpu_label_colours_change_without_a_new_upload() {
    let (field, labels) = atlas_with_labels("3,17");
    let mut g = gpu_with_labels(&field, Some(&labels));
    let mut cpu = CpuRenderer::with_labels(field.clone(), Some(labels.clone()));
    let s = framed(&field, 96);
    let before = g.render(&s).expect("gpu frame");
    let recoloured = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
    for r in [&mut g as &mut dyn Renderer, &mut cpu] {
        r.set_label_colours(&recoloured).expect("recolour");
    }
    let a = g.render(&s).expect("gpu frame");
    let b = Renderer::render(&mut cpu, &s).expect("cpu frame");
    let d = frame_diff(&a, &b, &field.world_to_index());
    assert!(d.passes(), "{d:?}");
    assert_eq!(a.hits, before.hits);
    assert_ne!(a.rgba, before.rgba);
    assert!(g.set_label_colours(&recoloured[..2]).is_err());
    assert_eq!(g.ctx.validation_errors(), 0);
}
