// The stability guard of K cases in one dispatch (workgroup z is the case): result[case] is
// set when any fluid cell of that case has a non-finite value, ρ ≤ 0, or |j|² > lim2·ρ²
// (limits[case] = (lim2 = (Ma_max c_s)², ρ0 of the stored shift, -, -)). The case's state is
// in half control[case].phase of `pop{b}` (layout of shaders/lbm_step.wgsl); the generated
// load_state() reads through `read_base`; the moments are lbm_cell.wgsl's cell_moments().

@group(0) @binding(0) var<storage, read> pop0: array<real>;
@group(0) @binding(1) var<storage, read> pop1: array<real>;
@group(0) @binding(2) var<storage, read> pop2: array<real>;
@group(0) @binding(3) var<storage, read> solid: array<f32>;
@group(0) @binding(4) var<storage, read_write> result: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read> limits: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> control: array<CaseControl>;

var<workgroup> wg_bad: atomic<u32>;
var<private> read_base: u32;

fn not_finite(v: real) -> bool {
    return (bitcast<u32>(f32(v)) & 0x7f800000u) == 0x7f800000u;
}

@compute @workgroup_size(WG_X, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let x = gid.x;
    let y = gid.y;
    let case_id = gid.z;
    read_base = (control[case_id].phase * CASES + case_id) * CASE_STRIDE;
    let limit = limits[case_id];
    if (x < NX && y < NY) {
        let cell = x + NX * y;
        var fluid = true;
        if (HAS_SOLIDS) {
            fluid = solid[case_id * NX * NY + cell] < 1.0;
        }
        if (fluid) {
            let m = cell_moments(load_state(cell));
            let rho = real(limit.y) + m.drho;
            let j2 = m.jx * m.jx + m.jy * m.jy;
            let bad = not_finite(rho) || not_finite(m.jx) || not_finite(m.jy) || !(rho > 0.0)
                || f32(j2) > limit.x * f32(rho * rho);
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
