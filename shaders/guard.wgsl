// The stability guard of K cases in one dispatch (workgroup z is the case): result[case] is
// set when any fluid cell of that case has a non-finite moment, ρ ≤ 0, or |u|² > lim2
// (limits[case] = (lim2 = (Ma_max c_s)², -, -, -)), evaluated on exactly what the outputs
// write: the streamed populations (generated gather(), through `read_base`) and the velocity
// with the half-force shift (lbm_cell.wgsl's output_velocity), so a state the guard passes
// never shows a Mach number above the limit (issue 23). The host names the cell in f64
// (fluid::macroscopic::find_instability_streamed), whose verdict is final; the limit the host
// writes sits just below the f64 one, so the f32 kernel misses no cell the host would flag.

@group(0) @binding(0) var<storage, read> pop0: array<real>;
@group(0) @binding(1) var<storage, read> pop1: array<real>;
@group(0) @binding(2) var<storage, read> pop2: array<real>;
@group(0) @binding(3) var<storage, read> solid: array<f32>;
@group(0) @binding(4) var<storage, read_write> result: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read> limits: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> control: array<CaseControl>;
@group(0) @binding(7) var<storage, read> case_params: array<Params>;

var<workgroup> wg_bad: atomic<u32>;
var<private> read_base: u32;
var<private> solid_base: u32;

fn not_finite(v: real) -> bool {
    return (bitcast<u32>(f32(v)) & 0x7f800000u) == 0x7f800000u;
}

@compute @workgroup_size(WG_X, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let x = gid.x;
    let y = gid.y;
    let case_id = case_index(gid.z);
    read_base = (control[case_id].phase * CASES + case_id) * CASE_STRIDE;
    solid_base = case_id * NX * NY;
    let limit = limits[case_id];
    let p = case_params[case_id];
    if (x < NX && y < NY) {
        let cell = x + NX * y;
        var fluid = true;
        if (HAS_SOLIDS) {
            fluid = solid[solid_base + cell] < 1.0;
        }
        if (fluid) {
            let f = gather(i32(x), i32(y), cell);
            let m = cell_moments(f);
            let rho = p.accel.z + m.drho;
            let u = output_velocity(f, p);
            let u2 = u.x * u.x + u.y * u.y;
            let bad = not_finite(rho) || not_finite(m.jx) || not_finite(m.jy) || !(rho > 0.0)
                || not_finite(u.x) || not_finite(u.y) || f32(u2) > limit.x;
            if (bad) {
                atomicOr(&wg_bad, 1u);
            }
        }
    }
    workgroupBarrier();
    if (lid == 0u && atomicLoad(&wg_bad) != 0u) {
        atomicOr(&result[case_id], 1u);
    }
}
