//! The compiled shader variants: build.rs compiles every stage once per combination of the
//! pipeline constants it uses (`MODE`, `FILTER`, `NORMALS`, `LABELS` in shaders/common.wgsl),
//! so that lavapipe, which runs both sides of a branch it cannot resolve at compile time, runs
//! only the paths a frame needs.

use crate::render::{Filter, Mode, NormalMethod};

/// The stages, in the order they run.
pub const STAGE_NAMES: [&str; 4] = [
    "pass 1 (cast)",
    "pass 2a (fill)",
    "pass 2b (re-cast)",
    "pass 2c (shade)",
];
pub const CAST: usize = 0;
pub const FILL: usize = 1;
pub const RECAST: usize = 2;
pub const SHADE: usize = 3;

/// In the table: the stage does not depend on that constant.
const ANY: u32 = u32::MAX;

/// One SPIR-V module: a stage compiled with these constant values.
pub struct ShaderVariant {
    pub stage: usize,
    pub mode: u32,
    pub filter: u32,
    pub normals: u32,
    pub labels: u32,
    pub spirv: &'static [u8],
}

pub const SHADER_VARIANTS: &[ShaderVariant] =
    include!(concat!(env!("OUT_DIR"), "/shader_variants.rs"));

/// The pipeline constants of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct VariantKey {
    pub mode: u32,
    pub filter: u32,
    pub normals: u32,
    pub labels: u32,
}

/// The shader's MODE_* value of a mode.
pub fn mode_code(m: Mode) -> u32 {
    match m {
        Mode::Step => 0,
        Mode::Full => 1,
        Mode::HitInterp => 2,
        Mode::HitInterpEdges => 3,
        Mode::Coarse3 => 4,
    }
}

pub fn filter_code(f: Filter) -> u32 {
    match f {
        Filter::Tricubic => 0,
        Filter::Trilinear => 1,
    }
}

pub fn normals_code(n: NormalMethod) -> u32 {
    match n {
        NormalMethod::Image => 0,
        NormalMethod::Gradient => 1,
    }
}

impl VariantKey {
    pub fn new(mode: Mode, filter: Filter, normals: NormalMethod, labels: bool) -> VariantKey {
        VariantKey {
            mode: mode_code(mode),
            filter: filter_code(filter),
            normals: normals_code(normals),
            labels: labels as u32,
        }
    }
}

/// The index in [`SHADER_VARIANTS`] of `stage` compiled for `key`.
pub fn variant_index(stage: usize, key: VariantKey) -> Option<usize> {
    let fits = |want: u32, have: u32| want == ANY || want == have;
    SHADER_VARIANTS.iter().position(|v| {
        v.stage == stage
            && fits(v.mode, key.mode)
            && fits(v.filter, key.filter)
            && fits(v.normals, key.normals)
            && fits(v.labels, key.labels)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const MODES: [Mode; 5] = [
        Mode::Step,
        Mode::Full,
        Mode::HitInterp,
        Mode::HitInterpEdges,
        Mode::Coarse3,
    ];

    #[test]
    fn every_frame_finds_its_variants() {
        for mode in MODES {
            for filter in [Filter::Tricubic, Filter::Trilinear] {
                for normals in [NormalMethod::Image, NormalMethod::Gradient] {
                    for labels in [false, true] {
                        let key = VariantKey::new(mode, filter, normals, labels);
                        assert!(variant_index(CAST, key).is_some(), "{key:?}");
                        assert!(variant_index(SHADE, key).is_some(), "{key:?}");
                        let interpolates = !matches!(mode, Mode::Full | Mode::Step);
                        assert_eq!(variant_index(FILL, key).is_some(), interpolates);
                        assert_eq!(variant_index(RECAST, key).is_some(), interpolates);
                    }
                }
            }
        }
    }

    #[test]
    fn variants_differ_by_their_constants() {
        // The shade stage with and without labels: the constant is written into the module
        // (naga keeps the branch; the driver's compiler removes the dead side).
        let key = VariantKey::new(Mode::Full, Filter::Tricubic, NormalMethod::Gradient, false);
        let with = VariantKey { labels: 1, ..key };
        let a = variant_index(SHADE, key).unwrap();
        let b = variant_index(SHADE, with).unwrap();
        assert_ne!(a, b);
        assert_ne!(SHADER_VARIANTS[a].spirv, SHADER_VARIANTS[b].spirv);
    }
}
