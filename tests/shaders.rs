//! Every WGSL shader in `shaders/` parses and validates with naga, with no device: the copy
//! and force-reduction kernels as they stand, the kernel templates with every generated
//! header variant (precision × collision × rheology × walls × solids × discs, all 144 of them),
//! and the rasteriser (shaders/cover.wgsl) with every variant (precision × ε method × walls ×
//! solids). A new file in `shaders/` without a generator here fails the test, so no shader
//! ships unvalidated. f32 variants validate without the f64 capability (they run on adapters
//! without SHADER_F64) and f64 variants do compute in f64. Each module has the compute entry
//! points the solver binds, with the workgroup size its dispatch assumes. The validator itself
//! is shown to reject broken shaders, so a pass means something.

use rockflow::gpu::shadergen::{
    all_cover_variants, all_variants, cover_source, guard_source, reduce_source, step_source,
    ShaderVariant, COPY_SHADER, LBM_STEP, WORKGROUP_X,
};

fn try_validate(source: &str, caps: naga::valid::Capabilities) -> Result<naga::Module, String> {
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| format!("parse error:\n{}", e.emit_to_string(source)))?;
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), caps)
        .validate(&module)
        .map_err(|e| format!("validation error:\n{}", e.emit_to_string(source)))?;
    Ok(module)
}

/// Validates with the capabilities the solver asks the device for: f64 only for f64 kernels.
fn validate(name: &str, source: &str, f64: bool) -> naga::Module {
    let mut caps = naga::valid::Capabilities::all();
    if !f64 {
        caps.remove(naga::valid::Capabilities::FLOAT64);
    }
    try_validate(source, caps).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// The module has a compute entry point `entry` of workgroup size [x, 1, 1].
fn assert_entry(name: &str, module: &naga::Module, entry: &str, x: u32) {
    let ep = module
        .entry_points
        .iter()
        .find(|e| e.name == entry)
        .unwrap_or_else(|| panic!("{name}: no entry point `{entry}` (the solver binds it)"));
    assert_eq!(ep.stage, naga::ShaderStage::Compute, "{name}: {entry}");
    assert_eq!(
        ep.workgroup_size,
        [x, 1, 1],
        "{name}: {entry} workgroup size"
    );
}

/// Whether the module declares any 64-bit float type.
fn uses_f64(module: &naga::Module) -> bool {
    module.types.iter().any(|(_, t)| {
        matches!(t.inner,
            naga::TypeInner::Scalar(s) | naga::TypeInner::Vector { scalar: s, .. }
                if s.kind == naga::ScalarKind::Float && s.width == 8)
    })
}

fn check_variant(name: &str, source: &str, v: &ShaderVariant, entries: &[&str]) {
    let module = validate(&format!("{name} {v:?}"), source, v.f64);
    for e in entries {
        // The solver dispatches ⌈nx / WORKGROUP_X⌉ × ny groups (src/gpu/step.rs) and the
        // covered-cell pass ⌈count / WORKGROUP_X⌉ (src/gpu/cover.rs).
        assert_entry(name, &module, e, WORKGROUP_X);
    }
    assert_eq!(
        uses_f64(&module),
        v.f64,
        "{name} {v:?}: precision of the kernel"
    );
}

/// `source` without its `//` comments.
fn code_of(source: &str) -> String {
    source
        .lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn every_shader_and_variant_validates() {
    let variants = all_variants();
    // 2 precisions × 2 collisions × 3 rheologies (newtonian, bingham, herschel_bulkley) × 3 wall
    // layouts × 2 solid settings × with and without discs, distinct.
    assert_eq!(variants.len(), 144);
    for (i, a) in variants.iter().enumerate() {
        assert!(
            variants[..i].iter().all(|b| b != a),
            "variant {a:?} listed twice"
        );
    }
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        match name.as_str() {
            "copy.wgsl" => {
                // The bandwidth probe dispatches ⌈vec4s / 256⌉ groups (src/gpu/device.rs).
                assert_entry(&name, &validate(&name, COPY_SHADER, false), "main", 256);
                count += 1;
            }
            "reduce_forces.wgsl" => {
                // One thread per global disc of K cases, ⌈discs / 64⌉ groups (src/gpu/step.rs).
                assert_entry(&name, &validate(&name, &reduce_source(), false), "main", 64);
                count += 1;
            }
            "cover.wgsl" => {
                // Regions and entries in ⌈n / 64⌉ groups, the dispatch sizing on one thread
                // (src/gpu/cover.rs).
                for v in all_cover_variants() {
                    let src = cover_source(&v);
                    let m = validate(&format!("{name} {v:?}"), &src, v.f64);
                    for e in ["init_main", "clear_main", "cover_main", "static_main"] {
                        assert_entry(&name, &m, e, 64);
                    }
                    assert_entry(&name, &m, "args_main", 1);
                    assert_eq!(uses_f64(&m), v.f64, "{name} {v:?}: precision");
                    count += 1;
                }
            }
            // The per-cell operators and the immersed boundary go into the step kernel (the
            // immersed part only for variants with covered cells, `covered_main` then).
            "lbm_cell.wgsl" | "immersed.wgsl" => count += 1,
            "lbm_step.wgsl" => {
                for v in &variants {
                    let src = step_source(v);
                    let mut entries = vec!["main", "probe_main"];
                    if v.discs {
                        entries.push("covered_main");
                    } else {
                        assert!(
                            !code_of(&src).contains("entries"),
                            "{v:?}: no immersed boundary compiled without covered cells"
                        );
                    }
                    check_variant(&name, &src, v, &entries);
                    count += 1;
                }
            }
            "guard.wgsl" => {
                for v in &variants {
                    check_variant(&name, &guard_source(v), v, &["main"]);
                    count += 1;
                }
            }
            other => panic!("shaders/{other} has no generator in this test"),
        }
    }
    assert_eq!(
        count,
        4 + 2 * variants.len() + all_cover_variants().len(),
        "a shader file is missing"
    );
}

/// The validator rejects what the solver could not compile: a template without its generated
/// header, a type error, and an f64 kernel where the f64 capability is absent.
#[test]
fn validation_rejects_broken_shaders() {
    let caps = naga::valid::Capabilities::all();
    let no_f64 = caps - naga::valid::Capabilities::FLOAT64;
    let err = try_validate(LBM_STEP, caps).expect_err("template alone");
    assert!(err.contains("real") || err.contains("NX"), "{err}");
    let bad_type = "@compute @workgroup_size(1) fn main() { let x: f32 = 1u; }";
    assert!(try_validate(bad_type, caps).is_err(), "u32 assigned to f32");
    let v = all_variants().into_iter().find(|v| v.f64).unwrap();
    assert!(
        try_validate(&step_source(&v), no_f64).is_err(),
        "an f64 kernel needs the f64 capability"
    );
}
