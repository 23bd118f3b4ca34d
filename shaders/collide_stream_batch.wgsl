// K cases of one compiled variant stepped by one dispatch (issue 9, item 3): workgroup z is the
// case. Appended by src/gpu/shadergen.rs::batch_collide_source to collide_stream.wgsl, whose
// population and parameter bindings it rewrites: each population buffer `pop{b}` holds two
// halves (ping and pong), each of CASES case blocks of CASE_STRIDE values (layout
// [half][case][i % 3][y][x]); `case_params` holds one `Params` per case; `solid` one grid per
// case. The generated gather()/store() index through the private `read_base`/`write_base`/
// `solid_base` set here, so streaming stays inside the case's own grid and periodicity.
// Mirrors `main` of collide_stream.wgsl (and so src/fluid/collision.rs) for each case.

struct CaseControl {
    // 1: step this case in this dispatch; 0: leave its populations where they are.
    step: u32,
    // Which half holds the case's state at the first dispatch of the submission (flip = 0).
    phase: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(8) var<storage, read> control: array<CaseControl>;
// x: 0 on even dispatches of a submission, 1 on odd ones (two bind groups).
@group(0) @binding(9) var<uniform> flip: vec4<u32>;

var<private> read_base: u32;
var<private> write_base: u32;
var<private> solid_base: u32;
var<private> params: Params;

@compute @workgroup_size(WG_X, 1, 1)
fn batch_main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    let case_id = gid.z;
    let ctl = control[case_id];
    if (ctl.step == 0u || x >= NX || y >= NY) {
        return;
    }
    let read_half = flip.x ^ ctl.phase;
    read_base = (read_half * CASES + case_id) * CASE_STRIDE;
    write_base = ((1u - read_half) * CASES + case_id) * CASE_STRIDE;
    solid_base = case_id * NX * NY;
    params = case_params[case_id];
    let cell = x + NX * y;
    if (HAS_SOLIDS) {
        if (solid[solid_base + cell] >= 1.0) {
            store(cell, array<real, 9>());
            return;
        }
    }
    let f = gather(i32(x), i32(y), cell);
    store(cell, collide(f, cell_state(f)));
}
