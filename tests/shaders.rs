//! Every WGSL shader in `shaders/` parses and validates with naga, with no device: the copy
//! kernel as it stands, and the kernel templates with every generated header variant
//! (precision × collision × rheology × walls × solids), and the rasteriser with every
//! variant (precision × ε method × walls × solids). A new file in `shaders/` without a
//! generator here fails the test, so no shader ships unvalidated.

use rockflow::gpu::shadergen::{
    all_cover_variants, all_variants, collide_stream_source, cover_source, guard_source,
    COPY_SHADER, REDUCE_FORCES_SHADER,
};

fn validate(name: &str, source: &str) {
    let module = naga::front::wgsl::parse_str(source)
        .unwrap_or_else(|e| panic!("{name}: parse error:\n{}", e.emit_to_string(source)));
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module)
    .unwrap_or_else(|e| panic!("{name}: validation error:\n{}", e.emit_to_string(source)));
}

#[test]
fn every_shader_and_variant_validates() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        match name.as_str() {
            "copy.wgsl" => {
                validate(&name, COPY_SHADER);
                count += 1;
            }
            "reduce_forces.wgsl" => {
                validate(&name, REDUCE_FORCES_SHADER);
                count += 1;
            }
            "cover.wgsl" => {
                for v in all_cover_variants() {
                    validate(&format!("{name} {v:?}"), &cover_source(&v));
                    count += 1;
                }
            }
            "collide_stream.wgsl" | "guard.wgsl" => {
                for v in all_variants() {
                    let src = if name == "guard.wgsl" {
                        guard_source(&v)
                    } else {
                        collide_stream_source(&v)
                    };
                    validate(&format!("{name} {v:?}"), &src);
                    count += 1;
                }
            }
            other => panic!("shaders/{other} has no generator in this test"),
        }
    }
    assert_eq!(
        count,
        2 + 2 * all_variants().len() + all_cover_variants().len()
    );
}
