// Newtonian rheology (mirrors src/fluid/rheology/newtonian.rs): s_ν = k.p0.x everywhere.
const SHEAR_DEPENDENT: bool = false;

fn shear_relaxation(rho: real, pxx_neq: real, pxy_neq: real, k: Rheo) -> vec2<real> {
    let amp = 3.0 * (1.0 / rho) * sqrt(0.25 * pxx_neq * pxx_neq + pxy_neq * pxy_neq);
    return vec2<real>(k.p0.x, k.p0.x * amp);
}
