// The stability guard of shaders/guard.wgsl for K cases in one dispatch (workgroup z is the
// case): result[case] is set when any fluid cell of that case has a non-finite value, ρ ≤ 0,
// or |j|² > lim2·ρ² (limits[case] = (lim2 = (Ma_max c_s)², ρ0 of the stored shift, -, -)).
// The case's state is in half control[case].phase of `pop{b}` (layout of
// collide_stream_batch.wgsl); the generated load_state() reads through `read_base`.

// CaseControl (step, phase, live, -) comes from shadergen.rs (CASE_TABLES).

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
            let f = load_state(cell);
            var drho = f[0];
            for (var i = 1u; i < 9u; i++) {
                drho += f[i];
            }
            let rho = real(limit.y) + drho;
            let jx = f[1] - f[3] + f[5] - f[6] - f[7] + f[8];
            let jy = f[2] - f[4] + f[5] + f[6] - f[7] - f[8];
            let j2 = jx * jx + jy * jy;
            let bad = not_finite(rho) || not_finite(jx) || not_finite(jy) || !(rho > 0.0)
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
