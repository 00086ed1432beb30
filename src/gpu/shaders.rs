//! The compiled shader variants: build.rs compiles every stage once per combination of the
//! pipeline constants it uses (`MODE`, `FILTER`, `NORMALS`, `LABELS`, `BRICK_PARTS` in
//! shaders/common.wgsl), so that lavapipe, which runs both sides of a branch it cannot resolve
//! at compile time, runs only the paths a frame needs.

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

/// The storage buffers every stage binds, by binding number: `@group(0) @binding(N) var NAME`
/// in the WGSL (pinned by `bindings_match_the_wgsl` against naga's reading of the stages). The renderer writes its descriptors by
/// these names.
pub const BINDING_NAMES: [&str; 16] = [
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
const SHADER_SOURCES: [(&str, &str); 7] = [
    ("common", include_str!("../../shaders/common.wgsl")),
    ("interp", include_str!("../../shaders/interp.wgsl")),
    ("walk", include_str!("../../shaders/walk.wgsl")),
    ("raycast", include_str!("../../shaders/raycast.wgsl")),
    ("fill", include_str!("../../shaders/fill.wgsl")),
    ("recast", include_str!("../../shaders/recast.wgsl")),
    ("shade", include_str!("../../shaders/shade.wgsl")),
];

#[cfg(test)]
mod bindings {
    use super::{binding_of, BINDING_NAMES};

    /// build.rs prepends the shared files in the order [`super::SHADER_SOURCES`] lists them.
    #[test]
    fn build_rs_shares_the_listed_files() {
        let shared: Vec<String> = super::SHADER_SOURCES[..3]
            .iter()
            .map(|(name, _)| format!("\"{name}\""))
            .collect();
        let line = format!("const SHARED: [&str; 3] = [{}];", shared.join(", "));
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
mod twins {
    //! One source of truth for the math: every function of the shaders either has a CPU twin of
    //! the same name (listed with the file that holds it, where the two run on the same cases,
    //! and what differs on purpose) or is listed as GPU-only, with why.

    /// The test kernels (not a stage: they bind their own group, so the binding table does
    /// not list them).
    const TWIN_KERNELS: &str = include_str!("../../shaders/twins.wgsl");

    const SHADERS: [&str; 8] = {
        let s = super::SHADER_SOURCES;
        [
            s[0].1,
            s[1].1,
            s[2].1,
            s[3].1,
            s[4].1,
            s[5].1,
            s[6].1,
            TWIN_KERNELS,
        ]
    };

    /// Where a twin pair runs on the same cases: the test kernels of shaders/twins.wgsl
    /// (`gpu::twin_kernels`), or whole frames compared with the CPU renderer (tests/gpu.rs,
    /// tests/clipping.rs, tests/labels.rs).
    const KERNEL: &str = "the twin kernel (gpu::twin_kernels)";
    const FRAMES: &str = "whole frames against the CPU renderer";

    /// A shader function with a CPU twin of the same name.
    struct Twin {
        name: &'static str,
        /// The Rust source that holds the twin.
        cpu: &'static str,
        /// Where both run on the same cases.
        run_by: &'static str,
        /// What differs on purpose besides the precision (single on the GPU, double on the
        /// CPU); empty when nothing does.
        #[expect(
            dead_code,
            reason = "a record for people; the tests' tolerances follow it"
        )]
        differs: &'static str,
    }

    const TWINS: [Twin; 27] = [
        Twin {
            name: "clip_interval",
            cpu: include_str!("../render/clip.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "cap_plane",
            cpu: include_str!("../render/clip.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "axis_weights",
            cpu: include_str!("../interp/ray_poly.rs"),
            run_by: "the twin kernel, inside ray_polynomial and interp_gradient",
            differs: "",
        },
        Twin {
            name: "ray_polynomial",
            cpu: include_str!("../interp/ray_poly.rs"),
            run_by: KERNEL,
            differs: "",
        },
        Twin {
            name: "poly_value_slope",
            cpu: include_str!("../interp/ray_poly.rs"),
            run_by: KERNEL,
            differs: "",
        },
        Twin {
            name: "cell_samples",
            cpu: include_str!("../field/gpu_layout/mod.rs"),
            run_by: KERNEL,
            differs: "",
        },
        Twin {
            name: "cell_dims",
            cpu: include_str!("../field/mod.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "interp_gradient",
            cpu: include_str!("../cpu/pass1.rs"),
            run_by: KERNEL,
            differs: "",
        },
        Twin {
            name: "cast_ray",
            cpu: include_str!("../cpu/pass1.rs"),
            run_by: FRAMES,
            differs: "walks bricks, then cells (the CPU walks the candidate cells)",
        },
        Twin {
            name: "start_sign",
            cpu: include_str!("../cpu/pass1.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "step_cell",
            cpu: include_str!("../cpu/pass1.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "newton_bracketed",
            cpu: include_str!("../cpu/roots.rs"),
            run_by: KERNEL,
            differs: "in s ∈ [0, 1] with its tolerance fixed at 1e-6 (the CPU's is an argument: 1e-6 of the ray's length in t); at most 40 iterations, not 64; no neighbouring ray's guess",
        },
        Twin {
            name: "golden_section_min",
            cpu: include_str!("../cpu/roots.rs"),
            run_by: KERNEL,
            differs: "on [0, 1] with its tolerance fixed at 1e-4 (the CPU's: an interval and a tolerance); at most 40 iterations, not 80 (19 reach 1e-4)",
        },
        Twin {
            name: "root_in_cell",
            cpu: include_str!("../cpu/roots.rs"),
            run_by: KERNEL,
            differs: "on the cell's ray polynomial in s ∈ [0, 1] (the CPU's: closures in t over any interval)",
        },
        Twin {
            name: "clip_to_box",
            cpu: include_str!("../cpu/traverse.rs"),
            run_by: KERNEL,
            differs: "the box's near corner fixed at 0; a miss is t0 > t1, not None",
        },
        Twin {
            name: "is_candidate",
            cpu: include_str!("../cpu/traverse.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "ray_dir",
            cpu: include_str!("../render/camera.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "block_centre",
            cpu: include_str!("../cpu/pass2.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "world_point",
            cpu: include_str!("../cpu/pass2.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "footprint",
            cpu: include_str!("../cpu/pass2.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "catmull_rom",
            cpu: include_str!("../cpu/pass2.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "checker_interpolate",
            cpu: include_str!("../cpu/pass2.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "coarse_interpolate",
            cpu: include_str!("../cpu/pass2.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "image_space_normal",
            cpu: include_str!("../cpu/pass2.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "gradient_normal",
            cpu: include_str!("../cpu/pass2.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "hit_label",
            cpu: include_str!("../cpu/pass2.rs"),
            run_by: FRAMES,
            differs: "",
        },
        Twin {
            name: "shade",
            cpu: include_str!("../render/shading.rs"),
            run_by: FRAMES,
            differs: "",
        },
    ];

    /// Functions only the GPU has, and why.
    const GPU_ONLY: [(&str, &str); 37] = [
        (
            "walk_start",
            "the brick-then-cell DDA; the CPU walks cells (traverse::CellWalk)",
        ),
        ("walk_mask", "the brick-then-cell DDA"),
        ("walk_exit", "the brick-then-cell DDA"),
        ("walk_advance", "the brick-then-cell DDA"),
        (
            "brick_slot",
            "brick layout access; the CPU reads the dense field",
        ),
        (
            "brick_value",
            "brick layout access (the twin kernel checks it against cell_samples' CPU twin)",
        ),
        (
            "brick_word",
            "brick layout access across the bindings (FieldBuffers' ValueParts)",
        ),
        (
            "brick_label",
            "brick layout access (CPU twin: LabelBricks::label_from_cell)",
        ),
        ("row_start", "brick layout access"),
        ("stencil_row", "half-float unpacking of a stored row"),
        (
            "row_cubic",
            "a loop body of ray_polynomial, written out for lavapipe",
        ),
        ("add_cubic_product", "a loop body of ray_polynomial"),
        ("add_sextic_product", "a loop body of ray_polynomial"),
        ("plane_polynomial", "a loop body of ray_polynomial"),
        ("scaled_poly", "the sign product of the case analysis"),
        ("plane_gradient", "a loop body of interp_gradient"),
        (
            "neighbour_point",
            "a neighbour read (fill and image normals)",
        ),
        ("hit_distance", "a loop body of checker_interpolate"),
        ("centre_point", "a loop body of coarse_interpolate"),
        ("continuous", "a loop body of coarse_interpolate"),
        ("continuous_line", "a loop body of coarse_interpolate"),
        ("weighted_row", "a loop body of coarse_interpolate"),
        ("neighbour_offset", "a loop body of image_space_normal"),
        ("corner_normal", "a loop body of image_space_normal"),
        (
            "hit_gradient",
            "the gradient shared by gradient_normal and hit_label",
        ),
        ("to_index_point", "world → index (the CPU uses the DMat4)"),
        ("to_index_vector", "world → index (the CPU uses the DMat4)"),
        ("cast_pixel", "dispatch glue: a pixel's ray"),
        (
            "cast_and_store",
            "dispatch glue: a pixel's ray into the buffers",
        ),
        ("pack_colour", "RGBA8 packing (the CPU frame holds [u8; 4])"),
        ("main", "a stage's entry point"),
        ("poly_twins", "a test kernel's entry point"),
        ("box_twins", "a test kernel's entry point"),
        ("cell_twins", "a test kernel's entry point"),
        ("case_samples", "test kernel input"),
        ("case_vec3", "test kernel input"),
        ("put_vec4", "test kernel output"),
    ];

    fn wgsl_functions() -> Vec<String> {
        let mut names: Vec<String> = SHADERS
            .iter()
            .flat_map(|src| src.lines())
            .filter_map(|l| l.strip_prefix("fn "))
            .filter_map(|rest| rest.split('(').next())
            .map(str::to_string)
            .collect();
        names.sort();
        names.dedup();
        names
    }

    #[test]
    fn every_shader_function_has_a_cpu_twin_or_a_reason() {
        let names = wgsl_functions();
        assert!(names.len() > 40, "{names:?}");
        for name in &names {
            let twin = TWINS.iter().find(|t| t.name == name);
            let gpu_only = GPU_ONLY.iter().any(|(n, _)| n == name);
            assert!(
                twin.is_some() != gpu_only,
                "shader function {name}: list it once, as a twin or as GPU-only"
            );
            if let Some(t) = twin {
                let found = t.cpu.lines().any(|l| {
                    let l = l.trim_start();
                    let l = l.strip_prefix("pub ").unwrap_or(l);
                    let l = l.strip_prefix("pub(crate) ").unwrap_or(l);
                    l.starts_with(&format!("fn {name}(")) || l.starts_with(&format!("fn {name}<"))
                });
                assert!(found, "{name}: no `fn {name}` in its CPU twin's file");
            }
        }
        let listed = TWINS
            .iter()
            .map(|t| t.name)
            .chain(GPU_ONLY.iter().map(|(n, _)| *n));
        for n in listed {
            assert!(
                names.iter().any(|x| x == n),
                "{n} is listed but no shader has it"
            );
        }
    }

    /// A twin said to run in the test kernels is called there, and the kernels' test calls its
    /// CPU twin.
    #[test]
    fn the_kernel_twins_are_run_on_both_sides() {
        let tests = include_str!("twin_kernels.rs");
        for t in TWINS.iter().filter(|t| t.run_by == KERNEL) {
            assert!(TWIN_KERNELS.contains(&format!("{}(", t.name)), "{}", t.name);
            assert!(tests.contains(&format!("{}(", t.name)), "{}", t.name);
        }
        assert!(TWINS.iter().filter(|t| t.run_by == KERNEL).count() >= 8);
        assert!(TWINS.iter().all(|t| !t.run_by.is_empty()));
    }

    #[test]
    fn shared_constants_match() {
        let common = SHADERS[0];
        let value = |name: &str| -> f64 {
            let line = common
                .lines()
                .find(|l| l.starts_with(&format!("const {name}: f32 = ")))
                .unwrap_or_else(|| panic!("no const {name} in common.wgsl"));
            line.rsplit("= ")
                .next()
                .and_then(|v| v.trim_end_matches(';').parse().ok())
                .unwrap_or_else(|| panic!("{line}"))
        };
        assert_eq!(value("CAP_DEPTH"), crate::render::CAP_DEPTH);
        assert_eq!(value("CAP_TOLERANCE"), crate::render::CAP_TOLERANCE);
        assert!(common.contains(&format!(
            "array<vec4<f32>, {}>",
            crate::render::MAX_CLIP_PLANES
        )));
    }
}

#[cfg(test)]
mod codes {
    use super::*;

    /// The value of `const NAME: u32 = Nu;` in common.wgsl.
    fn wgsl_code(name: &str) -> u32 {
        let common = SHADER_SOURCES[0].1;
        let line = common
            .lines()
            .find(|l| l.starts_with(&format!("const {name}: u32 = ")))
            .unwrap_or_else(|| panic!("no const {name} in common.wgsl"));
        line.rsplit("= ")
            .next()
            .and_then(|v| v.trim_end_matches("u;").parse().ok())
            .unwrap_or_else(|| panic!("{line}"))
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
