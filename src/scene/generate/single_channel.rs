//! The single-channel scene of the paper's §4.1 (Fig 8): a box with side walls at x = 0 and
//! x = width and periodic y, two fixed rocks at mid-height, one against each side wall, whose
//! gap is exactly Ar·d, and moving discs of diameter d packed at φ_s over the free area.
//!
//! Two layouts ([`RockLayout`]):
//! - touching the walls (the default): each rock has diameter D = (width − Ar·d)/2 and is
//!   centred at x = D/2 and x = width − D/2, so it touches its wall (the half-way bounce-back
//!   wall is taken as the line itself);
//! - centred on the walls: half-discs of diameter D = width − Ar·d centred at x = 0 and
//!   x = width (the halves outside the domain do not exist for the fluid).
//!
//! Either way the gap between them is Ar·d. When Ar·d ≥ width the rocks vanish — the paper's Ar range ends at width/d = 10 for this reason —
//! and `rocks = false` gives the no-rock reference with the same packing procedure.

use super::packing::{pack_discs, WALL_CLEARANCE};
use super::{Disc, GenerateError, GeneratedScene};

/// Where the two rocks sit (the case's `scene.rock_layout`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RockLayout {
    /// Whole discs of diameter (width − gap)/2, each touching its side wall.
    TouchingWalls,
    /// Half-discs centred on the side walls, diameter width − gap.
    CentredOnWalls,
}

/// Parameters of [`single_channel`]; lengths in lattice cells.
#[derive(Clone, Debug, PartialEq)]
pub struct SingleChannelParams {
    /// Gap width over moving-disc diameter, Ar = d_gap / d (paper eq. 13).
    pub ar: f64,
    /// Moving-disc area over free area, in [0, 0.6].
    pub phi_s: f64,
    /// Diameter d of the moving discs.
    pub particle_diameter: f64,
    pub width: usize,
    pub height: usize,
    pub seed: u64,
    /// false: the no-rock reference (same packing, no rocks).
    pub rocks: bool,
    /// Where the rocks sit.
    pub rock_layout: RockLayout,
}

/// Largest φ_s accepted by the generators.
pub const PHI_S_MAX: f64 = 0.6;

/// Builds the single-channel scene; see the module docs.
pub fn single_channel(p: &SingleChannelParams) -> Result<GeneratedScene, GenerateError> {
    if !(p.ar.is_finite() && p.ar > 0.0) {
        return Err(GenerateError::bad("ar", p.ar, "must be finite and > 0"));
    }
    check_common(p.phi_s, p.particle_diameter, p.width, p.height)?;
    let (w, h, d) = (p.width as f64, p.height as f64, p.particle_diameter);
    let gap = p.ar * d;
    let rocks = if p.rocks && gap < w {
        let (diameter, formula) = match p.rock_layout {
            RockLayout::TouchingWalls => (0.5 * (w - gap), "(width − ar·d)/2"),
            RockLayout::CentredOnWalls => (w - gap, "width − ar·d"),
        };
        if diameter > h {
            return Err(GenerateError::bad(
                "ar",
                p.ar,
                format!(
                    "the rocks' diameter {formula} = {diameter} exceeds height {}",
                    p.height
                ),
            ));
        }
        let r = 0.5 * diameter;
        // Centre of the left rock; the right one mirrors it.
        let x = match p.rock_layout {
            RockLayout::TouchingWalls => r,
            RockLayout::CentredOnWalls => 0.0,
        };
        vec![
            Disc {
                x,
                y: 0.5 * h,
                radius: r,
            },
            Disc {
                x: w - x,
                y: 0.5 * h,
                radius: r,
            },
        ]
    } else {
        Vec::new()
    };
    let gap = if rocks.is_empty() { w } else { gap };
    let (particles, phi_s_reached) = pack_discs(w, h, &rocks, d, p.phi_s, true, p.seed)?;
    Ok(GeneratedScene {
        width: p.width,
        height: p.height,
        rocks,
        particles,
        phi_s_reached,
        gap,
    })
}

/// Checks shared by the generators: φ_s range, disc diameter, domain size.
pub(crate) fn check_common(
    phi_s: f64,
    d: f64,
    width: usize,
    height: usize,
) -> Result<(), GenerateError> {
    if !(0.0..=PHI_S_MAX).contains(&phi_s) {
        return Err(GenerateError::bad(
            "phi_s",
            phi_s,
            format!("must be in [0, {PHI_S_MAX}]"),
        ));
    }
    if !(d.is_finite() && d > 0.0) {
        return Err(GenerateError::bad(
            "particle_diameter",
            d,
            "must be finite and > 0",
        ));
    }
    if width == 0 {
        return Err(GenerateError::bad("width", width, "must be > 0"));
    }
    if height == 0 {
        return Err(GenerateError::bad("height", height, "must be > 0"));
    }
    if d + 2.0 * WALL_CLEARANCE > width as f64 {
        return Err(GenerateError::bad(
            "particle_diameter",
            d,
            format!("a disc plus wall clearance does not fit across width {width}"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::packing::check::assert_valid_packing;
    use super::super::packing::PHI_TOLERANCE;
    use super::*;

    fn params(ar: f64, phi_s: f64) -> SingleChannelParams {
        SingleChannelParams {
            ar,
            phi_s,
            particle_diameter: 8.0,
            width: 80,
            height: 100,
            seed: 2019,
            rocks: true,
            rock_layout: RockLayout::TouchingWalls,
        }
    }

    const ARS: [f64; 12] = [1.3, 1.5, 1.7, 1.9, 2.0, 2.5, 3.0, 3.5, 4.0, 6.0, 8.0, 9.9];

    #[test]
    fn paper_grid_reaches_phi_without_overlap() {
        for phi_s in [0.25, 0.35, 0.46] {
            for ar in ARS.iter().copied().chain([10.0]) {
                let s = single_channel(&params(ar, phi_s)).unwrap();
                assert!(
                    (s.phi_s_reached - phi_s).abs() <= PHI_TOLERANCE,
                    "ar {ar} phi_s {phi_s}: reached {}",
                    s.phi_s_reached
                );
                assert!(s.particles.iter().all(|q| q.radius == 4.0));
                assert_valid_packing(80.0, 100.0, &s.rocks, &s.particles, true);
            }
        }
    }

    #[test]
    fn rocks_touch_the_walls_and_leave_the_exact_gap() {
        for ar in ARS {
            let s = single_channel(&params(ar, 0.35)).unwrap();
            let [a, b] = [s.rocks[0], s.rocks[1]];
            assert_eq!(a.radius, b.radius);
            assert!((a.x - a.radius).abs() < 1e-12, "left rock touches x = 0");
            assert!(
                (b.x + b.radius - 80.0).abs() < 1e-12,
                "right rock touches x = 80"
            );
            assert_eq!((a.y, b.y), (50.0, 50.0));
            let gap = (b.x - b.radius) - (a.x + a.radius);
            assert!((gap - ar * 8.0).abs() < 1e-12, "ar {ar}: gap {gap}");
            assert!((s.gap - ar * 8.0).abs() < 1e-12);
        }
    }

    #[test]
    fn half_rocks_centred_on_the_walls_leave_the_exact_gap() {
        for ar in ARS {
            let mut p = params(ar, 0.35);
            p.rock_layout = RockLayout::CentredOnWalls;
            let s = single_channel(&p).unwrap();
            let [a, b] = [s.rocks[0], s.rocks[1]];
            assert_eq!((a.x, b.x), (0.0, 80.0), "centred on the walls");
            assert_eq!(a.radius, b.radius);
            let gap = (b.x - b.radius) - (a.x + a.radius);
            assert!((gap - ar * 8.0).abs() < 1e-12, "ar {ar}: gap {gap}");
            // Diameter W − gap: twice the touching layout's.
            assert!((2.0 * a.radius - (80.0 - ar * 8.0)).abs() < 1e-12);
            assert!((s.phi_s_reached - 0.35).abs() <= PHI_TOLERANCE);
            assert_valid_packing(80.0, 100.0, &s.rocks, &s.particles, true);
        }
        // Diameter W − gap = 80 − 1.3·8 = 69.6 > height 60: named.
        let mut p = params(1.3, 0.25);
        p.rock_layout = RockLayout::CentredOnWalls;
        p.height = 60;
        let e = single_channel(&p).unwrap_err().to_string();
        assert!(
            e.starts_with("ar = ") && e.contains("width − ar·d = 69.6"),
            "{e}"
        );
    }

    #[test]
    fn rocks_vanish_at_ar_width_over_d_and_on_request() {
        let s = single_channel(&params(10.0, 0.46)).unwrap();
        assert!(s.rocks.is_empty());
        assert_eq!(s.gap, 80.0);
        let mut p = params(1.5, 0.46);
        p.rocks = false;
        let s = single_channel(&p).unwrap();
        assert!(s.rocks.is_empty());
        assert_eq!(s.gap, 80.0);
        assert!((s.phi_s_reached - 0.46).abs() <= PHI_TOLERANCE);
        assert_valid_packing(80.0, 100.0, &[], &s.particles, true);
    }

    #[test]
    fn same_seed_same_scene() {
        let a = single_channel(&params(1.7, 0.46)).unwrap();
        assert_eq!(a, single_channel(&params(1.7, 0.46)).unwrap());
        let mut p = params(1.7, 0.46);
        p.seed += 1;
        assert_ne!(a.particles, single_channel(&p).unwrap().particles);
    }

    #[test]
    fn bad_parameters_are_named() {
        let msg = |p: SingleChannelParams| single_channel(&p).unwrap_err().to_string();
        assert!(msg(params(0.0, 0.3)).starts_with("ar = "));
        assert!(msg(params(f64::NAN, 0.3)).starts_with("ar = "));
        assert!(msg(params(1.5, 0.7)).starts_with("phi_s = "));
        assert!(msg(params(1.5, -0.1)).starts_with("phi_s = "));
        let mut p = params(1.5, 0.3);
        p.particle_diameter = 0.0;
        assert!(msg(p).starts_with("particle_diameter = "));
        let mut p = params(1.5, 0.3);
        p.width = 0;
        assert!(msg(p).starts_with("width = "));
        let mut p = params(1.5, 0.3);
        p.height = 30;
        assert!(msg(p).starts_with("ar = "), "rocks taller than the domain");
    }
}
