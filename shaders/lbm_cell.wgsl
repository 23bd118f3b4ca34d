// The per-cell operators of the lattice Boltzmann step, written once for every kernel (the
// collide–stream, the covered cells, the guard, the flux probes) and mirrored operation for
// operation by their Rust twins in src/fluid/collision.rs and src/fluid/imb.rs (twin tests:
// tests/operator_twins.rs). Pure functions: every input is an argument. The generated header
// (src/gpu/shadergen.rs, from the lattice descriptor src/lattice.rs) defines `real`, Q, CX,
// CY, W, OPP, cell_moments() (δρ, jx, jy), to_moments(), from_moments() and `Rheo`; the
// rheology's WGSL (src/fluid/rheology/*.wgsl) defines SHEAR_DEPENDENT and shear_relaxation().

// A case's collision parameters (one row of the per-case table).
struct Params {
    // s_e, s_eps, s_q, s_nu (plastic)
    rates: vec4<real>,
    // ax, ay, ρ0 (reference density of the stored shift f − w ρ0), -
    accel: vec4<real>,
    // the rheology's coefficients (src/fluid/rheology/mod.rs, RheologyKernel::gpu_coefficients)
    rheo: Rheo,
}

// Element i of the shifted equilibrium f^eq_i − w_i ρ0 (paper Eq 2).
fn equilibrium_at(i: u32, drho: real, rho: real, ux: real, uy: real) -> real {
    let u2 = ux * ux + uy * uy;
    let cu = real(CX[i]) * ux + real(CY[i]) * uy;
    return W[i] * (drho + rho * (3.0 * cu + 4.5 * cu * cu - 1.5 * u2));
}

// The shifted equilibrium of every direction.
fn equilibrium(drho: real, rho: real, ux: real, uy: real) -> array<real, Q> {
    let u2 = ux * ux + uy * uy;
    var feq: array<real, Q>;
    for (var i = 0u; i < Q; i++) {
        let cu = real(CX[i]) * ux + real(CY[i]) * uy;
        feq[i] = W[i] * (drho + rho * (3.0 * cu + 4.5 * cu * cu - 1.5 * u2));
    }
    return feq;
}

// MRT collision with Guo forcing in moment space (paper Eq 1; rates s_e, s_ε, s_q, s_ν).
fn collide_mrt(f_in: array<real, Q>, drho: real, rho: real, ux: real, uy: real, fx: real, fy: real, s_nu: real, rates: vec4<real>) -> array<real, Q> {
    let m = to_moments(f_in);
    let jx = rho * ux;
    let jy = rho * uy;
    let j2_over_rho = (jx * jx + jy * jy) / rho;
    var meq = array<real, Q>(
        drho, -2.0 * drho + 3.0 * j2_over_rho, drho - 3.0 * j2_over_rho,
        jx, -jx, jy, -jy, (jx * jx - jy * jy) / rho, jx * jy / rho);
    let uf = ux * fx + uy * fy;
    var fm = array<real, Q>(
        0.0, 6.0 * uf, -6.0 * uf, fx, -fx, fy, -fy,
        2.0 * (ux * fx - uy * fy), ux * fy + uy * fx);
    var s = array<real, Q>(0.0, rates.x, rates.y, 1.0, rates.z, 1.0, rates.z, s_nu, s_nu);
    var post: array<real, Q>;
    for (var k = 0u; k < Q; k++) {
        post[k] = m[k] - s[k] * (m[k] - meq[k]) + (1.0 - 0.5 * s[k]) * fm[k];
    }
    return from_moments(post);
}

// BGK collision with Guo forcing.
fn collide_bgk(f_in: array<real, Q>, drho: real, rho: real, ux: real, uy: real, fx: real, fy: real, s: real) -> array<real, Q> {
    var f = f_in;
    let u2 = ux * ux + uy * uy;
    let keep = 1.0 - 0.5 * s;
    for (var i = 0u; i < Q; i++) {
        let cx = real(CX[i]);
        let cy = real(CY[i]);
        let cu = cx * ux + cy * uy;
        let feq = W[i] * (drho + rho * (3.0 * cu + 4.5 * cu * cu - 1.5 * u2));
        let nine_cu = 9.0 * cu;
        let force = W[i] * ((3.0 * (cx - ux) + nine_cu * cx) * fx + (3.0 * (cy - uy) + nine_cu * cy) * fy);
        f[i] = f[i] - s * (f[i] - feq) + keep * force;
    }
    return f;
}

// Density, velocity (Guo half-force shift), force density and shear rate of a cell.
struct CellState {
    drho: real,
    rho: real,
    ux: real,
    uy: real,
    fx: real,
    fy: real,
    s_nu: real,
}

// A fluid cell's state: its moments, and s_ν from its non-equilibrium stress through the
// scene's rheology (paper Eqs 3–5 for the Bingham mortar).
fn cell_state(f: array<real, Q>, p: Params) -> CellState {
    let m = cell_moments(f);
    let drho = m.drho;
    let rho = p.accel.z + drho;
    let fx = rho * p.accel.x;
    let fy = rho * p.accel.y;
    let inv_rho = 1.0 / rho;
    let ux = (m.jx + 0.5 * fx) * inv_rho;
    let uy = (m.jy + 0.5 * fy) * inv_rho;
    // Non-equilibrium second moments with the Guo half-force correction (both operators).
    var s_nu = p.rates.w;
    if (SHEAR_DEPENDENT) {
        let pxx = f[1] - f[2] + f[3] - f[4];
        let pxy = f[5] - f[6] + f[7] - f[8];
        let pxx_neq = pxx - rho * (ux * ux - uy * uy) + (ux * fx - uy * fy);
        let pxy_neq = pxy - rho * ux * uy + 0.5 * (ux * fy + uy * fx);
        s_nu = shear_relaxation(rho, pxx_neq, pxy_neq, p.rheo).x;
    }
    return CellState(drho, rho, ux, uy, fx, fy, s_nu);
}

// The moments of a cell wholly inside one disc: B = 1 for any τ, so neither the fluid
// collision nor the cell's viscosity is needed (src/fluid/imb.rs collide_fully_covered).
fn covered_state(f: array<real, Q>, p: Params) -> CellState {
    let m = cell_moments(f);
    let rho = p.accel.z + m.drho;
    let fx = rho * p.accel.x;
    let fy = rho * p.accel.y;
    return CellState(m.drho, rho, (m.jx + 0.5 * fx) / rho, (m.jy + 0.5 * fy) / rho, fx, fy, p.rates.w);
}

// The velocity the outputs and the flux probes report: u = (j + F/2)/ρ with F = ρ a.
fn output_velocity(f: array<real, Q>, p: Params) -> vec2<real> {
    let m = cell_moments(f);
    let rho = p.accel.z + m.drho;
    let ux = (m.jx + 0.5 * rho * p.accel.x) / rho;
    let uy = (m.jy + 0.5 * rho * p.accel.y) / rho;
    return vec2<real>(ux, uy);
}

// The fluid collision with the cell's own rate (MRT or BGK, fixed per variant).
fn collide(f: array<real, Q>, c: CellState, p: Params) -> array<real, Q> {
    if (MRT) {
        return collide_mrt(f, c.drho, c.rho, c.ux, c.uy, c.fx, c.fy, c.s_nu, p.rates);
    }
    return collide_bgk(f, c.drho, c.rho, c.ux, c.uy, c.fx, c.fy, c.s_nu);
}

// The partially saturated collision's weight B(ε, τ) of Noble & Torczynski (paper Eq 11).
fn nt_weight(eps: f32, tmh: real) -> real {
    return real(eps) * tmh / ((1.0 - real(eps)) + tmh);
}
