//! The DEM contact law against analytic results, in lattice units: the restitution of a
//! head-on collision matches the exact solution of the linear spring–dashpot with a
//! repulsive-only (clamped) normal force, and the unclamped law the textbook
//! exp(−πζ/√(1−ζ²)), for equal and unequal masses; a disc launched sliding on a floor
//! decelerates at μ g and ends rolling without slip at v0/(1 + I/(m R²)) = 2 v0/3 with
//! ω = −v/R (exact up to round-off); the tangential force never exceeds μ F_n in glancing
//! impacts; and a column of discs dropped on the floor comes to rest with its overlap well
//! inside the 1 % the stiffness recipe of the `dem` module docs targets and its kinetic
//! energy decayed to round-off. Each tolerance is stated at its assertion.

use rockflow::dem::contact::{self, Partner};
use rockflow::dem::{Dem, DemDomain, DemParams, Particle};
use std::f64::consts::PI;

fn params(k_n: f64, zeta: f64, friction: f64, gravity: f64) -> DemParams {
    DemParams {
        gravity: [0.0, -gravity],
        substeps: 1,
        stiffness_normal: k_n,
        stiffness_tangential: 2.0 / 7.0 * k_n,
        damping_normal: zeta,
        damping_tangential: zeta,
        friction,
        fluid_density: 0.0,
        fluid_acceleration: [0.0; 2],
        normal_force: Default::default(),
    }
}

fn open_box(lx: f64, ly: f64) -> DemDomain {
    DemDomain {
        lx,
        ly,
        wall_x: false,
        wall_y: false,
    }
}

/// Restitution of the linear spring–dashpot whose normal force is clamped at ≥ 0: the discs
/// separate when k δ + γ δ' first reaches 0, at ω_d t* = π − atan2(2ζ√(1−ζ²), 1 − 2ζ²), with
/// relative speed e = exp(−ζ ω_n t*) (Schwager & Pöschel 2007). Without the clamp the force
/// would turn attractive after t* and the textbook exp(−πζ/√(1−ζ²)) would hold instead.
fn clamped_restitution(zeta: f64) -> f64 {
    let s = (1.0 - zeta * zeta).sqrt();
    let theta = PI - (2.0 * zeta * s).atan2(1.0 - 2.0 * zeta * zeta);
    (-zeta / s * theta).exp()
}

fn textbook_restitution(zeta: f64) -> f64 {
    (-PI * zeta / (1.0 - zeta * zeta).sqrt()).exp()
}

/// Collides disc (r1, ρ1) moving +x with disc (r2, ρ2) moving −x; returns e.
///
/// The step is 1/400 of the contact time: the restitution error is O(dt) with a constant
/// that grows with ζ (measured at ζ = 0.6: −5 to −7 % at 1/50, −1 to −3 % at 1/100, under
/// 1 % at 1/400; at ζ ≤ 0.3 under 2 % already at 1/50).
fn head_on(zeta: f64, (r1, rho1): (f64, f64), (r2, rho2): (f64, f64)) -> f64 {
    head_on_with(zeta, (r1, rho1), (r2, rho2), Default::default())
}

fn head_on_with(
    zeta: f64,
    (r1, rho1): (f64, f64),
    (r2, rho2): (f64, f64),
    law: rockflow::dem::NormalForce,
) -> f64 {
    let mut a = Particle::new([100.0 - r1 - 0.5, 100.0], r1, rho1);
    let mut b = Particle::new([100.0 + r2 + 0.5, 100.0], r2, rho2);
    a.vel = [0.01, 0.0];
    b.vel = [-0.02, 0.0];
    let m_eff = a.mass() * b.mass() / (a.mass() + b.mass());
    let mut p = params(2.0, zeta, 0.5, 0.0);
    p.normal_force = law;
    let dt = p.contact_time(m_eff) / 400.0;
    let before = a.vel[0] - b.vel[0];
    let mut dem = Dem::new(vec![a, b], p, open_box(400.0, 200.0));
    let mut touched = false;
    for _ in 0..100_000 {
        dem.step(dt);
        let touching = !dem.contacts().is_empty();
        if touched && !touching {
            let after = dem.particles[1].vel[0] - dem.particles[0].vel[0];
            return after / before;
        }
        touched |= touching;
    }
    panic!("the discs never separated");
}

#[test]
fn head_on_restitution_matches_the_clamped_spring_dashpot() {
    // (ζ, bound on |e/e_exact − 1|, bound on |e_unequal/e_equal − 1|): the O(dt) integrator
    // error at 400 steps per contact, measured (equal, unequal masses) −6.9e-4, −3.6e-5 at
    // ζ = 0.1; +1.3e-3, −1.2e-3 at 0.3; −6.8e-3, −6.3e-3 at 0.6; mass-ratio differences
    // 6.6e-4, 2.5e-3, 5.1e-4. Bounds ≈ 3× the larger.
    for (zeta, tol, tol_mass) in [(0.1, 2e-3, 2e-3), (0.3, 4e-3, 7.5e-3), (0.6, 2e-2, 1.5e-3)] {
        let exact = clamped_restitution(zeta);
        let equal = head_on(zeta, (5.0, 2.0), (5.0, 2.0));
        let unequal = head_on(zeta, (3.0, 2.5), (6.0, 1.5));
        eprintln!(
            "ζ = {zeta}: e equal {equal:.5}, unequal {unequal:.5}, clamped exact {exact:.5}, \
             textbook exp(-πζ/√(1-ζ²)) {:.5}; errors {:.2e}, {:.2e}, mass ratio {:.2e}",
            textbook_restitution(zeta),
            equal / exact - 1.0,
            unequal / exact - 1.0,
            unequal / equal - 1.0
        );
        for e in [equal, unequal] {
            assert!((e / exact - 1.0).abs() < tol, "ζ = {zeta}: e = {e}");
            // The clamp only removes the attractive tail, so e is above the textbook value.
            assert!(e > textbook_restitution(zeta));
        }
        // e depends on ζ only, not on the masses.
        assert!(
            (unequal / equal - 1.0).abs() < tol_mass,
            "ζ = {zeta}: e {unequal} (unequal masses) vs {equal} (equal)"
        );
    }
}

#[test]
fn sliding_disc_decelerates_at_mu_g_and_ends_rolling_at_two_thirds_v0() {
    let (radius, density, g, mu, v0) = (5.0, 2.0, 1e-4, 0.3, 0.01);
    let p = params(10.0, 0.3, mu, g);
    let mut disc = Particle::new([50.0, 0.0], radius, density);
    let m = disc.mass();
    // Start at the static overlap m g / k_n so the normal force is steady at m g.
    disc.pos[1] = radius - m * g / p.stiffness_normal;
    disc.vel = [v0, 0.0];
    let dt = p.contact_time(m) / 50.0;
    let domain = DemDomain {
        lx: 200.0,
        ly: 100.0,
        wall_x: false,
        wall_y: true,
    };
    let mut dem = Dem::new(vec![disc], p, domain);

    // Analytic sliding phase: v = v0 − μ g t, ω = −μ m g R t / I, slip ends at
    // t_s = v0 / (μ g (1 + m R² / I)) = v0 / (3 μ g).
    let t_slip = v0 / (3.0 * mu * g);
    let mut sliding = Vec::new();
    let mut t = 0.0;
    loop {
        let v = dem.particles[0].vel[0];
        dem.step(dt);
        assert_eq!(dem.contacts().len(), 1, "the disc stays on the floor");
        if !dem.contacts()[0].force.sliding {
            break;
        }
        sliding.push((t, v));
        t += dt;
        assert!(t < 3.0 * t_slip, "never stopped sliding");
    }
    // Least-squares slope of v(t) over the middle 80 % of the sliding phase.
    let n = sliding.len();
    let mid = &sliding[n / 10..n * 9 / 10];
    let (mt, mv) = mid
        .iter()
        .fold((0.0, 0.0), |(a, b), &(t, v)| (a + t, b + v));
    let (mt, mv) = (mt / mid.len() as f64, mv / mid.len() as f64);
    let (sxy, sxx) = mid.iter().fold((0.0, 0.0), |(a, b), &(t, v)| {
        (a + (t - mt) * (v - mv), b + (t - mt) * (t - mt))
    });
    let decel_ratio = -(sxy / sxx) / (mu * g);
    let slip_ratio = t / t_slip;

    // Let the tangential spring's oscillation die out, then read the rolling state.
    while t < 6.0 * t_slip {
        dem.step(dt);
        t += dt;
    }
    let d = &dem.particles[0];
    let v_ratio = d.vel[0] / v0;
    let roll = d.omega * radius / d.vel[0];
    eprintln!(
        "deceleration / (μ g) − 1 = {:.3e}, slip time / analytic − 1 = {:.3e}, \
         final v / (2/3 v0) − 1 = {:.3e}, ω R / v + 1 = {:.3e}; dt / t_slip = {:.2e}, {} steps",
        decel_ratio - 1.0,
        slip_ratio - 1.0,
        v_ratio / (2.0 / 3.0) - 1.0,
        roll + 1.0,
        dt / t_slip,
        (t / dt).round()
    );
    // Exact up to round-off: starting at the static overlap keeps F_n = m g with no ringing,
    // and semi-implicit Euler integrates the constant μ F_n exactly (measured 3e-14).
    // 1e-9 leaves room for round-off growth over the 2550 steps.
    assert!((decel_ratio - 1.0).abs() < 1e-9, "{decel_ratio}");
    // Slip ends on a whole step: the detected time is within dt/t_slip = 2.35e-3 of the
    // analytic one; measured 8.6e-4, bound ≈ 3×.
    assert!((slip_ratio - 1.0).abs() < 2.6e-3, "{slip_ratio}");
    // Exact up to round-off: contact forces conserve angular momentum about the contact
    // point step by step, m v R + I ω (measured 9e-15); 1e-9 as above.
    assert!((v_ratio / (2.0 / 3.0) - 1.0).abs() < 1e-9, "{v_ratio}");
    // Rolling to +x on a floor below is clockwise: ω = −v/R (measured exact; 1e-9 as above).
    assert!((roll + 1.0).abs() < 1e-9, "{roll}");
}

/// Runs a glancing collision and checks |F_t| ≤ μ F_n and F_t ⊥ n on every contact of every
/// step; returns (steps in contact, steps sliding).
fn glancing(particles: Vec<Particle>, mu: f64) -> (usize, usize) {
    let p = params(20.0, 0.2, mu, 0.0);
    let m_eff = particles.iter().map(|p| p.mass()).fold(f64::MAX, f64::min) / 2.0;
    let dt = p.contact_time(m_eff) / 50.0;
    let mut dem = Dem::new(particles, p, open_box(300.0, 300.0));
    let (mut contact_steps, mut sliding_steps) = (0, 0);
    for _ in 0..40_000 {
        dem.step(dt);
        for c in dem.contacts() {
            let f = c.force;
            let ft = f.tangential[0].hypot(f.tangential[1]);
            // Round-off only: the cap sets |F_t| = μ F_n exactly up to one rescaling.
            assert!(
                ft <= mu * f.normal * (1.0 + 1e-12) + 1e-300,
                "{ft} > μ {}",
                f.normal
            );
            assert!(contact::cross(c.normal, f.tangential).abs() >= ft * (1.0 - 1e-12));
            sliding_steps += f.sliding as usize;
        }
        contact_steps += !dem.contacts().is_empty() as usize;
    }
    (contact_steps, sliding_steps)
}

#[test]
fn tangential_force_never_exceeds_coulomb_limit_in_glancing_impacts() {
    let mu = 0.3;
    // A spinning disc grazing a fixed rock (impact parameter 0.8 of the contact distance).
    let mut a = Particle::new([100.0, 100.0], 5.0, 2.0);
    a.vel = [0.05, 0.0];
    a.omega = 0.01;
    let mut rock = Particle::new([125.0, 100.0 + 0.8 * 13.0], 8.0, 2.0);
    rock.fixed = true;
    let (touch, slide) = glancing(vec![a.clone(), rock], mu);
    eprintln!("disc–rock: {touch} contact steps, {slide} sliding");
    assert!(touch > 20 && slide > 0);

    // Two moving discs of different sizes, counter-spinning.
    let mut b = Particle::new([125.0, 100.0 + 0.6 * 9.0], 4.0, 3.0);
    b.vel = [-0.02, 0.01];
    b.omega = -0.02;
    let (touch, slide) = glancing(vec![a, b], mu);
    eprintln!("disc–disc: {touch} contact steps, {slide} sliding");
    assert!(touch > 20 && slide > 0);
}

#[test]
fn dropped_column_comes_to_rest_with_small_overlap() {
    // A single-file column in a shaft barely wider than the largest disc: the discs stack in
    // a zigzag between the walls, so none can roll away (there is no rolling resistance, and
    // a disc rolling freely on the floor would keep its kinetic energy).
    let (g, density, r_min, r_max, rows) = (1e-4, 2.4, 4.0, 5.0, 20);
    let lx = 2.0 * r_max + 1.0;
    let mut particles = Vec::new();
    // Deterministic polydisperse radii and an alternating stagger, so the column buckles
    // into a zigzag rather than balancing on a vertical line.
    let mut seed = 0.5_f64;
    for row in 0..rows {
        seed = (seed * 997.0 + 0.123).fract();
        let r = r_min + (r_max - r_min) * seed;
        let x = 0.5 * lx + if row % 2 == 0 { 0.5 } else { -0.5 };
        let y = r_max + 2.0 + row as f64 * (2.0 * r_max + 1.0);
        particles.push(Particle::new([x, y], r, density));
    }
    let m_max = Particle::new([0.0; 2], r_max, density).mass();
    let m_min = Particle::new([0.0; 2], r_min, density).mass();
    let top = particles.iter().map(|p| p.pos[1]).fold(0.0, f64::max);
    // The recipe of the module docs: overlap ≤ 1 % of the smallest radius under the weight of
    // the column (rows discs) and in an impact at the speed of a fall from the top.
    let k_n = contact::normal_stiffness_for(
        0.01 * r_min,
        m_max,
        rows as f64 * m_max * g,
        (2.0 * g * top).sqrt(),
    );
    let mut p = params(k_n, 0.3, 0.5, g);
    p.substeps = p.substeps_for(0.5 * m_min, 1.0, 50.0);
    let domain = DemDomain {
        lx,
        ly: top + 50.0,
        wall_x: true,
        wall_y: true,
    };
    let potential = |d: &Dem| {
        d.particles
            .iter()
            .map(|q| q.mass() * g * q.pos[1])
            .sum::<f64>()
    };
    let mut dem = Dem::new(particles, p, domain);
    let e0 = potential(&dem);
    let mut peak: f64 = 0.0;
    let mut ke_peak: f64 = 0.0;
    let dt = 1.0 / dem.params.substeps as f64;
    for _ in 0..5000 * dem.params.substeps {
        dem.step(dt);
        // Every DEM step: an impact lasts only ~50 of them.
        for c in dem.contacts() {
            let r = match c.key.partner {
                Partner::Disc(j) => dem.particles[j].radius.min(dem.particles[c.key.i].radius),
                Partner::Wall(_) | Partner::Rock => dem.particles[c.key.i].radius,
            };
            peak = peak.max(c.overlap / r);
        }
        ke_peak = ke_peak.max(dem.kinetic_energy());
    }
    let released = e0 - potential(&dem);
    let ke = dem.kinetic_energy();
    let final_overlap = dem.max_overlap_ratio();
    let speed = dem
        .particles
        .iter()
        .map(|q| q.vel[0].hypot(q.vel[1]))
        .fold(0.0, f64::max);
    let on_walls = dem
        .contacts()
        .iter()
        .filter(|c| matches!(c.key.partner, Partner::Wall(_)))
        .count();
    eprintln!(
        "k_n = {k_n:.1}, substeps {}, peak overlap/R {peak:.4e}, final {final_overlap:.4e}, \
         KE final/peak {:.3e}, KE / released PE {:.3e}, max speed {speed:.3e}, wall contacts \
         {on_walls}",
        dem.params.substeps,
        ke / ke_peak,
        ke / released
    );
    // The recipe targets 1 % for the worst case (a fall from the top onto the whole column's
    // weight); the actual impacts are slower. Measured peak 1.70e-3, at rest 1.21e-5 (the
    // walls carry most of the zigzag's weight); bounds ≈ 3×, inside the recipe's 1 %.
    assert!(peak < 5.1e-3, "peak overlap ratio {peak}");
    assert!(
        final_overlap < 3.6e-5,
        "final overlap ratio {final_overlap}"
    );
    // At rest: the kinetic energy decays to round-off (measured 2.2e-23 of the energy the fall
    // released). 1e-20: that floor moves with the order of the floating-point operations.
    assert!(ke < 1e-20 * released, "KE {ke} vs released {released}");
    assert!(released > 0.0 && on_walls > 0);
}

/// With `normal_force = "linear"` (Eq 6 exactly as written, no clamp) the restitution is the
/// textbook e = exp(−πζ/√(1−ζ²)) for equal and unequal masses.
#[test]
fn head_on_restitution_of_the_linear_law_is_textbook() {
    // The O(dt) error at 400 steps per contact, measured (both mass pairs) −3.7e-4 at
    // ζ = 0.1, +1.4e-3 and −3.6e-3 at 0.3, −1.7e-2 at 0.6; bounds ≈ 3×.
    for (zeta, tol) in [(0.1, 1.1e-3), (0.3, 1.1e-2), (0.6, 5e-2)] {
        let expected = textbook_restitution(zeta);
        for (a, b) in [((5.0, 2.0), (5.0, 2.0)), ((3.0, 2.5), (6.0, 1.5))] {
            let e = head_on_with(zeta, a, b, rockflow::dem::NormalForce::Linear);
            eprintln!(
                "linear law, ζ = {zeta}: e = {e:.5}, textbook {expected:.5}, error {:.2e}",
                e / expected - 1.0
            );
            assert!((e / expected - 1.0).abs() < tol, "ζ = {zeta}: e = {e}");
        }
    }
}

/// The DEM's kinetic energy is Σ ½ m |v|² + ½ I ω² over the moving discs, with m = ρπR² and
/// I = ½ m R² for a uniform disc; fixed rocks carry none.
#[test]
fn kinetic_energy_is_translational_plus_rotational_of_moving_discs() {
    let mut a = Particle::new([10.0, 10.0], 3.0, 2.0);
    a.vel = [0.01, -0.02];
    a.omega = 0.005;
    let mut b = Particle::new([30.0, 10.0], 2.0, 1.5);
    b.vel = [-0.03, 0.0];
    let mut rock = Particle::new([20.0, 30.0], 4.0, 1.0);
    rock.fixed = true;
    rock.vel = [1.0, 1.0];
    rock.omega = 1.0;
    let dem = Dem::new(
        vec![a, b, rock],
        params(1.0, 0.1, 0.5, 0.0),
        open_box(40.0, 40.0),
    );
    let disc = |rho: f64, r: f64, v: [f64; 2], w: f64| {
        let m = rho * PI * r * r;
        0.5 * m * (v[0] * v[0] + v[1] * v[1]) + 0.5 * (0.5 * m * r * r) * w * w
    };
    let want = disc(2.0, 3.0, [0.01, -0.02], 0.005) + disc(1.5, 2.0, [-0.03, 0.0], 0.0);
    let got = dem.kinetic_energy();
    assert!(
        (got - want).abs() <= 4.0 * f64::EPSILON * want,
        "{got} vs {want}"
    );
}
