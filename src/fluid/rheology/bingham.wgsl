// Papanastasiou–Bingham rheology (paper Eqs 3–5), mirrors src/fluid/rheology/bingham.rs
// operation for operation. k.p0 = (a = 3ν_p + 1/2, 3τ0·m, m, Newton tolerance).
const SHEAR_DEPENDENT: bool = true;

// 1 − e^{−z}, e^{−z} given: z times the series of (1 − e^{−z})/z below the threshold
// (mirrors bingham.rs::one_minus_exp_with).
fn one_minus_exp(z: real, exp_minus_z: real) -> real {
    if (z < SERIES_THRESHOLD) {
        return z * (1.0 - z * (0.5 - z * (1.0 / 6.0 - z * (1.0 / 24.0))));
    }
    return 1.0 - exp_minus_z;
}

// Newton from the lower bound climbs (z − step with step < 0): a step that does not climb past
// the tolerance, one that descends included, is round-off (bingham.rs::newton_done).
fn solve_z(a: real, b: real, c: real, tol: real) -> real {
    var z = max(c / (a + b), (c - b) / a);
    for (var k = 0u; k < NEWTON_MAX_ITERATIONS; k++) {
        let e = exp_r(-z);
        let phi = a * z + b * one_minus_exp(z, e) - c;
        let step = phi / (a + b * e);
        z = z - step;
        if (-step <= tol * z) {
            break;
        }
    }
    return z;
}

// s_ν = 1/(a + b (1 − e^{−z})/z) at the root (bingham.rs::rate_at_root).
fn shear_relaxation(rho: real, pxx_neq: real, pxy_neq: real, k: Rheo) -> vec2<real> {
    let inv_rho = 1.0 / rho;
    let amp = 3.0 * inv_rho * sqrt(0.25 * pxx_neq * pxx_neq + pxy_neq * pxy_neq);
    let a = k.p0.x;
    let b = k.p0.y * inv_rho;
    let z = solve_z(a, b, k.p0.z * amp, k.p0.w);
    return vec2<real>(1.0 / (a + b * one_minus_exp_over_z(z, exp_r(-z))), z / k.p0.z);
}
