//! The AVX2 kernels (`avx2`) against the scalar instantiation of the same operators, bit for
//! bit, on random cells; the rule for a CPU without AVX2 + FMA, and the random numbers of the
//! sample cells.

use super::avx2::{bingham_mrt_span, collide_covered_lanes, CoveredGroup, WIDTH};
use super::collision::{collide_with_rate, shear_inputs, CollisionKind, CollisionParams};
use super::geometry::Geometry;
use super::imb::{collide_covered, surface_velocity, CoveredCell, DiscState, NO_PARTICLE};
use super::rheology::bingham::BinghamCoefficients;
use super::rheology::ShearLaw;
use crate::domain::BoundaryKind;
use crate::lattice::Q;

/// Whether the AVX2 + FMA kernels can run here. Without them: panics when
/// `ROCKFLOW_REQUIRE_AVX2=1` is set (no AVX2 test may pass unrun there); elsewhere returns
/// false after writing `SKIPPED <test>` to the real stderr, which libtest does not capture,
/// so the skip shows in the test output (as `tests/common::gpu_available` does for the GPU).
pub fn avx2_fma_available() -> bool {
    let detected = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
    let require = std::env::var("ROCKFLOW_REQUIRE_AVX2").ok();
    let test = std::thread::current()
        .name()
        .unwrap_or("an AVX2 test")
        .to_string();
    match avx2_rule(detected, require.as_deref()) {
        Avx2Test::Run => true,
        Avx2Test::Fail => panic!(
            "{test}: this CPU lacks AVX2 + FMA, and ROCKFLOW_REQUIRE_AVX2=1 is set, so the \
             AVX2 tests must run"
        ),
        Avx2Test::Skip => {
            use std::io::Write;
            let _ = writeln!(
                std::io::stderr().lock(),
                "SKIPPED {test}: this CPU lacks AVX2 + FMA (ROCKFLOW_REQUIRE_AVX2=1 makes \
                 this a failure)"
            );
            false
        }
    }
}

/// What an AVX2 test does.
#[derive(Debug, PartialEq)]
enum Avx2Test {
    Run,
    Skip,
    Fail,
}

/// The rule of [`avx2_fma_available`], given whether the CPU has AVX2 + FMA and the value
/// of `ROCKFLOW_REQUIRE_AVX2`.
fn avx2_rule(detected: bool, require: Option<&str>) -> Avx2Test {
    match (detected, require == Some("1")) {
        (true, _) => Avx2Test::Run,
        (false, false) => Avx2Test::Skip,
        (false, true) => Avx2Test::Fail,
    }
}

/// Uniform numbers in [0, 1) from a xorshift64 generator started at `seed` (non-zero):
/// reproducible without a dependency.
pub fn xorshift(mut seed: u64) -> impl FnMut() -> f64 {
    move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The MRT parameters of the sample cells (the shipped cases' rates) at shear rate s_ν and
/// body acceleration a, shifted populations (ρ0 = 1).
fn mrt_params(s_nu: f32, accel: [f32; 2]) -> CollisionParams<f32> {
    CollisionParams {
        kind: CollisionKind::Mrt,
        s_e: 1.19,
        s_eps: 1.4,
        s_q: 1.2,
        s_nu,
        accel,
        rho0: 1.0,
    }
}

/// Without AVX2 the tests skip, unless ROCKFLOW_REQUIRE_AVX2=1 makes that a failure; with it
/// they run whatever the variable says.
#[test]
fn a_missing_avx2_skips_unless_required() {
    for require in [None, Some("0"), Some("1")] {
        assert_eq!(avx2_rule(true, require), Avx2Test::Run);
    }
    assert_eq!(avx2_rule(false, None), Avx2Test::Skip);
    assert_eq!(avx2_rule(false, Some("0")), Avx2Test::Skip);
    assert_eq!(avx2_rule(false, Some("1")), Avx2Test::Fail);
}

/// The fused kernel equals the generic per-cell path (shear inputs → scalar yield solve →
/// MRT collision) bit for bit, populations and rates, on random cells from the plug to far
/// beyond the yield stress, for the shipped cases' Bingham parameters.
#[test]
fn fused_kernel_is_bitwise_the_generic_path() {
    if !avx2_fma_available() {
        return;
    }
    let mut uniform = xorshift(0x9e37_79b9_7f4a_7c15u64);
    let mut cells_checked = 0;
    for (nu_p, tau0, m) in [(0.1, 8e-5, 1e5), (0.4, 2e-6, 1e8), (0.1, 8e-6, 1e5)] {
        let law = BinghamCoefficients::<f32>::new(nu_p, tau0, m);
        let p = mrt_params(1.0 / (3.0 * nu_p as f32 + 0.5), [3e-6, -1e-6]);
        // 203 cells: 25 vectors and one overlapping the last 5 of them.
        let len = 203;
        let input: Vec<Vec<f32>> = (0..Q)
            .map(|i| {
                (0..len)
                    .map(|k| {
                        // Shifted populations: δρ-sized deviations, the shear spanning
                        // 1e-9 to 1e-2 (a few cells exactly zero).
                        let scale = 10f64.powf(-9.0 + 7.0 * (k % 29) as f64 / 28.0);
                        if k % 31 == 0 {
                            0.0
                        } else {
                            (scale * (uniform() - 0.5) + 1e-3 * (i as f64 - 4.0) * scale) as f32
                        }
                    })
                    .collect()
            })
            .collect();
        let input_ref: [&[f32]; Q] = std::array::from_fn(|i| input[i].as_slice());
        let mut out = vec![vec![f32::NAN; len]; Q];
        let mut rates = vec![f32::NAN; len];
        let done = {
            let mut out_ref: [&mut [f32]; Q] = {
                let mut it = out.iter_mut();
                std::array::from_fn(|_| it.next().unwrap().as_mut_slice())
            };
            // SAFETY: avx2 and fma were detected above.
            unsafe { bingham_mrt_span(&input_ref, &mut out_ref, &mut rates, &p, &law) }
        };
        assert_eq!(done, len);
        // The sample spans the plug (s_ν below half the plastic rate; at zero shear 0.3 % to
        // 25 % of it for these sets) and the yielded fluid (s_ν above 80 % of it), so both
        // branches of the series and several Newton steps ran.
        let plug = rates[..done].iter().filter(|&&s| s < 0.5 * p.s_nu).count();
        let yielded = rates[..done].iter().filter(|&&s| s > 0.8 * p.s_nu).count();
        assert!(
            plug >= 20 && yielded >= 20,
            "plug {plug}, yielded {yielded} of {done}"
        );
        for k in 0..done {
            let mut f: [f32; Q] = std::array::from_fn(|i| input[i][k]);
            let (rho, pxx, pxy) = shear_inputs(&f, &p);
            let s_nu = law.relaxation_rate(rho, pxx, pxy).0;
            collide_with_rate(&mut f, &p, s_nu);
            assert_eq!(rates[k].to_bits(), s_nu.to_bits(), "cell {k}: rate");
            for i in 0..Q {
                assert_eq!(out[i][k].to_bits(), f[i].to_bits(), "cell {k}, f_{i}");
            }
            cells_checked += 1;
        }
    }
    assert_eq!(cells_checked, 3 * 203);
    // A span shorter than a vector is left to the generic path.
    let law = BinghamCoefficients::<f32>::new(0.1, 8e-5, 1e5);
    let p = mrt_params(1.25, [0.0; 2]);
    let input = [[0.0f32; 7]; Q];
    let mut out = [[0.0f32; 7]; Q];
    let mut rates = [0.0f32; 7];
    let input_ref: [&[f32]; Q] = std::array::from_fn(|i| &input[i][..]);
    let mut out_ref: [&mut [f32]; Q] = {
        let mut it = out.iter_mut();
        std::array::from_fn(|_| &mut it.next().unwrap()[..])
    };
    // SAFETY: avx2 and fma were detected above.
    let done = unsafe { bingham_mrt_span(&input_ref, &mut out_ref, &mut rates, &p, &law) };
    assert_eq!(done, 0);
}

/// The lanes equal the scalar `collide_covered` bit for bit, populations
/// and slot forces, on random cells: one slot, two slots (ΣB above and below 1), wholly
/// covered cells, moving and rotating discs.
#[test]
fn lanes_are_bitwise_the_scalar_collision() {
    if !avx2_fma_available() {
        return;
    }
    let mut uniform = xorshift(0x2545_f491_4f6c_dd1du64);
    let geo = Geometry::new(
        40,
        30,
        BoundaryKind::Periodic,
        BoundaryKind::Wall,
        Vec::new(),
    );
    let discs: Vec<DiscState> = (0..5)
        .map(|k| DiscState {
            pos: [4.0 + 7.3 * k as f64, 3.0 + 5.1 * k as f64],
            vel: [1e-3 * (k as f64 - 2.0), -7e-4 * k as f64],
            omega: 2e-4 * (k as f64 - 1.5),
            radius: 3.0,
        })
        .collect();
    let p = mrt_params(1.25, [3e-6, -1e-6]);
    let (mut kinds, mut over_one) = ([0usize; 3], 0);
    for group in 0..40 {
        let mut g = CoveredGroup::default();
        let mut cells = Vec::new();
        for l in 0..WIDTH {
            let (x, y) = ((group * 3 + l * 5) % 40, (group + l) % 30);
            let f: [f32; Q] =
                std::array::from_fn(|i| (1e-3 * (uniform() - 0.5) + 1e-4 * i as f64) as f32);
            let s_nu = (0.05 + 1.8 * uniform()) as f32;
            let mut fluid = f;
            collide_with_rate(&mut fluid, &p, s_nu);
            let kind = (group + l) % 3;
            kinds[kind] += 1;
            let ids = match kind {
                0 => [(l % 5) as u32, NO_PARTICLE],
                _ => [(l % 5) as u32, ((l + 2) % 5) as u32],
            };
            let eps = match kind {
                // Wholly covered by one disc.
                0 if l % 2 == 0 => [1.0, 0.0],
                0 => [uniform() as f32, 0.0],
                _ => [uniform() as f32, uniform() as f32],
            };
            let cell = CoveredCell {
                x: x as u32,
                ids,
                eps,
                force: [[f64::NAN; 3]; 2],
            };
            for i in 0..Q {
                g.f[i][l] = f[i];
                g.fluid[i][l] = fluid[i];
            }
            g.s_nu[l] = s_nu;
            g.full[l] = cell.fully_covered();
            for s in 0..2 {
                g.present[s][l] = ids[s] != NO_PARTICLE;
                g.eps[s][l] = eps[s];
                if ids[s] != NO_PARTICLE {
                    let centre = [x as f64 + 0.5, y as f64 + 0.5];
                    let (_, us) = surface_velocity::<f32>(&discs[ids[s] as usize], centre, &geo);
                    g.us[s][0][l] = us[0];
                    g.us[s][1][l] = us[1];
                }
            }
            cells.push((cell, y, f, fluid, s_nu));
        }
        // SAFETY: avx2 and fma were detected above.
        let r = unsafe { collide_covered_lanes(&g, &p) };
        for (l, (mut cell, y, mut f, fluid, s_nu)) in cells.into_iter().enumerate() {
            if !cell.fully_covered() {
                let tmh = 1.0 / s_nu - 0.5;
                let b: f32 = (0..2)
                    .filter(|&s| cell.ids[s] != NO_PARTICLE)
                    .map(|s| cell.eps[s] * tmh / ((1.0 - cell.eps[s]) + tmh))
                    .sum();
                over_one += usize::from(b > 1.0);
            }
            collide_covered(&mut f, &fluid, &p, s_nu, &mut cell, y, &discs, &geo);
            for i in 0..Q {
                assert_eq!(
                    r.f[i][l].to_bits(),
                    f[i].to_bits(),
                    "group {group} lane {l} f_{i}"
                );
            }
            for s in 0..2 {
                for a in 0..2 {
                    let lane = r.force[s][a][l] as f64;
                    assert_eq!(
                        lane.to_bits(),
                        cell.force[s][a].to_bits(),
                        "group {group} lane {l} slot {s} force {a}"
                    );
                }
            }
        }
    }
    assert!(kinds.iter().all(|&k| k >= 50), "{kinds:?}");
    assert!(over_one >= 10, "ΣB > 1 in {over_one} cells");
}
