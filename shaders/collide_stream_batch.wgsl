// K cases of one compiled variant stepped by one dispatch (issue 9, item 3): workgroup z is the
// case. Appended by src/gpu/shadergen.rs::batch_collide_source to collide_stream.wgsl, whose
// population and parameter bindings it rewrites: each population buffer `pop{b}` holds two
// halves (ping and pong), each of CASES case blocks of CASE_STRIDE values (layout
// [half][case][i % 3][y][x]); `case_params` holds one `Params` per case; `solid` one grid per
// case. The generated gather()/store() index through the private `read_base`/`write_base`/
// `solid_base` that `enter_case` sets, so streaming stays inside the case's own grid and
// periodicity. The batched step is collide_stream.wgsl's own `main` (and `covered_main` for
// coupled cases), entered per case by shadergen.rs's rewrites: the same arithmetic as
// src/fluid/collision.rs for each case.

// CaseControl (step, phase, live, -) comes from shadergen.rs (CASE_TABLES).

@group(0) @binding(8) var<storage, read> control: array<CaseControl>;
// x: 0 on even dispatches of a submission, 1 on odd ones (two bind groups).
@group(0) @binding(9) var<uniform> flip: vec4<u32>;

var<private> read_base: u32;
var<private> write_base: u32;
// The case's first cell in every per-cell array (solid fractions, cell counts and slots).
var<private> solid_base: u32;
var<private> params: Params;
var<private> case_id: u32;

// Enters case c for this dispatch (its halves, cells and parameters); whether it steps.
fn enter_case(c: u32) -> bool {
    case_id = c;
    let ctl = control[c];
    if (ctl.step == 0u) {
        return false;
    }
    let read_half = flip.x ^ ctl.phase;
    read_base = (read_half * CASES + c) * CASE_STRIDE;
    write_base = ((1u - read_half) * CASES + c) * CASE_STRIDE;
    solid_base = c * NX * NY;
    params = case_params[c];
    return true;
}

// ---- Coupled cases (src/gpu/coupled_batch.rs): `main` and `covered_main` of
// collide_stream.wgsl, rewritten by shadergen.rs (COVERED_BATCH_REWRITES) to enter the case of
// workgroup z, index the case's cell counts and slots from `solid_base`, its covered-cell lists
// from its `list_base` and 4 list lengths per case, and its disc records from `record_base`.
@group(1) @binding(7) var<storage, read> case_cover: array<CaseCover>;
// The case's first record in `disc_state` (set by `covered_main`).
var<private> record_base: u32;

// Element i of feq_shifted(drho, rho, ux, uy), the same arithmetic.
fn feq_at(i: u32, drho: real, rho: real, ux: real, uy: real) -> real {
    let u2 = ux * ux + uy * uy;
    let cu = real(CX[i]) * ux + real(CY[i]) * uy;
    return W[i] * (drho + rho * (3.0 * cu + 4.5 * cu * cu - 1.5 * u2));
}

// Enters case c for a flux probe of coupled cases (`probe_main`, entered by shadergen.rs's
// PROBE_BATCH_REWRITE): the half that holds its state now (flip as the last step's), its
// cells and parameters.
fn enter_probe_case(c: u32) {
    case_id = c;
    read_base = ((flip.x ^ control[c].phase) * CASES + c) * CASE_STRIDE;
    solid_base = c * NX * NY;
    params = case_params[c];
}

// ---- Flux probes of every fluid-only case in one dispatch (`probe_main` for one) ----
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
    case_id = bprobe_case[p];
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
