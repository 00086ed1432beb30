//! One source of truth for the math: every function of the shaders either has a CPU twin of
//! the same name (listed with the file that holds it, where the two run on the same cases,
//! and what differs on purpose) or is listed as GPU-only, with why.

/// The test kernels (not a stage: they bind their own group, so the binding table does
/// not list them).
const TWIN_KERNELS: &str = include_str!("../../shaders/twins.wgsl");

const SHADERS: [&str; 11] = {
    let s = super::shaders::SHADER_SOURCES;
    [
        s[0].1,
        s[1].1,
        s[2].1,
        s[3].1,
        s[4].1,
        s[5].1,
        s[6].1,
        s[7].1,
        s[8].1,
        s[9].1,
        TWIN_KERNELS,
    ]
};

/// Where a twin pair runs on the same cases: the test kernels of shaders/twins.wgsl
/// (`gpu::twin_kernels`), or whole frames compared with the CPU renderer (tests/gpu/,
/// tests/clipping.rs, tests/labels.rs).
const KERNEL: &str = "the twin kernel (gpu::twin_kernels)";
const FRAMES: &str = "whole frames against the CPU renderer";
const TRANSLUCENT: &str =
    "whole frames with translucent labels against the CPU compositor (tests/translucent.rs)";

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

const TWINS: [Twin; 33] = [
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
    Twin {
        name: "segment",
        cpu: include_str!("../cpu/pass1.rs"),
        run_by: FRAMES,
        differs: "",
    },
    Twin {
        name: "pixel_crossings",
        cpu: include_str!("../cpu/composite.rs"),
        run_by: TRANSLUCENT,
        differs: "the GPU casts one layer per dispatch and keeps each crossing in the pixel's list (keep_crossing); the CPU casts every layer of the ray, then sorts and cuts the list",
    },
    Twin {
        name: "index_at",
        cpu: include_str!("../cpu/composite.rs"),
        run_by: TRANSLUCENT,
        differs: "the GPU takes a point of the layer's index space (LayerParams' affine to the map), the CPU a world point",
    },
    Twin {
        name: "exit_is_interface",
        cpu: include_str!("../cpu/composite.rs"),
        run_by: TRANSLUCENT,
        differs: "",
    },
    Twin {
        name: "nearest_plane_normal",
        cpu: include_str!("../cpu/composite.rs"),
        run_by: TRANSLUCENT,
        differs: "",
    },
    Twin {
        name: "blend",
        cpu: include_str!("../cpu/composite.rs"),
        run_by: TRANSLUCENT,
        differs: "",
    },
];

/// Functions only the GPU has, and why.
const GPU_ONLY: [(&str, &str); 45] = [
    (
        "in_tile",
        "the tiles of a frame whose bricks go through the device pool (gpu::tiles); the CPU holds every brick",
    ),
    (
        "walk_start",
        "the brick-then-cell DDA; the CPU walks cells (traverse::CellWalk)",
    ),
    ("walk_mask", "the brick-then-cell DDA"),
    ("walk_exit", "the brick-then-cell DDA"),
    ("walk_advance", "the brick-then-cell DDA"),
    (
        "candidate_walk_start",
        "the brick-then-cell walk to candidate cells (the CPU's twin walks cells: traverse::CandidateWalk)",
    ),
    ("next_candidate", "the brick-then-cell walk to candidate cells"),
    ("leave_candidate", "the brick-then-cell walk to candidate cells"),
    (
        "keep_crossing",
        "insertion into a pixel's crossing list (the CPU sorts and cuts its list in pixel_crossings)",
    ),
    (
        "surface_crossing",
        "a loop body of pixel_crossings: a crossing's interface test, normal and shading",
    ),
    ("layer_list", "dispatch glue: a pixel's list in the band"),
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
        "brick layout access across the bindings (FieldBuffers' ValueParts; the twin kernel runs it with one and with four bindings)",
    ),
    (
        "brick_label",
        "brick layout access (CPU twin: LabelBricks::label_from_cell)",
    ),
    (
        "label_word",
        "label brick access across the bindings (FieldBuffers' parts; tests/gpu/bricks.rs label_bricks_beyond_one_binding_draw_the_same_frames checks the frames against one binding)",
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
    let tests = [
        include_str!("twin_kernels.rs"),
        include_str!("twin_kernels/stencil_reads.rs"),
    ]
    .concat();
    for t in TWINS.iter().filter(|t| t.run_by == KERNEL) {
        assert!(TWIN_KERNELS.contains(&format!("{}(", t.name)), "{}", t.name);
        assert!(tests.contains(&format!("{}(", t.name)), "{}", t.name);
    }
    assert!(TWINS.iter().filter(|t| t.run_by == KERNEL).count() >= 8);
    assert!(TWINS.iter().all(|t| !t.run_by.is_empty()));
}
