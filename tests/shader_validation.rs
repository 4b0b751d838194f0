//! Every shader of `shaders/`, as the crate assembles it, is parsed and validated by naga; all
//! failures are reported together.

use permap::testkit::shaders::{Module, Profiles, SceneArrays, common_source};

fn validate(name: &str, source: &str) -> Result<naga::Module, String> {
    let module =
        naga::front::wgsl::parse_str(source).map_err(|e| format!("{name}: parse error:\n{}", e.emit_to_string(source)))?;
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
        .validate(&module)
        .map_err(|e| format!("{name}: validation error:\n{}", e.emit_to_string(source)))?;
    Ok(module)
}

#[test]
fn every_shader_parses_and_validates() {
    let mut failures = Vec::new();
    let mut sources: Vec<(String, String)> = Module::ALL.iter().map(|m| (m.file_name().to_string(), m.source())).collect();
    // Every variant of each kernel: paper profiles only or both, 2D or 3D.
    for m in Module::ALL {
        for (profiles, dims) in [(Profiles::Paper, 2), (Profiles::Paper, 3), (Profiles::Smooth, 2), (Profiles::Smooth, 3)] {
            let name = format!("{} ({profiles:?} profiles, {dims}D)", m.file_name());
            sources.push((name, m.source_with(SceneArrays::Storage, profiles, dims)));
        }
    }
    sources.push(("common.wgsl".into(), common_source()));
    for (name, source) in &sources {
        if let Err(e) = validate(name, source) {
            failures.push(e);
        }
    }
    assert!(failures.is_empty(), "{} shader(s) failed:\n{}", failures.len(), failures.join("\n\n"));
}

#[test]
fn every_module_defines_its_entry_points() {
    let mut failures = Vec::new();
    for m in Module::ALL {
        let module = validate(m.file_name(), &m.source()).unwrap_or_else(|e| panic!("{e}"));
        let names: Vec<&str> = module.entry_points.iter().map(|e| e.name.as_str()).collect();
        for want in m.entry_points() {
            if !names.contains(want) {
                failures.push(format!("{}: entry point {want} missing (found {names:?})", m.file_name()));
            }
        }
        for ep in &module.entry_points {
            if ep.stage == naga::ShaderStage::Compute && ep.workgroup_size[0] == 0 {
                failures.push(format!("{}: {} has no workgroup size", m.file_name(), ep.name));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn constants_are_injected_from_rust() {
    // The workgroup sizes naga sees are the Rust constants (one source of truth).
    let module = validate("psi_grid.wgsl", &Module::PsiGrid.source()).unwrap();
    let ep = module.entry_points.iter().find(|e| e.name == "psi_grid").unwrap();
    assert_eq!(ep.workgroup_size, [permap::testkit::layout::WORKGROUP_SIZE, 1, 1]);
    let module = validate("utility.wgsl", &Module::Utility.source()).unwrap();
    let ep = module.entry_points.iter().find(|e| e.name == "argmax_reduce").unwrap();
    assert_eq!(ep.workgroup_size, [permap::testkit::layout::REDUCE_SIZE, 1, 1]);
    // A shader file never hard-codes what the constants define.
    for (name, text) in [
        ("common.wgsl", permap::testkit::shaders::COMMON),
        ("psi_grid.wgsl", permap::testkit::shaders::PSI_GRID),
        ("psi_candidates.wgsl", permap::testkit::shaders::PSI_CANDIDATES),
        ("utility.wgsl", permap::testkit::shaders::UTILITY),
    ] {
        for c in ["const WORKGROUP_SIZE", "const REDUCE_SIZE", "const FOLD_THRESHOLD", "const REDUNDANCY_CUTOFF"] {
            assert!(!text.contains(c), "{name} defines {c} itself; it must come from src/eval/layout.rs");
        }
    }
}
