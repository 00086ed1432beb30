//! Compiles each shader stage (shaders/common.wgsl + shaders/STAGE.wgsl) to SPIR-V with naga.
//! A shader error fails the build with naga's message.

use std::path::Path;

const STAGES: [&str; 4] = ["raycast", "fill", "recast", "shade"];

fn main() {
    let out = std::env::var("OUT_DIR").expect("OUT_DIR");
    println!("cargo:rerun-if-changed=shaders/common.wgsl");
    let common = std::fs::read_to_string("shaders/common.wgsl").expect("read shaders/common.wgsl");
    for stage in STAGES {
        let path = format!("shaders/{stage}.wgsl");
        println!("cargo:rerun-if-changed={path}");
        let source = common.clone() + "\n" + &std::fs::read_to_string(&path).expect("read shader");
        // Messages give lines of the concatenation; say where the stage's own lines begin.
        let label = format!(
            "shaders/common.wgsl + {path} (lines after {} are {path})",
            common.lines().count() + 1
        );
        let path = label;
        let module = match naga::front::wgsl::parse_str(&source) {
            Ok(m) => m,
            Err(e) => panic!("\n{}", e.emit_to_string_with_path(&source, &path)),
        };
        let info = match naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        )
        .validate(&module)
        {
            Ok(i) => i,
            Err(e) => panic!("\n{}", e.emit_to_string_with_path(&source, &path)),
        };
        let options = naga::back::spv::Options {
            lang_version: (1, 1),
            // Our loops all have small static bounds or explicit guards; naga's extra loop
            // counters would keep the driver from unrolling them.
            force_loop_bounding: false,
            ..Default::default()
        };
        let pipeline = naga::back::spv::PipelineOptions {
            shader_stage: naga::ShaderStage::Compute,
            entry_point: "main".into(),
        };
        let words = naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline))
            .unwrap_or_else(|e| panic!("{path}: SPIR-V output failed: {e}"));
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        std::fs::write(Path::new(&out).join(format!("{stage}.spv")), bytes).expect("write spv");
    }
}
