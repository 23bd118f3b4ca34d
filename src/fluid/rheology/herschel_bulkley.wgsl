// Herschel–Bulkley rheology with the viscosity cap, mirrors
// src/fluid/rheology/herschel_bulkley.rs operation for operation.
// k.p0 = (3K/ρ0, n, 3τ0·m, m), k.p1 = (a_max = 3ν_max + 1/2, Newton tolerance, -, -).
const SHEAR_DEPENDENT: bool = true;

// g^{n−1}; exp and log are 32-bit only in SPIR-V's GLSL.std.450 (see exp_r).
fn hb_pow(g: real, n_minus_1: real) -> real {
    if (g <= 0.0) {
        if (n_minus_1 < 0.0) {
            return 3.0e38;
        }
        if (n_minus_1 == 0.0) {
            return 1.0;
        }
        return 0.0;
    }
    return exp_r(n_minus_1 * log_r(g));
}

// a_HB(γ̇) = ½ + 3(K/ρ0)γ̇^{n−1} + b (1 − e^{−mγ̇})/(mγ̇), uncapped.
fn hb_a(g: real, b: real, k: Rheo) -> real {
    let z = k.p0.w * g;
    return 0.5 + k.p0.x * hb_pow(g, k.p0.y - 1.0) + b * one_minus_exp_over_z(z, exp_r(-z));
}

fn hb_shear_rate(amp: real, b: real, k: Rheo) -> real {
    if (amp <= 0.0) {
        return 0.0;
    }
    let a_max = k.p1.x;
    let g_cap = amp / a_max;
    let a_cap = hb_a(g_cap, b, k);
    if (a_cap >= a_max) {
        return g_cap;
    }
    var lo = g_cap;
    var hi = 2.0 * amp;
    var g = min(max(amp / a_cap, lo), hi);
    let n = k.p0.y;
    let tol = k.p1.y;
    for (var it = 0u; it < HB_MAX_ITERATIONS; it++) {
        let pow = hb_pow(g, n - 1.0);
        let z = k.p0.w * g;
        let e = exp_r(-z);
        let a = 0.5 + k.p0.x * pow + b * one_minus_exp_over_z(z, e);
        let resid = a * g - amp;
        if (resid < 0.0) {
            lo = g;
        } else {
            hi = g;
        }
        let slope = 0.5 + n * k.p0.x * pow + b * e;
        var next = g - resid / slope;
        if (!(next > lo && next < hi)) {
            next = 0.5 * (lo + hi);
        }
        let done = abs(next - g) <= tol * next;
        g = next;
        if (done) {
            break;
        }
    }
    return g;
}

fn shear_relaxation(rho: real, pxx_neq: real, pxy_neq: real, k: Rheo) -> vec2<real> {
    let inv_rho = 1.0 / rho;
    let amp = 3.0 * inv_rho * sqrt(0.25 * pxx_neq * pxx_neq + pxy_neq * pxy_neq);
    let b = k.p0.z * inv_rho;
    let g = hb_shear_rate(amp, b, k);
    return vec2<real>(1.0 / min(hb_a(g, b, k), k.p1.x), g);
}
