//! Pure geometry generators for the paper's §4 scenes (Chen et al. 2019): the single channel
//! between two rocks (§4.1, Fig 8) and a staggered rockfill with a chosen number of narrow
//! channels (§4.2), plus the disc packing and the throat finder they share.
//!
//! Everything is in lattice cells, origin at the lower-left corner of the domain, x across
//! (side walls at x = 0 and x = width), y along the flow (0..height, periodic in both scenes).
//! Nothing here touches the rest of the crate: the generators return plain discs that a case
//! writer turns into fixed obstacles and moving particles.
//!
//! Randomness comes only from `ChaCha8Rng::seed_from_u64(seed)`, whose stream is documented
//! to be reproducible across versions; the conversions to floats and indices are written out
//! below (not taken from `rand`), so a seed gives the same scene on any platform and version.

pub mod packing;
pub mod porous;
pub mod rockfill;
pub mod single_channel;
pub mod throats;

pub use packing::{pack_discs, DISC_CLEARANCE, WALL_CLEARANCE};
pub use porous::{porous, PorousParams};
pub use rockfill::{rockfill, RockShape, Rockfill, RockfillParams};
pub use single_channel::{single_channel, RockLayout, SingleChannelParams};
pub use throats::{find_polygon_throats, find_throats, Side, Throat};

use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A disc: centre (x, y) and radius, lattice cells.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disc {
    pub x: f64,
    pub y: f64,
    pub radius: f64,
}

/// A generated scene: fixed rocks and moving discs, lattice units.
#[derive(Clone, Debug, PartialEq)]
pub struct GeneratedScene {
    pub width: usize,
    pub height: usize,
    /// Fixed discs.
    pub rocks: Vec<Disc>,
    /// Moving discs, all of diameter d.
    pub particles: Vec<Disc>,
    /// moving-disc area / free area (domain area minus the rocks' area inside the domain)
    pub phi_s_reached: f64,
    /// the narrowest gap the rocks leave (single channel: the gap between the two rocks), cells
    pub gap: f64,
}

/// Why a scene could not be generated; every message names the offending parameter.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    #[error("{name} = {value}: {reason}")]
    BadParameter {
        name: &'static str,
        value: String,
        reason: String,
    },
    #[error(
        "phi_s: cannot reach the target {target:.4} within 0.02, reached {reached:.4} \
         ({placed} discs of diameter {diameter} fit)"
    )]
    PhiNotReached {
        target: f64,
        reached: f64,
        placed: usize,
        diameter: f64,
    },
    #[error("narrow_channels = {requested}: {reason}")]
    NarrowChannels { requested: usize, reason: String },
}

impl GenerateError {
    pub(crate) fn bad(name: &'static str, value: impl ToString, reason: impl Into<String>) -> Self {
        GenerateError::BadParameter {
            name,
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

/// Seeded random numbers with conversions that do not depend on any `rand` version.
pub(crate) struct Rng(ChaCha8Rng);

impl Rng {
    pub(crate) fn new(seed: u64) -> Rng {
        Rng(ChaCha8Rng::seed_from_u64(seed))
    }

    /// Uniform in [0, 1), 53 random bits.
    pub(crate) fn uniform(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub(crate) fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform integer in 0..n (n > 0), without modulo bias.
    pub(crate) fn below(&mut self, n: usize) -> usize {
        let n = n as u64;
        let zone = u64::MAX - u64::MAX % n;
        loop {
            let x = self.0.next_u64();
            if x < zone {
                return (x % n) as usize;
            }
        }
    }

    /// Fisher–Yates shuffle.
    pub(crate) fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i + 1);
            v.swap(i, j);
        }
    }
}

/// Area of a disc inside the rectangle [x0, x1] × [y0, y1], exact (piecewise analytic
/// integral of the chord length). Infinite y bounds give the area inside a vertical strip.
pub fn disc_area_in_rect(disc: &Disc, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
    let r = disc.radius;
    if r <= 0.0 {
        return 0.0;
    }
    let (cx, cy) = (disc.x, disc.y);
    let (a, b) = ((cx - r).max(x0), (cx + r).min(x1));
    if b <= a {
        return 0.0;
    }
    // Between these abscissae the chord's clipping by y0/y1 does not change form, so the
    // integrand is c + k·s(x) with s the half chord.
    let mut cuts = vec![a, b];
    for t in [y0 - cy, y1 - cy] {
        if t.abs() < r {
            let h = (r * r - t * t).sqrt();
            for x in [cx - h, cx + h] {
                if x > a && x < b {
                    cuts.push(x);
                }
            }
        }
    }
    cuts.sort_by(|p, q| p.total_cmp(q));
    let half = |x: f64| (r * r - (x - cx) * (x - cx)).max(0.0).sqrt();
    // Primitive of the half chord s(x) = sqrt(r² − (x − cx)²).
    let prim = |x: f64| {
        let u = ((x - cx) / r).clamp(-1.0, 1.0);
        0.5 * r * r * (u * (1.0 - u * u).max(0.0).sqrt() + u.asin())
    };
    let mut area = 0.0;
    for w in cuts.windows(2) {
        let (xa, xb) = (w[0], w[1]);
        if xb <= xa {
            continue;
        }
        let s = half(0.5 * (xa + xb));
        // hi = min(y1, cy + s), lo = max(y0, cy − s): each is a constant or ±s.
        let (hc, hk) = if cy + s <= y1 { (cy, 1.0) } else { (y1, 0.0) };
        let (lc, lk) = if cy - s >= y0 { (cy, -1.0) } else { (y0, 0.0) };
        if (hc + hk * s) - (lc + lk * s) <= 0.0 {
            continue;
        }
        let k = hk - lk;
        area += (hc - lc) * (xb - xa) + k * (prim(xb) - prim(xa));
    }
    area
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn rng_is_reproducible_and_in_range() {
        let (mut a, mut b) = (Rng::new(7), Rng::new(7));
        for _ in 0..1000 {
            let u = a.uniform();
            assert_eq!(u, b.uniform());
            assert!((0.0..1.0).contains(&u));
            assert!(a.below(5) < 5);
            b.below(5);
        }
        let mut v: Vec<usize> = (0..20).collect();
        Rng::new(1).shuffle(&mut v);
        let mut w = v.clone();
        w.sort();
        assert_eq!(w, (0..20).collect::<Vec<_>>());
        assert_ne!(v, w, "a 20-element shuffle should move something");
    }

    #[test]
    fn disc_area_in_rect_matches_known_cases() {
        let d = Disc {
            x: 0.0,
            y: 0.0,
            radius: 2.0,
        };
        let full = PI * 4.0;
        let inf = f64::INFINITY;
        assert!((disc_area_in_rect(&d, -5.0, 5.0, -5.0, 5.0) - full).abs() < 1e-12);
        assert!((disc_area_in_rect(&d, 0.0, 5.0, -5.0, 5.0) - full / 2.0).abs() < 1e-12);
        assert!((disc_area_in_rect(&d, 0.0, 5.0, 0.0, 5.0) - full / 4.0).abs() < 1e-12);
        assert!((disc_area_in_rect(&d, -inf, inf, -inf, inf) - full).abs() < 1e-12);
        assert_eq!(disc_area_in_rect(&d, 3.0, 5.0, -5.0, 5.0), 0.0);
        // Segment beyond x = 1: r²·acos(1/r) − 1·sqrt(r² − 1).
        let seg = 4.0 * (0.5f64).acos() - 3f64.sqrt();
        assert!((disc_area_in_rect(&d, -5.0, 1.0, -inf, inf) - (full - seg)).abs() < 1e-12);
        // Brute-force check of an awkward clip against a fine grid.
        let (x0, x1, y0, y1) = (-1.3, 1.7, -0.4, 3.0);
        let n = 2000;
        let mut hits = 0usize;
        for i in 0..n {
            for j in 0..n {
                let x = x0 + (x1 - x0) * (i as f64 + 0.5) / n as f64;
                let y = y0 + (y1 - y0) * (j as f64 + 0.5) / n as f64;
                if x * x + y * y < 4.0 {
                    hits += 1;
                }
            }
        }
        let brute = hits as f64 * (x1 - x0) * (y1 - y0) / (n * n) as f64;
        assert!((disc_area_in_rect(&d, x0, x1, y0, y1) - brute).abs() < 2e-3);
    }
}
