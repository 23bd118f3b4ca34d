//! Candidate contact pairs in O(N): a uniform cell list (a counting sort), so 10 000 discs
//! cost milliseconds instead of the 5·10⁷ pair tests of brute force. The DEM rebuilds and
//! walks it only when its pair list (`pair_list`) must be built again; each step takes the
//! order of its contacts from this list's layout (`pair_order`).
//!
//! Bins are at least 2·R_ref wide, R_ref being the largest radius of a moving disc, so two
//! binned discs that touch lie in the same or neighbouring bins (wrapping on periodic axes).
//! Larger discs — only fixed rocks can be larger — are not binned; each looks through the
//! bins its reach covers instead, so a few big rocks do not blow the bins up. Pairs of two
//! fixed discs are never yielded: they cannot interact.

use super::{DemDomain, Particle};

/// Discs sorted into bins.
#[derive(Clone, Debug, Default)]
pub struct CellList {
    n: [usize; 2],
    size: [f64; 2],
    periodic: [bool; 2],
    /// R_ref: discs up to this radius are binned.
    r_ref: f64,
    /// Distance beyond contact the bins cover (0 but for a pair list's grid).
    skin: f64,
    /// Bin b holds `items[start[b]..start[b + 1]]`; bins are numbered x-fastest.
    start: Vec<usize>,
    items: Vec<usize>,
    /// Discs larger than R_ref (fixed rocks).
    large: Vec<usize>,
    bin_of: Vec<usize>,
    /// Counting-sort scratch (reused).
    fill: Vec<usize>,
    /// `stencil(b, axis)` of every bin b along each axis, for the bins and periodicity
    /// `stencil_periodic` they were computed for.
    stencils: [Vec<([usize; 3], usize)>; 2],
    stencil_periodic: [bool; 2],
}

impl CellList {
    /// Sorts `particles` into bins for `domain`.
    pub fn rebuild(&mut self, particles: &[Particle], domain: &DemDomain) {
        self.rebuild_with_skin(particles, domain, 0.0);
    }

    /// R_ref, the largest radius of a moving disc (of any disc when none moves), as of the
    /// last rebuild.
    pub fn r_ref(&self) -> f64 {
        self.r_ref
    }

    /// `rebuild` with bins wide enough for pairs up to `skin_per_radius`·R_ref beyond contact
    /// (`for_each_pair` then yields every pair within R_i + R_j + skin); 0 gives `rebuild`.
    pub fn rebuild_with_skin(
        &mut self,
        particles: &[Particle],
        domain: &DemDomain,
        skin_per_radius: f64,
    ) {
        let moving_max = particles
            .iter()
            .filter(|p| !p.fixed)
            .map(|p| p.radius)
            .fold(None, |m: Option<f64>, r| Some(m.map_or(r, |m| m.max(r))));
        self.r_ref =
            moving_max.unwrap_or_else(|| particles.iter().map(|p| p.radius).fold(0.0, f64::max));
        self.skin = skin_per_radius * self.r_ref;
        let want = 2.0 * self.r_ref + self.skin;
        let len = [domain.lx, domain.ly];
        let mut n = [1usize; 2];
        for axis in 0..2 {
            self.periodic[axis] = domain.periodic(axis);
            let k = (len[axis] / want).floor();
            n[axis] = if k.is_finite() && k >= 1.0 {
                k.min(1e9) as usize
            } else {
                1
            };
        }
        // Far more bins than discs only costs memory and time: coarsen.
        let cap = (4 * particles.len() + 16) as f64;
        let total = (n[0] * n[1]) as f64;
        if total > cap {
            let f = (total / cap).sqrt();
            for v in &mut n {
                *v = ((*v as f64 / f).floor() as usize).max(1);
            }
        }
        self.n = n;
        self.size = [len[0] / n[0] as f64, len[1] / n[1] as f64];
        for axis in 0..2 {
            if self.stencils[axis].len() != n[axis]
                || self.stencil_periodic[axis] != self.periodic[axis]
            {
                self.stencil_periodic[axis] = self.periodic[axis];
                self.stencils[axis] = (0..n[axis]).map(|b| self.stencil(b, axis)).collect();
            }
        }

        let bins = n[0] * n[1];
        self.start.clear();
        self.start.resize(bins + 1, 0);
        self.bin_of.clear();
        self.large.clear();
        for (i, p) in particles.iter().enumerate() {
            if p.radius > self.r_ref {
                self.large.push(i);
                self.bin_of.push(usize::MAX);
            } else {
                let b = self.axis_bin(p.pos[0], 0) + n[0] * self.axis_bin(p.pos[1], 1);
                self.bin_of.push(b);
                self.start[b + 1] += 1;
            }
        }
        for b in 0..bins {
            self.start[b + 1] += self.start[b];
        }
        self.fill.clone_from(&self.start);
        self.items.clear();
        self.items.resize(self.start[bins], 0);
        for (i, &b) in self.bin_of.iter().enumerate() {
            if b != usize::MAX {
                self.items[self.fill[b]] = i;
                self.fill[b] += 1;
            }
        }
    }

    /// Bin index along `axis` of coordinate `x` (wrapped on a periodic axis, clamped to the
    /// edge bins otherwise).
    fn axis_bin(&self, x: f64, axis: usize) -> usize {
        let n = self.n[axis];
        let x = if self.periodic[axis] {
            let period = self.size[axis] * n as f64;
            // Inside the period rem_euclid returns x itself; its libm remainder is skipped.
            if (0.0..period).contains(&x) {
                x
            } else {
                x.rem_euclid(period)
            }
        } else {
            x
        };
        let b = (x / self.size[axis]).floor();
        if b >= 0.0 {
            (b as usize).min(n - 1)
        } else {
            0
        }
    }

    /// Distinct bins along `axis` meeting [lo, hi].
    fn axis_range(&self, lo: f64, hi: f64, axis: usize) -> Vec<usize> {
        let n = self.n[axis];
        let s = self.size[axis];
        let (b0, b1) = ((lo / s).floor(), (hi / s).floor());
        if self.periodic[axis] {
            let span = b1 - b0 + 1.0;
            if span.is_nan() || span >= n as f64 {
                return (0..n).collect();
            }
            let (b0, b1) = (b0 as i64, b1 as i64);
            (b0..=b1).map(|b| b.rem_euclid(n as i64) as usize).collect()
        } else {
            let clamp = |b: f64| {
                if b >= 0.0 {
                    (b as usize).min(n - 1)
                } else {
                    0
                }
            };
            (clamp(b0)..=clamp(b1)).collect()
        }
    }

    /// Distinct neighbour bins (including itself) along `axis` of bin `b`.
    fn stencil(&self, b: usize, axis: usize) -> ([usize; 3], usize) {
        let n = self.n[axis];
        let mut out = [0; 3];
        let mut k = 0;
        for off in [-1i64, 0, 1] {
            let c = b as i64 + off;
            let c = if self.periodic[axis] {
                c.rem_euclid(n as i64)
            } else if c < 0 || c >= n as i64 {
                continue;
            } else {
                c
            } as usize;
            if !out[..k].contains(&c) {
                out[k] = c;
                k += 1;
            }
        }
        (out, k)
    }

    fn bin(&self, b: usize) -> &[usize] {
        &self.items[self.start[b]..self.start[b + 1]]
    }

    /// Calls `f(i, j)`, i < j, once for every pair that may touch (not both fixed). Pairs
    /// farther apart than contact distance are included too; the caller tests the distance.
    /// `particles` must be the slice given to `rebuild`.
    pub fn for_each_pair(&self, particles: &[Particle], mut f: impl FnMut(usize, usize)) {
        let [nx, ny] = self.n;
        for by in 0..ny {
            // Only discs in `here` yield pairs, so empty rows of bins and empty bins are
            // passed over (the same pairs in the same order): with 1 000 discs of R = 2 at
            // 512² three bins in four are empty, and visiting their stencils took 0.107 ms of
            // the DEM substep's 0.113 (`rockflow bench --coupled`).
            if self.start[nx * by] == self.start[nx * (by + 1)] {
                continue;
            }
            let (sy, ky) = self.stencils[1][by];
            for bx in 0..nx {
                let here = self.bin(bx + nx * by);
                if here.is_empty() {
                    continue;
                }
                let (sx, kx) = self.stencils[0][bx];
                for &cy in &sy[..ky] {
                    for &cx in &sx[..kx] {
                        let there = self.bin(cx + nx * cy);
                        for &i in here {
                            for &j in there {
                                if j > i && !(particles[i].fixed && particles[j].fixed) {
                                    f(i, j);
                                }
                            }
                        }
                    }
                }
            }
        }
        for &l in &self.large {
            let p = &particles[l];
            debug_assert!(p.fixed, "only fixed discs are larger than R_ref");
            let reach = p.radius + self.r_ref + self.skin;
            let xs = self.axis_range(p.pos[0] - reach, p.pos[0] + reach, 0);
            let ys = self.axis_range(p.pos[1] - reach, p.pos[1] + reach, 1);
            for &cy in &ys {
                for &cx in &xs {
                    for &j in self.bin(cx + nx * cy) {
                        if !particles[j].fixed {
                            f(l.min(j), l.max(j));
                        }
                    }
                }
            }
        }
    }
}

impl CellList {
    /// Where `for_each_pair` yields pair (i, j), i < j, with the discs where they are now, as
    /// a key: the pairs it yields come in ascending key order (its loops: the bin of i, the
    /// neighbour bin of j in stencil order, i, j; then the large discs, their bin ranges and
    /// j). None when it does not yield the pair (both fixed, or j not in a bin i looks
    /// through). `particles` must have the radii and flags given to the last rebuild.
    pub fn pair_order(&self, particles: &[Particle], i: usize, j: usize) -> Option<[usize; 6]> {
        let (a, b) = (&particles[i], &particles[j]);
        if a.fixed && b.fixed {
            return None;
        }
        let bins = |p: &Particle| [self.axis_bin(p.pos[0], 0), self.axis_bin(p.pos[1], 1)];
        let rank = |list: &[usize], bin: usize| list.iter().position(|&c| c == bin);
        match (a.radius > self.r_ref, b.radius > self.r_ref) {
            (false, false) => {
                let ([bx, by], [cx, cy]) = (bins(a), bins(b));
                let (sy, ky) = &self.stencils[1][by];
                let (sx, kx) = &self.stencils[0][bx];
                let (ry, rx) = (rank(&sy[..*ky], cy)?, rank(&sx[..*kx], cx)?);
                Some([0, bx + self.n[0] * by, ry, rx, i, j])
            }
            (true, false) | (false, true) => {
                let (l, m) = if a.radius > self.r_ref {
                    (i, j)
                } else {
                    (j, i)
                };
                let (rock, disc) = (&particles[l], &particles[m]);
                if disc.fixed {
                    return None;
                }
                let reach = rock.radius + self.r_ref + self.skin;
                let ys = self.axis_range(rock.pos[1] - reach, rock.pos[1] + reach, 1);
                let xs = self.axis_range(rock.pos[0] - reach, rock.pos[0] + reach, 0);
                let [cx, cy] = bins(disc);
                Some([1, l, rank(&ys, cy)?, rank(&xs, cx)?, m, 0])
            }
            (true, true) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    /// xorshift64*: reproducible without a dependency.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn touching(ps: &[Particle], domain: &DemDomain, i: usize, j: usize) -> bool {
        let d = domain.separation(ps[i].pos, ps[j].pos);
        d[0].hypot(d[1]) < ps[i].radius + ps[j].radius
    }

    fn check(ps: &[Particle], domain: &DemDomain) -> usize {
        let mut grid = CellList::default();
        grid.rebuild(ps, domain);
        let mut seen = Vec::new();
        grid.for_each_pair(ps, |i, j| seen.push((i, j)));
        let candidates: BTreeSet<_> = seen.iter().copied().collect();
        assert_eq!(candidates.len(), seen.len(), "a pair was yielded twice");
        assert!(seen.iter().all(|&(i, j)| i < j));
        let from_grid: BTreeSet<_> = candidates
            .into_iter()
            .filter(|&(i, j)| touching(ps, domain, i, j))
            .collect();
        let mut brute = BTreeSet::new();
        for i in 0..ps.len() {
            for j in i + 1..ps.len() {
                if !(ps[i].fixed && ps[j].fixed) && touching(ps, domain, i, j) {
                    brute.insert((i, j));
                }
            }
        }
        assert_eq!(from_grid, brute);
        brute.len()
    }

    fn random_discs(rng: &mut Rng, n: usize, domain: &DemDomain, r: (f64, f64)) -> Vec<Particle> {
        (0..n)
            .map(|_| {
                let pos = [rng.uniform() * domain.lx, rng.uniform() * domain.ly];
                Particle::new(pos, r.0 + (r.1 - r.0) * rng.uniform(), 2.0)
            })
            .collect()
    }

    #[test]
    fn cell_list_pairs_equal_brute_force_in_a_periodic_box() {
        let domain = DemDomain {
            lx: 200.0,
            ly: 130.0,
            wall_x: false,
            wall_y: false,
        };
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let ps = random_discs(&mut rng, 500, &domain, (2.0, 4.0));
        let contacts = check(&ps, &domain);
        assert!(
            contacts > 100,
            "the test must see many contacts: {contacts}"
        );
    }

    #[test]
    fn cell_list_pairs_with_rocks_walls_and_few_bins() {
        let mut rng = Rng(12345);
        // Moving radii of 1–2 cells and, below one cell, 0.3–0.6: a rock's search reach
        // R + R_ref must hold for both (a product R·R_ref would fall short below R_ref = 1).
        for (domain, radii) in [
            (
                DemDomain {
                    lx: 120.0,
                    ly: 90.0,
                    wall_x: true,
                    wall_y: false,
                },
                (1.0, 2.0),
            ),
            (
                DemDomain {
                    lx: 60.0,
                    ly: 45.0,
                    wall_x: false,
                    wall_y: true,
                },
                (0.3, 0.6),
            ),
            // Two bins across x and one across y: periodic neighbours must not repeat.
            (
                DemDomain {
                    lx: 17.0,
                    ly: 9.0,
                    wall_x: false,
                    wall_y: false,
                },
                (1.0, 2.0),
            ),
        ] {
            let mut ps = random_discs(&mut rng, 300, &domain, radii);
            // Fixed small discs and big rocks, some straddling the periodic edges.
            for p in ps.iter_mut().step_by(7) {
                p.fixed = true;
            }
            for k in 0..6 {
                let mut rock = Particle::new([k as f64 * 23.0, k as f64 * 17.0], 10.0, 2.0);
                rock.pos = domain.wrap(rock.pos);
                rock.fixed = true;
                ps.push(rock);
            }
            // Some discs slightly outside the walls.
            ps[1].pos[0] = -0.5;
            ps[2].pos[0] = domain.lx + 0.3;
            let contacts = check(&ps, &domain);
            assert!(contacts > 50, "{contacts}");
        }
    }
}
