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

// ---- Flux probes of every case in one dispatch (the batched form of `probe_main`) ----
// Q = Σ w·u·n over each probe's cells (fluid-only cases: ε = 0), u with the Guo half-force
// shift of the probe's case. Workgroup p reduces probe p of the concatenated list: case
// bprobe_case[p], pieces bprobe_offsets[p] .. bprobe_offsets[p + 1], summed in the order of
// `probe_main` (strided, then a tree), so a case's fluxes are those of its own solver. The
// case's state is in half control[case].phase.

@group(0) @binding(10) var<storage, read> bprobe_cells: array<u32>;
@group(0) @binding(11) var<storage, read> bprobe_weights: array<real>;
@group(0) @binding(12) var<storage, read> bprobe_offsets: array<u32>;
@group(0) @binding(13) var<storage, read> bprobe_normals: array<real>;
@group(0) @binding(14) var<storage, read> bprobe_case: array<u32>;
@group(0) @binding(15) var<storage, read_write> bprobe_out: array<real>;

var<workgroup> bprobe_partial: array<real, 64>;

// The probe's share of one cell: w·u·n, or 0 in a solid cell.
fn probe_piece(k: u32, n: vec2<real>) -> real {
    let cell = bprobe_cells[k];
    if (HAS_SOLIDS) {
        if (solid[solid_base + cell] >= 1.0) {
            return 0.0;
        }
    }
    let f = gather(i32(cell % NX), i32(cell / NX), cell);
    var drho = f[0];
    for (var i = 1u; i < 9u; i++) {
        drho += f[i];
    }
    let rho = params.accel.z + drho;
    let jx = f[1] - f[3] + f[5] - f[6] - f[7] + f[8];
    let jy = f[2] - f[4] + f[5] + f[6] - f[7] - f[8];
    let ux = (jx + 0.5 * rho * params.accel.x) / rho;
    let uy = (jy + 0.5 * rho * params.accel.y) / rho;
    let e: real = 0.0;
    return (1.0 - e) * (ux * n.x + uy * n.y) * bprobe_weights[k];
}

@compute @workgroup_size(64, 1, 1)
fn batch_probe_main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let p = wid.x;
    let case_id = bprobe_case[p];
    read_base = (control[case_id].phase * CASES + case_id) * CASE_STRIDE;
    solid_base = case_id * NX * NY;
    params = case_params[case_id];
    let n = vec2<real>(bprobe_normals[2u * p], bprobe_normals[2u * p + 1u]);
    var sum: real = 0.0;
    for (var k = bprobe_offsets[p] + lid; k < bprobe_offsets[p + 1u]; k += 64u) {
        sum += probe_piece(k, n);
    }
    bprobe_partial[lid] = sum;
    workgroupBarrier();
    for (var half = 32u; half > 0u; half = half / 2u) {
        if (lid < half) {
            bprobe_partial[lid] += bprobe_partial[lid + half];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        bprobe_out[p] = bprobe_partial[0];
    }
}
