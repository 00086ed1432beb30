//! The compiled shader variants: build.rs compiles every stage once per combination of the
//! pipeline constants it uses (`MODE`, `FILTER`, `NORMALS`, `LABELS`, `BRICK_PARTS` in
//! shaders/common.wgsl), so that lavapipe, which runs both sides of a branch it cannot resolve
//! at compile time, runs only the paths a frame needs.

use crate::render::{Filter, Mode, NormalMethod};

/// The stages, in the order they run (build.rs's STAGES).
pub const STAGE_NAMES: [&str; 6] = [
    "pass 1 (cast)",
    "pass 2a (fill)",
    "pass 2b (re-cast)",
    "pass 2c (shade)",
    "pass 3 (translucent layers)",
    "pass 4 (blend)",
];
pub const CAST: usize = 0;
pub const FILL: usize = 1;
pub const RECAST: usize = 2;
pub const SHADE: usize = 3;
pub const LAYER: usize = 4;
pub const BLEND: usize = 5;

/// The storage buffers every stage binds, by binding number: `@group(0) @binding(N) var NAME`
/// in the WGSL (pinned by `bindings_match_the_wgsl` against naga's reading of the stages). The renderer writes its descriptors by
/// these names.
pub const BINDING_NAMES: [&str; 23] = [
    "P",
    "brick_table",
    "brick_values",
    "brick_cells",
    "hits",
    "points",
    "normals",
    "rgba",
    "counters",
    "recast_list",
    "recast_groups",
    "label_bricks",
    "palette",
    "brick_values_1",
    "brick_values_2",
    "brick_values_3",
    "label_bricks_1",
    "label_bricks_2",
    "label_bricks_3",
    "L",
    "layer_map",
    "layer_counts",
    "layer_entries",
];

/// The binding number of the buffer the WGSL calls `name`.
pub fn binding_of(name: &str) -> Option<u32> {
    BINDING_NAMES
        .iter()
        .position(|n| *n == name)
        .map(|i| i as u32)
}

/// The frame's counters, by index in the `counters` binding (`COUNTER_*` in the WGSL, pinned by
/// `codes_match_the_wgsl`): rays cast, interpolant evaluations, candidate cells, pixels the
/// fill pass left to the re-cast pass.
pub const COUNTER_RAYS: usize = 0;
pub const COUNTER_EVALUATIONS: usize = 1;
pub const COUNTER_CANDIDATES: usize = 2;
pub const COUNTER_RECASTS: usize = 3;
pub const COUNTERS: usize = COUNTER_RECASTS + 1;

/// In the table: the stage does not depend on that constant.
const ANY: u32 = u32::MAX;

/// One SPIR-V module: a stage compiled with these constant values.
pub struct ShaderVariant {
    pub stage: usize,
    pub mode: u32,
    pub filter: u32,
    pub normals: u32,
    pub labels: u32,
    pub brick_parts: u32,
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
    /// `BRICK_PARTS`: how many bindings the brick values are cut into (1 or
    /// [`MAX_BRICK_PARTS`]).
    pub brick_parts: u32,
}

/// The most bindings the brick values may be cut into (`brick_values`, `brick_values_1..3`).
pub const MAX_BRICK_PARTS: usize = 4;

/// The shader's MODE_* value of a mode (pinned by `codes_match_the_wgsl`, as are the filter and
/// normal codes).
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
    /// One binding of brick values; see [`VariantKey::brick_parts`].
    pub fn new(mode: Mode, filter: Filter, normals: NormalMethod, labels: bool) -> VariantKey {
        VariantKey {
            mode: mode_code(mode),
            filter: filter_code(filter),
            normals: normals_code(normals),
            labels: labels as u32,
            brick_parts: 1,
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
            && fits(v.brick_parts, key.brick_parts)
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
                        for brick_parts in [1, MAX_BRICK_PARTS as u32] {
                            let key = VariantKey {
                                brick_parts,
                                ..VariantKey::new(mode, filter, normals, labels)
                            };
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

/// Every shader file (the shared ones first, in build.rs's order, then the stages), for the
/// tests that pin the WGSL to the Rust side.
#[cfg(test)]
pub(super) const SHADER_SOURCES: [(&str, &str); 10] = [
    ("common", include_str!("../../shaders/common.wgsl")),
    ("interp", include_str!("../../shaders/interp.wgsl")),
    ("walk", include_str!("../../shaders/walk.wgsl")),
    ("surface", include_str!("../../shaders/surface.wgsl")),
    ("raycast", include_str!("../../shaders/raycast.wgsl")),
    ("fill", include_str!("../../shaders/fill.wgsl")),
    ("recast", include_str!("../../shaders/recast.wgsl")),
    ("shade", include_str!("../../shaders/shade.wgsl")),
    ("layer", include_str!("../../shaders/layer.wgsl")),
    ("blend", include_str!("../../shaders/blend.wgsl")),
];

#[cfg(test)]
mod bindings {
    use super::{binding_of, BINDING_NAMES};

    /// build.rs prepends the shared files in the order [`super::SHADER_SOURCES`] lists them.
    #[test]
    fn build_rs_shares_the_listed_files() {
        let shared: Vec<String> = super::SHADER_SOURCES[..4]
            .iter()
            .map(|(name, _)| format!("\"{name}\""))
            .collect();
        let line = format!("const SHARED: [&str; 4] = [{}];", shared.join(", "));
        assert!(include_str!("../../build.rs").contains(&line), "{line}");
    }

    /// The stages' bindings as naga reads them (build.rs) are [`BINDING_NAMES`], each at its
    /// index, all in group 0.
    #[test]
    fn bindings_match_the_wgsl() {
        let wgsl: Vec<(u32, u32, &str)> = super::interface::WGSL_BINDINGS.to_vec();
        let rust: Vec<(u32, u32, &str)> = BINDING_NAMES
            .iter()
            .enumerate()
            .map(|(b, &name)| (0, b as u32, name))
            .collect();
        assert_eq!(wgsl, rust);
        for &name in &BINDING_NAMES {
            assert_eq!(
                binding_of(name).map(|b| BINDING_NAMES[b as usize]),
                Some(name)
            );
        }
    }
}

/// The CPU–GPU interface as naga reads it from the stages (build.rs): the bindings and the
/// `Params` layout, which the tests pin the Rust side against.
#[cfg(test)]
pub(crate) mod interface {
    include!(concat!(env!("OUT_DIR"), "/shader_interface.rs"));
}

#[cfg(test)]
mod codes {
    use super::*;

    /// The value of `const NAME: TYPE = VALUE;` in common.wgsl (a `u` suffix dropped).
    fn wgsl_const<T: std::str::FromStr>(name: &str, ty: &str) -> T {
        let common = SHADER_SOURCES[0].1;
        let line = common
            .lines()
            .find(|l| l.starts_with(&format!("const {name}: {ty} = ")))
            .unwrap_or_else(|| panic!("no const {name}: {ty} in common.wgsl"));
        line.rsplit("= ")
            .next()
            .and_then(|v| v.trim_end_matches(';').trim_end_matches('u').parse().ok())
            .unwrap_or_else(|| panic!("{line}"))
    }

    fn wgsl_code(name: &str) -> u32 {
        wgsl_const(name, "u32")
    }

    /// The clipping caps' constants and the plane arrays' length agree with the render module.
    #[test]
    fn shared_constants_match() {
        assert_eq!(
            wgsl_const::<f64>("CAP_DEPTH", "f32"),
            crate::render::CAP_DEPTH
        );
        assert_eq!(
            wgsl_const::<f64>("CAP_TOLERANCE", "f32"),
            crate::render::CAP_TOLERANCE
        );
        assert!(SHADER_SOURCES[0].1.contains(&format!(
            "array<vec4<f32>, {}>",
            crate::render::MAX_CLIP_PLANES
        )));
        // The translucent labels' lists and the crossings of one layer on a ray.
        assert_eq!(
            wgsl_const::<usize>("LAYER_CROSSINGS", "u32"),
            crate::cpu::composite::LAYER_CROSSINGS
        );
        assert_eq!(
            wgsl_const::<usize>("LAYER_ENTRY_WORDS", "u32"),
            crate::gpu::renderer::LAYER_ENTRY_WORDS
        );
        assert_eq!(
            wgsl_const::<usize>("MAX_CROSSINGS", "u32"),
            crate::cpu::MAX_CROSSINGS
        );
    }

    /// Mode, filter and normal codes and the counters' indices, declared on both sides, agree;
    /// the shaders index the counters only by name.
    #[test]
    fn codes_match_the_wgsl() {
        let modes = [
            (Mode::Step, "MODE_STEP"),
            (Mode::Full, "MODE_FULL"),
            (Mode::HitInterp, "MODE_HIT_INTERP"),
            (Mode::HitInterpEdges, "MODE_HIT_INTERP_EDGES"),
            (Mode::Coarse3, "MODE_COARSE3"),
        ];
        for (m, name) in modes {
            assert_eq!(mode_code(m), wgsl_code(name), "{name}");
        }
        assert_eq!(filter_code(Filter::Tricubic), wgsl_code("FILTER_TRICUBIC"));
        assert_eq!(
            filter_code(Filter::Trilinear),
            wgsl_code("FILTER_TRILINEAR")
        );
        assert_eq!(
            normals_code(NormalMethod::Image),
            wgsl_code("NORMALS_IMAGE")
        );
        assert_eq!(
            normals_code(NormalMethod::Gradient),
            wgsl_code("NORMALS_GRADIENT")
        );
        let counters = [
            (COUNTER_RAYS, "COUNTER_RAYS"),
            (COUNTER_EVALUATIONS, "COUNTER_EVALUATIONS"),
            (COUNTER_CANDIDATES, "COUNTER_CANDIDATES"),
            (COUNTER_RECASTS, "COUNTER_RECASTS"),
        ];
        for (i, name) in counters {
            assert_eq!(i as u32, wgsl_code(name), "{name}");
            assert!(i < COUNTERS);
        }
        for (file, src) in SHADER_SOURCES {
            assert!(
                !src.contains("counters[0")
                    && !src.contains("counters[1")
                    && !src.contains("counters[2")
                    && !src.contains("counters[3"),
                "{file}.wgsl indexes the counters by number"
            );
        }
    }
}
