//! The partially saturated collision (paper Eq 7, `imb::collide_covered` and
//! `imb::collide_fully_covered`) of 8 covered cells at once in AVX2 lanes, f32. The caller
//! gathers each cell's streamed populations, its plain collision, s_ν, the slots' ε and the
//! discs' surface velocities into a [`CoveredGroup`] (one cell per lane), and scatters the
//! populations and the slot forces back; the torque (f64) stays with it.
//!
//! Bitwise the scalar code: the same operations in the same order (no FMA contraction, the
//! identity operations kept, as in `fused_avx2`), and lane masks where the scalar code
//! branches: an empty slot adds nothing, B is renormalised only where ΣB > 1, and a cell wholly
//! inside one disc takes f_pre + Ω^s with B = 1 (`collide_fully_covered`). Tested against the
//! scalar functions on random cells (`tests`) and through every coupled test that compares
//! runs.

use super::collision::CollisionParams;
use super::fused_avx2::{macroscopic, MrtConstants, F8, WIDTH};
use crate::lattice::{C, OPPOSITE, Q, W};

/// Up to 8 covered cells, one per lane; lanes beyond the cells are padding (finite values,
/// no slot), whose results the caller drops.
#[derive(Clone, Copy)]
pub struct CoveredGroup {
    /// Streamed populations f_i.
    pub f: [[f32; WIDTH]; Q],
    /// The plain collision of the same cell at rate s_ν (unused where `full`).
    pub fluid: [[f32; WIDTH]; Q],
    pub s_nu: [f32; WIDTH],
    /// ε of each slot.
    pub eps: [[f32; WIDTH]; 2],
    /// Whether each slot holds a disc.
    pub present: [[bool; WIDTH]; 2],
    /// Wholly inside the disc of slot 0 (`CoveredCell::fully_covered`).
    pub full: [bool; WIDTH],
    /// The surface velocity (x, y) of each slot's disc at the cell centre.
    pub us: [[[f32; WIDTH]; 2]; 2],
}

impl Default for CoveredGroup {
    fn default() -> Self {
        CoveredGroup {
            f: [[0.0; WIDTH]; Q],
            fluid: [[0.0; WIDTH]; Q],
            s_nu: [1.0; WIDTH],
            eps: [[0.0; WIDTH]; 2],
            present: [[false; WIDTH]; 2],
            full: [false; WIDTH],
            us: [[[0.0; WIDTH]; 2]; 2],
        }
    }
}

/// The post-collision populations and the (fx, fy) each slot's disc receives, in f32 as the
/// scalar code computes them before widening (zero for an empty slot).
pub struct CoveredResult {
    pub f: [[f32; WIDTH]; Q],
    pub force: [[[f32; WIDTH]; 2]; 2],
}

/// `collision::equilibrium_shifted` on 8 lanes.
#[inline(always)]
fn equilibrium_shifted(drho: F8, rho: F8, ux: F8, uy: F8) -> [F8; Q] {
    let u2 = ux * ux + uy * uy;
    let mut feq = [F8::splat(0.0); Q];
    for i in 0..Q {
        let cu = F8::splat(C[i][0] as f32) * ux + F8::splat(C[i][1] as f32) * uy;
        feq[i] = F8::splat(W[i] as f32)
            * (drho + rho * (F8::splat(3.0) * cu + F8::splat(4.5) * cu * cu - F8::splat(1.5) * u2));
    }
    feq
}

/// The partially saturated collision of a group of covered cells.
///
/// # Safety
/// The processor must have AVX2 and FMA (`is_x86_feature_detected!`).
#[target_feature(enable = "avx2,fma")]
pub unsafe fn collide_covered_lanes(g: &CoveredGroup, p: &CollisionParams<f32>) -> CoveredResult {
    let consts = MrtConstants::new(p);
    let one = F8::splat(1.0);
    let zero = F8::splat(0.0);
    // Plain loops, no closures: see `fused_avx2`.
    let mut f_pre = [zero; Q];
    for i in 0..Q {
        f_pre[i] = F8::load(&g.f[i]);
    }
    let mac = macroscopic(&f_pre, &consts);
    let (drho, rho) = (mac.drho, mac.rho);
    let feq_fluid = equilibrium_shifted(drho, rho, mac.ux, mac.uy);
    let full = F8::mask(&g.full);
    let present = [F8::mask(&g.present[0]), F8::mask(&g.present[1])];
    // imb::collide_covered: B of each slot, renormalised where ΣB > 1.
    let tau_minus_half = one / F8::load(&g.s_nu) - F8::splat(0.5);
    let mut b = [zero; 2];
    for s in 0..2 {
        let eps = F8::load(&g.eps[s]);
        let bs = eps * tau_minus_half / ((one - eps) + tau_minus_half);
        b[s] = F8::select(present[s], bs, zero);
    }
    let total = b[0] + b[1];
    let over = total.gt(one);
    for bs in &mut b {
        *bs = F8::select(over, *bs / total, *bs);
    }
    let keep = one - (b[0] + b[1]);
    let mut f = [zero; Q];
    for i in 0..Q {
        let blended = f_pre[i] + keep * (F8::load(&g.fluid[i]) - f_pre[i]);
        // collide_fully_covered: f_pre, then Ω^s with B = 1.
        f[i] = F8::select(full, f_pre[i], blended);
    }
    b[0] = F8::select(full, one, b[0]);
    let mut force = [[[0.0; WIDTH]; 2]; 2];
    for s in 0..2 {
        // SolidSide::add_collision.
        let us = [F8::load(&g.us[s][0]), F8::load(&g.us[s][1])];
        let feq_solid = equilibrium_shifted(drho, rho, us[0], us[1]);
        let (mut mx, mut my) = (zero, zero);
        for i in 0..Q {
            let omega_s = f_pre[OPPOSITE[i]] - f_pre[i] + feq_solid[i] - feq_fluid[OPPOSITE[i]];
            let term = b[s] * omega_s;
            f[i] = F8::select(present[s], f[i] + term, f[i]);
            mx = mx + term * F8::splat(C[i][0] as f32);
            my = my + term * F8::splat(C[i][1] as f32);
        }
        let fx = -mx + b[s] * rho * consts.accel[0];
        let fy = -my + b[s] * rho * consts.accel[1];
        F8::select(present[s], fx, zero).store(&mut force[s][0]);
        F8::select(present[s], fy, zero).store(&mut force[s][1]);
    }
    let mut out = [[0.0; WIDTH]; Q];
    for i in 0..Q {
        f[i].store(&mut out[i]);
    }
    CoveredResult { f: out, force }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::BoundaryKind;
    use crate::fluid::avx2_tests::{avx2_fma_available, xorshift};
    use crate::fluid::collision::{collide_with_rate, CollisionKind};
    use crate::fluid::geometry::Geometry;
    use crate::fluid::imb::{
        collide_covered, collide_fully_covered, surface_velocity, CoveredCell, DiscState,
        NO_PARTICLE,
    };

    /// The lanes equal `collide_covered` / `collide_fully_covered` bit for bit, populations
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
        let p = CollisionParams::<f32> {
            kind: CollisionKind::Mrt,
            s_e: 1.19,
            s_eps: 1.4,
            s_q: 1.2,
            s_nu: 1.25,
            accel: [3e-6, -1e-6],
            rho0: 1.0,
        };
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
                        let (_, us) =
                            surface_velocity::<f32>(&discs[ids[s] as usize], centre, &geo);
                        g.us[s][0][l] = us[0];
                        g.us[s][1][l] = us[1];
                    }
                }
                cells.push((cell, y, f, fluid, s_nu));
            }
            // SAFETY: avx2 and fma were detected above.
            let r = unsafe { collide_covered_lanes(&g, &p) };
            for (l, (mut cell, y, mut f, fluid, s_nu)) in cells.into_iter().enumerate() {
                if cell.fully_covered() {
                    collide_fully_covered(&mut f, &p, &mut cell, y, &discs, &geo);
                } else {
                    let tmh = 1.0 / s_nu - 0.5;
                    let b: f32 = (0..2)
                        .filter(|&s| cell.ids[s] != NO_PARTICLE)
                        .map(|s| cell.eps[s] * tmh / ((1.0 - cell.eps[s]) + tmh))
                        .sum();
                    over_one += usize::from(b > 1.0);
                    collide_covered(&mut f, &fluid, &p, s_nu, &mut cell, y, &discs, &geo);
                }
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
}
