//! The porous rockfill of the paper's §4.2: fixed rocks in staggered rows between side walls
//! (x = 0, x = width), periodic y, flow along −y, with exactly `narrow_channels` narrow
//! throats, and moving discs packed at φ_s around the rocks.
//!
//! Layout (d = moving-disc diameter, all choices seeded):
//! - `rows` horizontal rows of rocks, centred at y = (i + ½)·pitch with pitch = height/rows;
//!   `rows` is the largest even number with pitch ≥ 9d (even, so the staggering matches across
//!   the periodic y boundary), or 2 rows when only pitch ≥ 7d is possible.
//! - Rock diameters are in [3d, min(6d, pitch − 3d)], so rocks of neighbouring rows keep a
//!   surface clearance ≥ 3d ([`ROW_CLEARANCE`]) even when vertically aligned: the in-row gaps
//!   are the bottlenecks the flow must pass.
//! - Even rows hold k rocks and odd rows k + 1 (staggered); k is chosen so that mean-sized
//!   rocks and wide gaps fill the width. A row of k rocks has k + 1 gaps: between
//!   neighbouring rocks and between the outer rocks and the walls. Each gap is a throat.
//! - `narrow_channels` of all the gaps are narrow (Ar = gap/d in [1.3, 1.9]), spread over
//!   the rows at random (in proportion to the narrow gaps each row can still take) and placed
//!   at random positions in their rows; the other gaps are wide (Ar in [2.5, 5]).
//! - Rock diameters and gaps are drawn uniformly in their ranges, then shifted within those
//!   ranges (rocks and wide gaps first, narrow gaps only if needed) so each row spans the
//!   width exactly. Rocks of one row share its y.
//! - Even rows are drawn once; each odd row is the best of a few candidates, the one whose
//!   rocks sit farthest in x from those of both neighbouring rows (staggering, not stacking).
//!
//! At 400 × 300 with d = 8 this gives 4 rows of 5, 6, 5 and 6 rocks (26 throats), of which up
//! to 18 can be narrow; the paper's N = 4, 8 and 10 all fit.

use super::packing::pack_discs;
use super::single_channel::check_common;
use super::throats::find_throats;
use super::{Disc, GenerateError, GeneratedScene, Rng};

/// Parameters of [`porous`]; lengths in lattice cells.
#[derive(Clone, Debug, PartialEq)]
pub struct PorousParams {
    /// How many throats are narrow (Ar < 2).
    pub narrow_channels: usize,
    /// Moving-disc area over free area, in [0, 0.6].
    pub phi_s: f64,
    /// Diameter d of the moving discs.
    pub particle_diameter: f64,
    pub width: usize,
    pub height: usize,
    pub seed: u64,
    /// false: the no-rock reference (same checks and packing, no rocks).
    pub rocks: bool,
}

/// Ar range of the narrow throats.
pub const NARROW_AR: (f64, f64) = (1.3, 1.9);
/// Ar range of the wide throats.
pub const WIDE_AR: (f64, f64) = (2.5, 5.0);
/// Rock diameters, in units of d (the upper bound may be lowered to keep the row clearance).
pub const ROCK_DIAMETER: (f64, f64) = (3.0, 6.0);
/// Least surface clearance between rocks of neighbouring rows, in units of d.
pub const ROW_CLEARANCE: f64 = 3.0;
/// Candidates drawn for each odd row, to pick the best staggered one.
const STAGGER_TRIES: usize = 128;

/// The rows of a layout: per row its y, rock diameters and gaps (gap i is left of rock i;
/// the last gap is against the right wall).
struct Row {
    y: f64,
    diameters: Vec<f64>,
    gaps: Vec<f64>,
}

/// Builds the porous scene; see the module docs.
pub fn porous(p: &PorousParams) -> Result<GeneratedScene, GenerateError> {
    check_common(p.phi_s, p.particle_diameter, p.width, p.height)?;
    let (w, h, d) = (p.width as f64, p.height as f64, p.particle_diameter);
    let mut rng = Rng::new(p.seed);
    let rows = layout(p.narrow_channels, w, h, d, &mut rng)?;
    let rocks: Vec<Disc> = if p.rocks {
        rows.iter()
            .flat_map(|row| {
                row.centres()
                    .into_iter()
                    .zip(&row.diameters)
                    .map(|(x, &dia)| Disc {
                        x,
                        y: row.y,
                        radius: 0.5 * dia,
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    } else {
        Vec::new()
    };
    let gap = find_throats(&rocks, w, h, true, f64::INFINITY)
        .iter()
        .map(|t| t.width)
        .fold(w, f64::min);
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

/// The size ranges of a layout (cells): rock diameters, narrow and wide gaps, the row pitch
/// and the width the rocks and gaps of a row fill.
struct Sizes {
    rock: (f64, f64),
    narrow: (f64, f64),
    wide: (f64, f64),
    pitch: f64,
    width: f64,
}

/// The rows of rocks of a `w` × `h` rockfill with `narrow` narrow gaps: an even number of rows
/// of k and k + 1 rocks, the narrow gaps spread over the rows that can take them, the odd rows
/// staggered against their neighbours.
fn layout(narrow: usize, w: f64, h: f64, d: f64, rng: &mut Rng) -> Result<Vec<Row>, GenerateError> {
    let n_rows = row_count(h, d)?;
    let pitch = h / n_rows as f64;
    let sizes = Sizes {
        rock: (
            ROCK_DIAMETER.0 * d,
            (ROCK_DIAMETER.1 * d).min(pitch - ROW_CLEARANCE * d),
        ),
        narrow: (NARROW_AR.0 * d, NARROW_AR.1 * d),
        wide: (WIDE_AR.0 * d, WIDE_AR.1 * d),
        pitch,
        width: w,
    };
    let k = rocks_per_row(&sizes);
    let counts: Vec<usize> = (0..n_rows).map(|r| k + r % 2).collect();
    let ranges = narrow_ranges(&counts, &sizes);
    if ranges.iter().any(|&(a, b)| a > b) {
        return Err(GenerateError::bad(
            "width",
            w,
            format!("rows of {k} and {} rocks cannot span it", k + 1),
        ));
    }
    let least: usize = ranges.iter().map(|r| r.0).sum();
    let most: usize = ranges.iter().map(|r| r.1).sum();
    if narrow < least || narrow > most {
        return Err(GenerateError::NarrowChannels {
            requested: narrow,
            reason: format!(
                "a {w} × {h} rockfill ({n_rows} rows of {k}/{} rocks, d = {d}) fits \
                 {least}..={most} narrow channels",
                k + 1
            ),
        });
    }
    let per_row = spread_narrow(&ranges, narrow - least, rng);
    let sample = |rng: &mut Rng, r: usize| sample_row(rng, r, counts[r], per_row[r], &sizes);
    let mut rows: Vec<Option<Row>> = (0..n_rows).map(|_| None).collect();
    for r in (0..n_rows).step_by(2) {
        rows[r] = Some(sample(rng, r));
    }
    // Odd rows: of a few candidates, the one whose rocks sit farthest (in x) from the rocks
    // of both neighbouring rows, so the rows are staggered rather than stacked.
    for r in (1..n_rows).step_by(2) {
        let others: Vec<f64> = [r - 1, (r + 1) % n_rows]
            .iter()
            .flat_map(|&q| rows[q].as_ref().map(Row::centres).unwrap_or_default())
            .collect();
        let score = |row: &Row| {
            row.centres()
                .iter()
                .map(|x| others.iter().map(|o| (x - o).abs()).fold(w, f64::min))
                .fold(w, f64::min)
        };
        let best = (0..STAGGER_TRIES)
            .map(|_| sample(rng, r))
            .max_by(|a, b| score(a).total_cmp(&score(b)));
        rows[r] = best;
    }
    Ok(rows.into_iter().flatten().collect())
}

/// An even number of rows, one pair per 18 particle diameters of height (one pair from 14).
fn row_count(h: f64, d: f64) -> Result<usize, GenerateError> {
    let mut n_rows = 2 * (h / (18.0 * d)).floor() as usize;
    if n_rows == 0 && h >= 14.0 * d {
        n_rows = 2;
    }
    if n_rows == 0 {
        return Err(GenerateError::bad(
            "height",
            h,
            format!(
                "two rows of rocks need height ≥ 14·particle_diameter = {}",
                14.0 * d
            ),
        ));
    }
    Ok(n_rows)
}

/// Rocks per even row: mean rocks and mean wide gaps of an even and an odd row fill the
/// width best.
fn rocks_per_row(s: &Sizes) -> usize {
    let (d_lo, d_hi) = s.rock;
    let (w_lo, w_hi) = s.wide;
    let mid = |k: usize| k as f64 * 0.5 * (d_lo + d_hi) + (k + 1) as f64 * 0.5 * (w_lo + w_hi);
    (1..=(s.width / d_lo).ceil() as usize + 1)
        .min_by(|&a, &b| {
            let f = |k: usize| (mid(k) + mid(k + 1) - 2.0 * s.width).abs();
            f(a).total_cmp(&f(b))
        })
        .unwrap_or(1)
}

/// Feasible narrow counts per row, (least, most): the row's least and greatest total must
/// bracket the width. An empty range comes out as (usize::MAX, 0).
fn narrow_ranges(counts: &[usize], s: &Sizes) -> Vec<(usize, usize)> {
    let fits = |rocks: usize, n: usize| {
        let m = rocks + 1;
        let least = rocks as f64 * s.rock.0 + n as f64 * s.narrow.0 + (m - n) as f64 * s.wide.0;
        let most = rocks as f64 * s.rock.1 + n as f64 * s.narrow.1 + (m - n) as f64 * s.wide.1;
        least <= s.width && s.width <= most
    };
    counts
        .iter()
        .map(|&c| {
            let ok: Vec<usize> = (0..=c + 1).filter(|&n| fits(c, n)).collect();
            (
                ok.first().copied().unwrap_or(usize::MAX),
                ok.last().copied().unwrap_or(0),
            )
        })
        .collect()
}

/// Narrow gaps per row: each row's least, then `extra` more, each to a row chosen in
/// proportion to the narrow gaps it can still take.
fn spread_narrow(ranges: &[(usize, usize)], extra: usize, rng: &mut Rng) -> Vec<usize> {
    let mut per_row: Vec<usize> = ranges.iter().map(|r| r.0).collect();
    for _ in 0..extra {
        let spare: usize = per_row.iter().zip(ranges).map(|(n, r)| r.1 - n).sum();
        let mut pick = rng.below(spare);
        for (n, r) in per_row.iter_mut().zip(ranges) {
            if pick < r.1 - *n {
                *n += 1;
                break;
            }
            pick -= r.1 - *n;
        }
    }
    per_row
}

/// Row `r` of `c` rocks with `n` narrow gaps at random slots, sizes drawn in their ranges and
/// fitted to the width.
fn sample_row(rng: &mut Rng, r: usize, c: usize, n: usize, s: &Sizes) -> Row {
    let (d_lo, d_hi) = s.rock;
    let mut slots: Vec<usize> = (0..=c).collect();
    rng.shuffle(&mut slots);
    let mut is_narrow = vec![false; c + 1];
    for &slot in &slots[..n] {
        is_narrow[slot] = true;
    }
    // Variables: rocks, then gaps, each (value, lo, hi, adjusted first).
    let mut vars: Vec<(f64, f64, f64, bool)> = (0..c)
        .map(|_| (rng.range(d_lo, d_hi), d_lo, d_hi, true))
        .collect();
    for &nar in &is_narrow {
        let (lo, hi) = if nar { s.narrow } else { s.wide };
        vars.push((rng.range(lo, hi), lo, hi, !nar));
    }
    fit_sum(&mut vars, s.width);
    Row {
        y: (r as f64 + 0.5) * s.pitch,
        diameters: vars[..c].iter().map(|v| v.0).collect(),
        gaps: vars[c..].iter().map(|v| v.0).collect(),
    }
}

impl Row {
    /// Rock centres, left to right.
    fn centres(&self) -> Vec<f64> {
        let mut x = 0.0;
        self.diameters
            .iter()
            .zip(&self.gaps)
            .map(|(&dia, &gap)| {
                x += gap + dia;
                x - 0.5 * dia
            })
            .collect()
    }
}

/// Shifts the values within their bounds so they sum to `total`: the preferred ones first,
/// each in proportion to its headroom (so none leaves its range), the others only when the
/// preferred ones are at their bounds. The caller has checked that the bounds bracket
/// `total`.
fn fit_sum(vars: &mut [(f64, f64, f64, bool)], total: f64) {
    for preferred in [true, false] {
        let excess = total - vars.iter().map(|v| v.0).sum::<f64>();
        let room = |v: &(f64, f64, f64, bool)| if excess > 0.0 { v.2 - v.0 } else { v.0 - v.1 };
        let head: f64 = vars.iter().filter(|v| v.3 == preferred).map(room).sum();
        if head <= 0.0 {
            continue;
        }
        let f = (excess.abs() / head).min(1.0) * excess.signum();
        for v in vars.iter_mut().filter(|v| v.3 == preferred) {
            v.0 = (v.0 + f * room(v)).clamp(v.1, v.2);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::packing::check::assert_valid_packing;
    use super::super::packing::PHI_TOLERANCE;
    use super::*;
    use crate::domain::Axis;

    fn params(narrow_channels: usize, seed: u64) -> PorousParams {
        PorousParams {
            narrow_channels,
            phi_s: 0.46,
            particle_diameter: 8.0,
            width: 400,
            height: 300,
            seed,
            rocks: true,
        }
    }

    fn assert_rocks_sound(s: &GeneratedScene, d: f64) {
        let (w, h) = (s.width as f64, s.height as f64);
        for (i, a) in s.rocks.iter().enumerate() {
            assert!(
                a.x - a.radius > 0.0 && a.x + a.radius < w,
                "rock {i} {a:?} in x"
            );
            assert!(
                a.y - a.radius > 0.0 && a.y + a.radius < h,
                "rock {i} {a:?} in y"
            );
            assert!(a.radius >= 1.5 * d - 1e-9 && a.radius <= 3.0 * d + 1e-9);
            for (j, b) in s.rocks.iter().enumerate().skip(i + 1) {
                let gap =
                    (a.x - b.x).hypot(Axis::periodic(h).min_image(a.y - b.y)) - a.radius - b.radius;
                assert!(gap > 0.0, "rocks {i} and {j} overlap");
                if a.y != b.y {
                    assert!(
                        gap >= ROW_CLEARANCE * d - 1e-9,
                        "rows {i}/{j} too close: {gap}"
                    );
                }
            }
        }
    }

    #[test]
    fn paper_cases_have_exactly_n_narrow_throats() {
        for n in [4, 8, 10] {
            for seed in [1, 2, 3] {
                let s = porous(&params(n, seed)).unwrap();
                assert_rocks_sound(&s, 8.0);
                let throats = find_throats(&s.rocks, 400.0, 300.0, true, 400.0);
                let narrow: Vec<_> = throats.iter().filter(|t| t.width / 8.0 < 2.0).collect();
                assert_eq!(narrow.len(), n, "N {n} seed {seed}");
                for t in &narrow {
                    let ar = t.width / 8.0;
                    assert!((NARROW_AR.0 - 1e-9..=NARROW_AR.1 + 1e-9).contains(&ar));
                    assert_eq!(t.p0[1], t.p1[1], "narrow throats are in-row gaps");
                }
                // Every in-row gap (rock–rock in a row, rock–wall) is a throat: 26 of them.
                let in_row = throats.iter().filter(|t| t.p0[1] == t.p1[1]).count();
                assert_eq!(in_row, 26);
                assert!(throats
                    .iter()
                    .all(|t| t.width / 8.0 < 2.0 || t.width / 8.0 >= WIDE_AR.0 - 1e-9));
                assert!(
                    (s.gap - narrow.iter().map(|t| t.width).fold(400.0, f64::min)).abs() < 1e-9
                );
                assert!((s.phi_s_reached - 0.46).abs() <= PHI_TOLERANCE);
                assert_valid_packing(400.0, 300.0, &s.rocks, &s.particles, true);
            }
        }
    }

    #[test]
    fn layout_is_four_staggered_rows_at_400_by_300() {
        let s = porous(&params(8, 7)).unwrap();
        let mut ys: Vec<f64> = s.rocks.iter().map(|r| r.y).collect();
        ys.dedup();
        assert_eq!(ys, vec![37.5, 112.5, 187.5, 262.5]);
        let per_row: Vec<usize> = ys
            .iter()
            .map(|&y| s.rocks.iter().filter(|r| r.y == y).count())
            .collect();
        assert_eq!(per_row, vec![5, 6, 5, 6]);
        // Each row spans the width exactly: walls, gaps and rocks add up to 400.
        for &y in &ys {
            let row: Vec<&Disc> = s.rocks.iter().filter(|r| r.y == y).collect();
            let t = find_throats(&s.rocks, 400.0, 300.0, true, 400.0);
            let gaps: f64 = t
                .iter()
                .filter(|t| t.p0[1] == y && t.p1[1] == y)
                .map(|t| t.width)
                .sum();
            let rocks: f64 = row.iter().map(|r| 2.0 * r.radius).sum();
            assert!((gaps + rocks - 400.0).abs() < 1e-9);
        }
    }

    #[test]
    fn zero_and_many_narrow_channels() {
        let s = porous(&params(0, 1)).unwrap();
        let t = find_throats(&s.rocks, 400.0, 300.0, true, 400.0);
        assert!(t.iter().all(|t| t.width / 8.0 >= WIDE_AR.0 - 1e-9));
        let s = porous(&params(18, 1)).unwrap();
        let t = find_throats(&s.rocks, 400.0, 300.0, true, 400.0);
        assert_eq!(t.iter().filter(|t| t.width / 8.0 < 2.0).count(), 18);
        let err = porous(&params(19, 1)).unwrap_err().to_string();
        assert!(err.starts_with("narrow_channels = 19"), "{err}");
    }

    #[test]
    fn reproducible_and_reference_without_rocks() {
        let a = porous(&params(10, 5)).unwrap();
        assert_eq!(a, porous(&params(10, 5)).unwrap());
        assert_ne!(a.rocks, porous(&params(10, 6)).unwrap().rocks);
        let mut p = params(10, 5);
        p.rocks = false;
        let s = porous(&p).unwrap();
        assert!(s.rocks.is_empty());
        assert_eq!(s.gap, 400.0);
        assert!((s.phi_s_reached - 0.46).abs() <= PHI_TOLERANCE);
        assert_valid_packing(400.0, 300.0, &[], &s.particles, true);
    }

    #[test]
    fn bad_parameters_are_named() {
        let mut p = params(4, 1);
        p.height = 100;
        assert!(porous(&p).unwrap_err().to_string().starts_with("height = "));
        let mut p = params(4, 1);
        p.phi_s = 0.9;
        assert!(porous(&p).unwrap_err().to_string().starts_with("phi_s = "));
    }
}
