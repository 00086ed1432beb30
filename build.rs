//! Compiles each shader stage (the shared files of [`SHARED`], then shaders/STAGE.wgsl) to SPIR-V
//! with naga, once per combination of the pipeline constants the stage depends on (`override
//! MODE`, `FILTER`, `NORMALS`, `LABELS`, `BRICK_PARTS` in common.wgsl), and writes the table of
//! variants that src/gpu/shaders.rs includes; also the CPU–GPU interface as naga reads it
//! (`shader_interface.rs`: the bindings and the `Params` layout, which src/gpu's tests pin the
//! Rust side against) and the test kernels of shaders/twins.wgsl (`twins.spv`). A shader error
//! fails the build with naga's message.
//!
//! Why variants and not one module with runtime flags: lavapipe (Mesa 22.3) runs both sides of
//! every branch whose condition is not a compile-time constant, masking the lanes, so an unused
//! path (labels, the other mode's fill) costs as much as a used one. With the choice made a
//! constant, the driver's compiler drops the dead paths.

use std::fmt::Write as _;
use std::path::Path;

/// The files every stage is prepended with, in this order (src/gpu/shaders.rs lists the same).
const SHARED: [&str; 4] = ["common", "interp", "walk", "surface"];

/// Stage, and the values of each pipeline constant it is compiled for (empty: not used).
struct Stage {
    name: &'static str,
    modes: &'static [u32],
    filters: &'static [u32],
    normals: &'static [u32],
    labels: &'static [u32],
    /// `BRICK_PARTS`: 1, or 4 for fields whose brick values outgrow one binding.
    brick_parts: &'static [u32],
}

/// The pipeline constants, in the order of [`Stage`]'s lists and of the table's columns, with
/// the letter that names their value in a variant's file name.
const CONSTANTS: [(&str, &str); 5] = [
    ("MODE", "m"),
    ("FILTER", "f"),
    ("NORMALS", "n"),
    ("LABELS", "l"),
    ("BRICK_PARTS", "b"),
];

/// Every combination of the stage's constant values (`None`: the stage does not use it).
fn combinations(stage: &Stage) -> Vec<[Option<u32>; 5]> {
    let lists = [
        stage.modes,
        stage.filters,
        stage.normals,
        stage.labels,
        stage.brick_parts,
    ];
    let mut out = vec![[None; 5]];
    for (c, list) in lists.iter().enumerate() {
        out = out
            .into_iter()
            .flat_map(|combo| {
                values(list).into_iter().map(move |v| {
                    let mut next = combo;
                    next[c] = v;
                    next
                })
            })
            .collect();
    }
    out
}

/// The modes that interpolate (hit-interp, hit-interp-edges, coarse3) are the only ones that
/// run the fill and re-cast passes.
const STAGES: [Stage; 6] = [
    Stage {
        name: "raycast",
        modes: &[0, 1, 2, 3, 4],
        filters: &[0, 1],
        normals: &[],
        labels: &[],
        brick_parts: &[1, 4],
    },
    Stage {
        name: "fill",
        modes: &[2, 3, 4],
        filters: &[],
        normals: &[],
        labels: &[],
        brick_parts: &[],
    },
    Stage {
        name: "recast",
        modes: &[2, 3, 4],
        filters: &[0, 1],
        normals: &[],
        labels: &[],
        brick_parts: &[1, 4],
    },
    Stage {
        name: "shade",
        modes: &[],
        filters: &[0, 1],
        normals: &[0, 1],
        labels: &[0, 1],
        brick_parts: &[1, 4],
    },
    Stage {
        name: "layer",
        modes: &[],
        filters: &[0, 1],
        normals: &[],
        labels: &[],
        brick_parts: &[1, 4],
    },
    Stage {
        name: "blend",
        modes: &[],
        filters: &[],
        normals: &[],
        labels: &[],
        brick_parts: &[],
    },
];

/// `u32::MAX` in the table: the stage does not depend on that constant.
const ANY: u32 = u32::MAX;

fn values(v: &'static [u32]) -> Vec<Option<u32>> {
    if v.is_empty() {
        vec![None]
    } else {
        v.iter().map(|&x| Some(x)).collect()
    }
}

fn main() {
    // `TRICAST_SKIP_GPU=1` when the tests are built marks the tests that need a Vulkan device or
    // a display `#[ignore]`d (cfg `skip_gpu`), so the summary counts them as ignored, not passed.
    println!("cargo:rustc-check-cfg=cfg(skip_gpu)");
    println!("cargo:rerun-if-env-changed=TRICAST_SKIP_GPU");
    if std::env::var("TRICAST_SKIP_GPU").as_deref() == Ok("1") {
        println!("cargo:rustc-cfg=skip_gpu");
    }
    let out = std::env::var("OUT_DIR").expect("OUT_DIR");
    let mut common = String::new();
    let mut parts = Vec::new();
    for name in SHARED {
        let path = format!("shaders/{name}.wgsl");
        println!("cargo:rerun-if-changed={path}");
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("read {path}: {e}"));
        parts.push(format!("{path} from line {}", common.lines().count() + 1));
        common += &text;
        common += "\n";
    }
    let mut table = String::from("&[\n");
    let mut interface = Interface::default();
    for (index, stage) in STAGES.iter().enumerate() {
        let path = format!("shaders/{}.wgsl", stage.name);
        println!("cargo:rerun-if-changed={path}");
        let source = common.clone() + "\n" + &std::fs::read_to_string(&path).expect("read shader");
        // Messages give lines of the concatenation; say where the stage's own lines begin.
        let label = format!(
            "the shared shaders + {path} ({}; {path} from line {})",
            parts.join(", "),
            common.lines().count() + 1
        );
        let module = match naga::front::wgsl::parse_str(&source) {
            Ok(m) => m,
            Err(e) => panic!("\n{}", e.emit_to_string_with_path(&source, &label)),
        };
        let info = match naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        )
        .validate(&module)
        {
            Ok(i) => i,
            Err(e) => panic!("\n{}", e.emit_to_string_with_path(&source, &label)),
        };
        interface.read(&module);
        for combo in combinations(stage) {
            let mut constants = naga::back::PipelineConstants::default();
            let mut file = stage.name.to_string();
            for ((name, suffix), value) in CONSTANTS.iter().zip(combo) {
                if let Some(v) = value {
                    constants.insert(name.to_string(), v as f64);
                    write!(file, "-{suffix}{v}").unwrap();
                }
            }
            let (module, info) = naga::back::pipeline_constants::process_overrides(
                &module,
                &info,
                Some((naga::ShaderStage::Compute, "main")),
                &constants,
            )
            .unwrap_or_else(|e| panic!("{label} ({file}): pipeline constants: {e}"));
            let options = naga::back::spv::Options {
                lang_version: (1, 1),
                // Our loops all have small static bounds or explicit guards; naga's
                // extra loop counters would keep the driver from unrolling them.
                force_loop_bounding: false,
                ..Default::default()
            };
            let pipeline = naga::back::spv::PipelineOptions {
                shader_stage: naga::ShaderStage::Compute,
                entry_point: "main".into(),
            };
            let words = naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline))
                .unwrap_or_else(|e| panic!("{file}: SPIR-V output failed: {e}"));
            let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
            std::fs::write(Path::new(&out).join(format!("{file}.spv")), bytes).expect("write spv");
            writeln!(
                table,
                "    ShaderVariant {{ stage: {index}, mode: {}, filter: {}, normals: {}, labels: {}, \
                 brick_parts: {}, spirv: include_bytes!(concat!(env!(\"OUT_DIR\"), \"/{file}.spv\")) }},",
                combo[0].unwrap_or(ANY),
                combo[1].unwrap_or(ANY),
                combo[2].unwrap_or(ANY),
                combo[3].unwrap_or(ANY),
                combo[4].unwrap_or(ANY),
            )
            .unwrap();
        }
    }
    table.push_str("]\n");
    std::fs::write(Path::new(&out).join("shader_variants.rs"), table).expect("write table");
    std::fs::write(
        Path::new(&out).join("shader_interface.rs"),
        interface.rust(),
    )
    .expect("write the interface");
    compile_twin_kernels(&common, &out);
}

/// The CPU–GPU interface as naga reads it from the stages, for src/gpu to pin its own side
/// against: every resource binding (group, binding, name), and the members of each parameter
/// struct ([`PARAM_STRUCTS`]) with their byte offsets and its size.
#[derive(Default)]
struct Interface {
    bindings: std::collections::BTreeSet<(u32, u32, String)>,
    structs: std::collections::BTreeMap<&'static str, StructLayout>,
}

/// A struct's members with their byte offsets, and its size.
type StructLayout = (Vec<(String, u32)>, u32);

/// The WGSL structs whose layout src/gpu/params.rs mirrors, and the prefix of the Rust
/// constants that describe each.
const PARAM_STRUCTS: [(&str, &str); 2] = [
    ("Params", "WGSL_PARAMS"),
    ("LayerParams", "WGSL_LAYER_PARAMS"),
];

impl Interface {
    fn read(&mut self, module: &naga::Module) {
        for (_, var) in module.global_variables.iter() {
            if let (Some(b), Some(name)) = (&var.binding, &var.name) {
                self.bindings.insert((b.group, b.binding, name.clone()));
            }
        }
        for (_, ty) in module.types.iter() {
            let Some(&(name, _)) = PARAM_STRUCTS
                .iter()
                .find(|(n, _)| ty.name.as_deref() == Some(*n))
            else {
                continue;
            };
            if let naga::TypeInner::Struct { members, span } = &ty.inner {
                let members = members
                    .iter()
                    .map(|m| (m.name.clone().unwrap_or_default(), m.offset))
                    .collect();
                let layout = (members, *span);
                assert!(
                    self.structs.get(name).is_none_or(|p| *p == layout),
                    "the stages disagree on {name}"
                );
                self.structs.insert(name, layout);
            }
        }
    }

    fn rust(&self) -> String {
        let mut out = String::from(
            "/// Every resource binding of the stages: (group, binding, name), from naga.\n\
             pub const WGSL_BINDINGS: &[(u32, u32, &str)] = &[\n",
        );
        for (g, b, name) in &self.bindings {
            writeln!(out, "    ({g}, {b}, {name:?}),").unwrap();
        }
        out.push_str("];\n");
        for (name, prefix) in PARAM_STRUCTS {
            let (members, span) = self
                .structs
                .get(name)
                .unwrap_or_else(|| panic!("no {name} struct"));
            writeln!(
                out,
                "/// The members of the WGSL `{name}` and their byte offsets, from naga.\n\
                 pub const {prefix}_MEMBERS: &[(&str, u32)] = &["
            )
            .unwrap();
            for (member, offset) in members {
                writeln!(out, "    ({member:?}, {offset}),").unwrap();
            }
            writeln!(
                out,
                "];\n/// The WGSL `{name}`'s size in bytes.\npub const {prefix}_SIZE: u32 = {span};"
            )
            .unwrap();
        }
        out
    }
}

/// shaders/twins.wgsl (the test kernels of src/gpu/twin_kernels.rs) after the shared files, every
/// entry point in one module: with the pipeline constants' defaults (`twins.spv`), and with the
/// brick values cut into four bindings (`twins_parts4.spv`, `BRICK_PARTS` = 4).
fn compile_twin_kernels(common: &str, out: &str) {
    let path = "shaders/twins.wgsl";
    println!("cargo:rerun-if-changed={path}");
    let source = common.to_string() + "\n" + &std::fs::read_to_string(path).expect("read twins");
    let label = format!("the shared shaders + {path}");
    let module = naga::front::wgsl::parse_str(&source)
        .unwrap_or_else(|e| panic!("\n{}", e.emit_to_string_with_path(&source, &label)));
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .unwrap_or_else(|e| panic!("\n{}", e.emit_to_string_with_path(&source, &label)));
    for (file, constants) in [
        ("twins.spv", naga::back::PipelineConstants::default()),
        (
            "twins_parts4.spv",
            naga::back::PipelineConstants::from([("BRICK_PARTS".to_string(), 4.0)]),
        ),
    ] {
        let (module, info) =
            naga::back::pipeline_constants::process_overrides(&module, &info, None, &constants)
                .unwrap_or_else(|e| panic!("{label}: pipeline constants: {e}"));
        let options = naga::back::spv::Options {
            lang_version: (1, 1),
            force_loop_bounding: false,
            ..Default::default()
        };
        let words = naga::back::spv::write_vec(&module, &info, &options, None)
            .unwrap_or_else(|e| panic!("{label}: SPIR-V output failed: {e}"));
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        std::fs::write(Path::new(out).join(file), bytes).expect("write the test kernels");
    }
}
