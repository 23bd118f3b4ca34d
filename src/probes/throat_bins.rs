//! A cell list of the throats, so the throat meter tests each disc's step against the few
//! throats near it instead of all of them: O(discs) per sample instead of O(discs × throats).
//!
//! Each throat is registered in every bin its segment's bounding box, grown by the bin side
//! `cell`, overlaps (rows wrapped on a periodic y). A disc moving from p by d with |d| ≤ cell
//! stays within `cell` of p, so any throat it crosses lies in p's bin; a longer step (rare: a
//! disc moves far less than a cell per sample) is tested against every throat.

use crate::scene::generate::Throat;

pub struct ThroatBins {
    cell: f64,
    cols: usize,
    rows: usize,
    height: f64,
    periodic: bool,
    bins: Vec<Vec<u32>>,
}

impl ThroatBins {
    /// Bins of side about `cell` over [0, width] × [0, height].
    pub fn new(throats: &[Throat], width: f64, height: f64, periodic: bool, cell: f64) -> Self {
        let cols = ((width / cell).floor() as usize).max(1);
        let rows = ((height / cell).floor() as usize).max(1);
        let cell = (width / cols as f64).max(height / rows as f64);
        let mut b = ThroatBins {
            cell,
            cols,
            rows,
            height,
            periodic,
            bins: vec![Vec::new(); cols * rows],
        };
        for (k, t) in throats.iter().enumerate() {
            let (x0, x1) = (t.p0[0].min(t.p1[0]) - cell, t.p0[0].max(t.p1[0]) + cell);
            let (y0, y1) = (t.p0[1].min(t.p1[1]) - cell, t.p0[1].max(t.p1[1]) + cell);
            let c0 = ((x0 / cell).floor().max(0.0) as usize).min(cols - 1);
            let c1 = ((x1 / cell).floor().max(0.0) as usize).min(cols - 1);
            let (r0, r1) = ((y0 / cell).floor() as i64, (y1 / cell).floor() as i64);
            for r in r0..=r1 {
                let row = if periodic {
                    r.rem_euclid(rows as i64) as usize
                } else if (0..rows as i64).contains(&r) {
                    r as usize
                } else {
                    continue;
                };
                for c in c0..=c1 {
                    let bin = &mut b.bins[c + cols * row];
                    if bin.last() != Some(&(k as u32)) {
                        bin.push(k as u32);
                    }
                }
            }
        }
        b
    }

    /// The throats a step from p by d can cross, or None when the step is longer than a bin
    /// (then every throat must be tested).
    pub fn candidates(&self, p: [f64; 2], d: [f64; 2]) -> Option<&[u32]> {
        if d[0].hypot(d[1]) > self.cell {
            return None;
        }
        let c = ((p[0] / self.cell).floor().max(0.0) as usize).min(self.cols - 1);
        let y = if self.periodic {
            p[1].rem_euclid(self.height)
        } else {
            p[1]
        };
        let r = ((y / self.cell).floor().max(0.0) as usize).min(self.rows - 1);
        Some(&self.bins[c + self.cols * r])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::generate::Side;

    // The throat meter's own crossing test.
    use super::super::channels::segments_cross as crosses;

    #[test]
    fn every_crossed_throat_is_a_candidate() {
        // Random throats (some across the periodic side y = 0/100) and random short steps:
        // the brute-force crossings over all throats and their y images are all in the bin.
        let mut rng = crate::scene::generate::Rng::new(9);
        let (w, h) = (200.0, 100.0);
        let throats: Vec<Throat> = (0..300)
            .map(|_| {
                let p0 = [rng.range(0.0, w), rng.range(0.0, h)];
                let p1 = [
                    p0[0] + rng.range(-15.0, 15.0),
                    p0[1] + rng.range(-15.0, 15.0),
                ];
                Throat {
                    a: Side::Rock(0),
                    b: Side::Rock(1),
                    p0,
                    p1,
                    width: (p1[0] - p0[0]).hypot(p1[1] - p0[1]),
                }
            })
            .collect();
        let bins = ThroatBins::new(&throats, w, h, true, 12.0);
        let mut crossings = 0;
        for _ in 0..20000 {
            let p = [rng.range(0.0, w), rng.range(0.0, h)];
            let d = [rng.range(-8.0, 8.0), rng.range(-8.0, 8.0)];
            let near = bins.candidates(p, d).expect("a short step");
            for (k, t) in throats.iter().enumerate() {
                let hit = [0.0, -h, h]
                    .iter()
                    .any(|&s| crosses(p, d, [t.p0[0], t.p0[1] + s], [t.p1[0], t.p1[1] + s]));
                if hit {
                    crossings += 1;
                    assert!(
                        near.contains(&(k as u32)),
                        "throat {k} missed from {p:?} by {d:?}"
                    );
                }
            }
        }
        assert!(crossings > 1000, "the test must see crossings: {crossings}");
        assert!(bins.candidates([5.0, 5.0], [20.0, 0.0]).is_none());
    }
}
