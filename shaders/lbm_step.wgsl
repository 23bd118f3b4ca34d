// Pull-stream + collide of K cases of one compiled variant in one dispatch, one thread per
// cell and workgroup z = case (paper Eq 1, with the viscosity of the scene's rheology, e.g. the
// Bingham law of Eqs 3–5, solved per cell inside the same kernel); a single run is K = 1.
// The generated header (src/gpu/shadergen.rs) defines `real`, NX, NY, WG_X, CASES,
// CASE_STRIDE, case_index() (the workgroup's case, the constant 0 when K = 1), MRT,
// HAS_SOLIDS, the lattice tables, CaseControl, and gather(), store(),
// is_covered() that index through `read_base`/`write_base`/`solid_base`; the per-cell
// operators are shaders/lbm_cell.wgsl's.
//
// Layout: each population buffer `pop{b}` holds two halves (ping and pong), each of CASES
// case blocks of CASE_STRIDE values ([half][case][i % 3][y][x]); `case_params` holds one
// `Params` per case; `solid` one grid per case. A case whose control row does not step is
// left untouched.

@group(0) @binding(0) var<storage, read_write> pop0: array<real>;
@group(0) @binding(1) var<storage, read_write> pop1: array<real>;
@group(0) @binding(2) var<storage, read_write> pop2: array<real>;
@group(0) @binding(6) var<storage, read> solid: array<f32>;
@group(0) @binding(7) var<storage, read> case_params: array<Params>;
@group(0) @binding(8) var<storage, read> control: array<CaseControl>;
// x: 0 on even dispatches of a submission, 1 on odd ones (two bind groups).
@group(0) @binding(9) var<uniform> flip: vec4<u32>;

var<private> read_base: u32;
var<private> write_base: u32;
// The case's first cell in every per-cell array (solid fractions, cell counts and slots).
var<private> solid_base: u32;
var<private> params: Params;
var<private> case_id: u32;

// Enters case c (`case_index`) for this dispatch (its halves, cells and parameters); whether
// it steps. Everything is loaded before the caller's first branch: llvmpipe turns a load at a
// constant index into one scalar load only where every lane is known active (measured, 256²
// MRT f32: 0.65× of the previous single-run kernel with the step test first, 1.0× so).
fn enter_case(c: u32) -> bool {
    case_id = c;
    let ctl = control[c];
    params = case_params[c];
    let read_half = flip.x ^ ctl.phase;
    read_base = (read_half * CASES + c) * CASE_STRIDE;
    write_base = ((1u - read_half) * CASES + c) * CASE_STRIDE;
    solid_base = c * NX * NY;
    return ctl.step != 0u;
}

@compute @workgroup_size(WG_X, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    let stepping = enter_case(case_index(gid.z));
    if (!stepping || x >= NX || y >= NY) {
        return;
    }
    let cell = x + NX * y;
    if (HAS_SOLIDS) {
        if (solid[solid_base + cell] >= 1.0) {
            store(cell, array<real, Q>());
            return;
        }
    }
    // Cells under discs are computed by `covered_main` (generated: false without discs).
    if (is_covered(cell)) {
        return;
    }
    let f = gather(i32(x), i32(y), cell);
    store(cell, collide(f, cell_state(f, params), params));
}

// ---- Flux probes (src/coupling/probes.rs): Q = Σ w (1 − ε)·u·n over each probe's cells ----
// Probe p of the concatenated list of every case's probes owns pieces
// probe_offsets[p] .. probe_offsets[p + 1]; its case is probe_offsets[probes + 1 + p].

struct ProbeParams {
    probes: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(2) @binding(0) var<storage, read> probe_cells: array<u32>;
@group(2) @binding(1) var<storage, read> probe_weights: array<real>;
@group(2) @binding(2) var<storage, read> probe_offsets: array<u32>;
// Per probe: nx, ny of its normal.
@group(2) @binding(3) var<storage, read> probe_normals: array<real>;
@group(2) @binding(4) var<storage, read_write> probe_out: array<real>;
@group(2) @binding(5) var<uniform> probe_params: ProbeParams;

var<workgroup> probe_partial: array<real, 64>;

// Enters case c for a flux probe: the half that holds its state now (flip as the last
// step's), its cells and parameters.
fn enter_probe_case(c: u32) {
    case_id = case_index(c);
    read_base = ((flip.x ^ control[case_id].phase) * CASES + case_id) * CASE_STRIDE;
    solid_base = case_id * NX * NY;
    params = case_params[case_id];
}

// One workgroup per probe; the pieces are summed in a fixed order (strided, then a tree).
@compute @workgroup_size(64, 1, 1)
fn probe_main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let p = wid.x;
    var sum: real = 0.0;
    if (p < probe_params.probes) {
        enter_probe_case(probe_offsets[probe_params.probes + 1u + p]);
        let n = vec2<real>(probe_normals[2u * p], probe_normals[2u * p + 1u]);
        for (var k = probe_offsets[p] + lid; k < probe_offsets[p + 1u]; k += 64u) {
            let cell = probe_cells[k];
            var solid_cell = false;
            if (HAS_SOLIDS) {
                solid_cell = solid[solid_base + cell] >= 1.0;
            }
            if (solid_cell) {
                continue;
            }
            let u = output_velocity(gather(i32(cell % NX), i32(cell / NX), cell), params);
            // The discs' solid fraction (generated 0 without discs).
            let e = real(covered_fraction(cell));
            sum += (1.0 - e) * (u.x * n.x + u.y * n.y) * probe_weights[k];
        }
    }
    probe_partial[lid] = sum;
    workgroupBarrier();
    for (var half = 32u; half > 0u; half = half / 2u) {
        if (lid < half) {
            probe_partial[lid] += probe_partial[lid + half];
        }
        workgroupBarrier();
    }
    if (lid == 0u && p < probe_params.probes) {
        probe_out[p] = probe_partial[0];
    }
}
