//! Parses and validates every compute shader with naga (the same version as
//! wgpu's) so that a shader error is a compile error with a readable message,
//! not a panic when the pipeline is created.
//!
//! A stage's WGSL is `shaders/layout.wgsl` followed by `shaders/<stage>.wgsl`
//! (that is how `src/gpu/shaders.rs` assembles it), so that concatenation is
//! what gets validated.

#[cfg(feature = "gpu")]
use std::fs;
#[cfg(feature = "gpu")]
use std::path::Path;

#[cfg(not(feature = "gpu"))]
fn main() {}

#[cfg(feature = "gpu")]
fn main() {
    println!("cargo:rerun-if-changed=shaders");
    println!("cargo:rerun-if-changed=build.rs");
    let dir = Path::new("shaders");
    let layout = fs::read_to_string(dir.join("layout.wgsl"))
        .unwrap_or_else(|e| panic!("shaders/layout.wgsl: {e}"));
    let mut stages: Vec<_> = fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("shaders/: {e}"))
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "wgsl"))
        .filter(|p| p.file_name().is_some_and(|n| n != "layout.wgsl"))
        .collect();
    stages.sort();
    let mut errors = Vec::new();
    for path in &stages {
        println!("cargo:rerun-if-changed={}", path.display());
        let stage = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let source = format!("{layout}{stage}");
        let name = format!("shaders/layout.wgsl + {}", path.display());
        let module = match naga::front::wgsl::parse_str(&source) {
            Ok(m) => m,
            Err(e) => {
                errors.push(e.emit_to_string_with_path(&source, &name));
                continue;
            }
        };
        if module.entry_points.is_empty() {
            errors.push(format!("{name}: no entry point"));
        }
        let mut validator = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::default(),
        );
        if let Err(e) = validator.validate(&module) {
            errors.push(e.emit_to_string_with_path(&source, &name));
        }
    }
    if !errors.is_empty() {
        panic!("invalid WGSL:\n{}", errors.join("\n"));
    }
}
