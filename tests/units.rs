//! Unit conversion (`src/units.rs`): every case → lattice conversion and its inverse are exact
//! inverses, and each scales with dx, dt and the reference density as its physical dimension
//! says (dimensional analysis: a quantity of dimension L^a T^b M^c becomes lattice units by
//! dx^−a dt^−b (ρ_ref dx³)^−c). The paper's §3.1 numbers are a unit test in `src/units.rs`.

use rockflow::units::Units;

/// Round-off bound of one multiply-and-divide chain there and back: a few ulp.
const ROUND_TRIP: f64 = 8.0 * f64::EPSILON;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= ROUND_TRIP * b.abs()
}

#[test]
fn conversions_and_their_inverses_are_exact_inverses() {
    // A mortar case: 0.25 mm cells, 30 µs steps, 2300 kg/m³.
    let u = Units::si(2.5e-4, 3e-5, 2300.0);
    let v = 0.37;
    let pairs: [(&str, f64, f64); 6] = [
        ("length", u.to_case_length(u.length(v)), v),
        ("time", u.to_case_time(u.time(v)), v),
        ("density", u.to_case_density(u.density(v)), v),
        ("velocity", u.to_case_velocity(u.velocity(v)), v),
        (
            "kinematic viscosity",
            u.to_case_kinematic_viscosity(u.kinematic_viscosity(v)),
            v,
        ),
        ("rate", u.to_case_rate(u.rate(v)), v),
    ];
    for (name, back, want) in pairs {
        assert!(close(back, want), "{name}: {want} → lattice → {back}");
    }
}

#[test]
fn each_conversion_scales_as_its_dimension() {
    let (dx, dt, rho) = (2.5e-4, 3e-5, 2300.0);
    let base = Units::si(dx, dt, rho);
    // (name, conversion, exponents of dx, dt, ρ_ref in the lattice value of one case unit).
    type Conv = fn(&Units, f64) -> f64;
    let table: [(&str, Conv, [i32; 3]); 13] = [
        ("length L", |u, v| u.length(v), [-1, 0, 0]),
        ("time T", |u, v| u.time(v), [0, -1, 0]),
        ("density M L⁻³", |u, v| u.density(v), [0, 0, -1]),
        ("velocity L T⁻¹", |u, v| u.velocity(v), [-1, 1, 0]),
        (
            "viscosity L² T⁻¹",
            |u, v| u.kinematic_viscosity(v),
            [-2, 1, 0],
        ),
        ("acceleration L T⁻²", |u, v| u.acceleration(v), [-1, 2, 0]),
        ("stress M L⁻¹ T⁻²", |u, v| u.stress(v), [-2, 2, -1]),
        ("rate T⁻¹", |u, v| u.rate(v), [0, 1, 0]),
        (
            "stiffness M T⁻² (slab dx)",
            |u, v| u.stiffness(v),
            [-3, 2, -1],
        ),
        ("lattice length → m", |u, v| u.to_case_length(v), [1, 0, 0]),
        (
            "lattice viscosity → m²/s",
            |u, v| u.to_case_kinematic_viscosity(v),
            [2, -1, 0],
        ),
        (
            "lattice force → N (slab dx)",
            |u, v| u.to_case_force(v),
            [4, -2, 1],
        ),
        (
            "lattice torque → N·m",
            |u, v| u.to_case_torque(v),
            [5, -2, 1],
        ),
    ];
    for (name, f, [a, b, c]) in table {
        let v0 = f(&base, 1.0);
        for (k, scaled) in [
            Units::si(2.0 * dx, dt, rho),
            Units::si(dx, 2.0 * dt, rho),
            Units::si(dx, dt, 2.0 * rho),
        ]
        .iter()
        .enumerate()
        {
            let e = [a, b, c][k];
            let ratio = f(scaled, 1.0) / v0;
            assert!(
                close(ratio, 2f64.powi(e)),
                "{name}: doubling {} multiplies it by {ratio}, dimension says 2^{e}",
                ["dx", "dt", "ρ_ref"][k]
            );
        }
    }
}

#[test]
fn mechanical_conversions_are_consistent() {
    let u = Units::si(2.5e-4, 3e-5, 2300.0);
    // F = m a: a lattice mass m (density × cell area, slab one cell thick) times a lattice
    // acceleration a is a lattice force; in N it is (m ρ_ref dx³)(a dx / dt²).
    let (m, a) = (7.0, 3e-4);
    let f_si = (m * u.dx.powi(3) * u.density_scale) * (a * u.dx / (u.dt * u.dt));
    assert!(close(u.to_case_force(m * a), f_si));
    // Hooke: k x in lattice units is k_SI · x_SI in N.
    let (k_si, x_si) = (1.5e4, 2e-6);
    assert!(close(
        u.to_case_force(u.stiffness(k_si) * u.length(x_si)),
        k_si * x_si
    ));
    // Stress ρu²: lattice ρ u² is the SI value over ρ_ref (dx/dt)².
    let (rho, vel) = (2300.0, 0.2);
    assert!(close(
        u.stress(rho * vel * vel),
        u.density(rho) * u.velocity(vel).powi(2)
    ));
}
