//! A size-graded random rockfill (`[scene] kind = "rockfill"`): rocks drawn from a grading
//! curve and placed at random without overlap to a target area fraction, then moving discs
//! (the aggregates) packed at φ_s in the voids (`packing::pack_discs`).
//!
//! - **Grading.** `grading = [[d, passing], …]` is the cumulative passing fraction *by area*
//!   (by mass for a uniform density, the engineer's sieve curve), linear between the points,
//!   from 0 at the first d to 1 at the last. Rocks are drawn from the matching *number*
//!   distribution (the area density over d², by rejection with acceptance (d_min/d)²), so the
//!   area-weighted size distribution of the rocks follows the curve. d is the rock's diameter
//!   (for a polygon rock, of its circumscribed circle).
//! - **Placement.** The rocks drawn to the target area are placed largest first by random
//!   sequential addition (up to [`PLACE_TRIES`] positions each, a cell grid for the overlap
//!   test), keeping `min_gap`·d_particle between rock surfaces and from the side walls; rocks
//!   that find no place are dropped and more are drawn until the area fraction is reached
//!   within [`ROCK_FRACTION_TOLERANCE`] or [`TOP_UP_FAILURES`] draws in a row fail. A rock is
//!   only added when it brings the area closer to the target.
//! - **Polygon rocks** (`rock_shape = "polygon"`): star-shaped, `vertices` corners at evenly
//!   spaced angles (jittered by ±15 % of the spacing) and radii r·(1 − roughness·u), u
//!   uniform, inside the circumscribed circle the placement uses. They stay inside
//!   0 ≤ y ≤ height (no wrap across the periodic side). Their area counts exactly.
//! - **Periodic y**, walls at x = 0 and width, as the other scenes; disc rocks may wrap.
//!
//! Reproducible from `seed` (the rocks use `seed`, the packing `seed + 1`).

use super::packing::{obstacle_area_inside, pack_discs};
use super::{find_polygon_throats, find_throats, Disc, GenerateError, GeneratedScene, Rng};
use crate::scene::polygon::Polygon;
use std::f64::consts::PI;

/// Largest |reached − target| accepted for the rock area fraction.
pub const ROCK_FRACTION_TOLERANCE: f64 = 0.02;
/// Random positions tried per rock.
pub const PLACE_TRIES: usize = 2000;
/// Consecutive failed draws after which the rockfill is as dense as it gets.
pub const TOP_UP_FAILURES: usize = 200;

/// The rock outline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RockShape {
    Disc,
    Polygon { vertices: usize, roughness: f64 },
}

#[derive(Clone, Debug, PartialEq)]
pub struct RockfillParams {
    pub width: usize,
    pub height: usize,
    /// (d, cumulative passing fraction by area), d in cells, both non-decreasing, passing
    /// from 0 to 1.
    pub grading: Vec<[f64; 2]>,
    /// Target rock area / domain area.
    pub rock_fraction: f64,
    /// Surface gap kept between rocks and from the side walls, in moving-disc diameters.
    pub min_gap: f64,
    pub phi_s: f64,
    pub particle_diameter: f64,
    pub seed: u64,
    /// false: the same packing box without rocks.
    pub rocks: bool,
    pub shape: RockShape,
    /// Throats wider than this many moving-disc diameters are not counted in `throat_ar`.
    pub max_ar: f64,
}

/// A generated rockfill.
#[derive(Clone, Debug, PartialEq)]
pub struct Rockfill {
    /// Disc rocks (empty for polygon rocks) and the moving discs.
    pub scene: GeneratedScene,
    /// Polygon rocks (cells), each a simple star-shaped vertex list.
    pub polygons: Vec<Vec<[f64; 2]>>,
    /// Rock area / domain area reached.
    pub rock_fraction_reached: f64,
    /// Diameter of every rock placed (circumscribed for polygons), in placement order.
    pub rock_diameters: Vec<f64>,
    /// Area of every rock placed, same order.
    pub rock_areas: Vec<f64>,
    /// Ar = width / d of the throats between rocks and walls up to `max_ar`, as
    /// `find_throats` (discs) or `find_polygon_throats` (polygons) finds them.
    pub throat_ar: Vec<f64>,
}

/// Checks a grading curve: ≥ 2 points, finite, d > 0 increasing, passing non-decreasing from
/// 0 to 1.
pub fn check_grading(g: &[[f64; 2]]) -> Result<(), GenerateError> {
    let bad = |reason: String| GenerateError::bad("grading", format!("{g:?}"), reason);
    if g.len() < 2 {
        return Err(bad(format!(
            "{} points: a grading needs at least 2 [d, passing] points",
            g.len()
        )));
    }
    for (k, p) in g.iter().enumerate() {
        if !(p[0].is_finite() && p[0] > 0.0) {
            return Err(bad(format!(
                "point {k}: d = {} must be finite and > 0",
                p[0]
            )));
        }
        if !(0.0..=1.0).contains(&p[1]) {
            return Err(bad(format!(
                "point {k}: passing = {} must lie in [0, 1]",
                p[1]
            )));
        }
        if k > 0 && (p[0] <= g[k - 1][0] || p[1] < g[k - 1][1]) {
            return Err(bad(format!(
                "point {k}: d must increase and passing must not decrease"
            )));
        }
    }
    if g[0][1] != 0.0 || g[g.len() - 1][1] != 1.0 {
        return Err(bad(
            "passing must start at 0 (the smallest rock) and end at 1 (the largest)".into(),
        ));
    }
    Ok(())
}

/// The grading's area-weighted cumulative fraction at d (linear between points).
pub fn grading_cdf(g: &[[f64; 2]], d: f64) -> f64 {
    if d <= g[0][0] {
        return 0.0;
    }
    for w in g.windows(2) {
        if d <= w[1][0] {
            let t = (d - w[0][0]) / (w[1][0] - w[0][0]);
            return w[0][1] + t * (w[1][1] - w[0][1]);
        }
    }
    1.0
}

/// d with area-weighted cumulative fraction u (inverse of `grading_cdf`).
fn grading_inverse(g: &[[f64; 2]], u: f64) -> f64 {
    for w in g.windows(2) {
        if u <= w[1][1] && w[1][1] > w[0][1] {
            let t = (u - w[0][1]) / (w[1][1] - w[0][1]);
            return w[0][0] + t.clamp(0.0, 1.0) * (w[1][0] - w[0][0]);
        }
    }
    g[g.len() - 1][0]
}

/// A rock diameter from the number distribution whose area distribution is the grading.
fn draw_diameter(g: &[[f64; 2]], rng: &mut Rng) -> f64 {
    let d_min = g[0][0];
    loop {
        let d = grading_inverse(g, rng.uniform());
        if rng.uniform() < (d_min / d).powi(2) {
            return d;
        }
    }
}

/// Placed rocks in a cell grid (cell ≥ the largest exclusion distance), periodic in y.
struct RockGrid {
    cell: f64,
    cols: usize,
    rows: usize,
    height: f64,
    bins: Vec<Vec<usize>>,
    rocks: Vec<Disc>,
}

impl RockGrid {
    fn new(width: f64, height: f64, cell: f64) -> Self {
        let cols = ((width / cell).floor() as usize).max(1);
        let rows = ((height / cell).floor() as usize).max(1);
        RockGrid {
            cell: (width / cols as f64).max(height / rows as f64).max(cell),
            cols,
            rows,
            height,
            bins: vec![Vec::new(); cols * rows],
            rocks: Vec::new(),
        }
    }

    fn bin(&self, x: f64, y: f64) -> (usize, usize) {
        let c = ((x / self.cell) as usize).min(self.cols - 1);
        let r = ((y.rem_euclid(self.height) / self.cell) as usize).min(self.rows - 1);
        (c, r)
    }

    /// Whether a rock at (x, y) of radius r keeps `gap` from every placed rock.
    fn clear(&self, x: f64, y: f64, r: f64, gap: f64, periodic: bool) -> bool {
        let (c, row) = self.bin(x, y);
        let small = self.rows < 3 || self.cols < 3;
        let check = |k: usize| {
            let o = &self.rocks[k];
            let mut dy = y - o.y;
            if periodic {
                dy -= self.height * (dy / self.height).round();
            }
            let reach = r + o.radius + gap;
            (x - o.x).powi(2) + dy * dy >= reach * reach
        };
        if small {
            return (0..self.rocks.len()).all(check);
        }
        for dr in [-1i64, 0, 1] {
            let rr = row as i64 + dr;
            let rr = if periodic {
                rr.rem_euclid(self.rows as i64)
            } else if (0..self.rows as i64).contains(&rr) {
                rr
            } else {
                continue;
            } as usize;
            for dc in [-1i64, 0, 1] {
                let cc = c as i64 + dc;
                if !(0..self.cols as i64).contains(&cc) {
                    continue;
                }
                if !self.bins[cc as usize + self.cols * rr]
                    .iter()
                    .all(|&k| check(k))
                {
                    return false;
                }
            }
        }
        true
    }

    fn add(&mut self, d: Disc) {
        let (c, r) = self.bin(d.x, d.y);
        self.bins[c + self.cols * r].push(self.rocks.len());
        self.rocks.push(d);
    }
}

/// A star-shaped polygon rock inside the circle of radius r at (x, y).
fn polygon_rock(
    x: f64,
    y: f64,
    r: f64,
    vertices: usize,
    roughness: f64,
    rng: &mut Rng,
) -> Vec<[f64; 2]> {
    let step = 2.0 * PI / vertices as f64;
    let turn = rng.range(0.0, step);
    (0..vertices)
        .map(|k| {
            let a = turn + k as f64 * step + 0.3 * step * (rng.uniform() - 0.5);
            let rk = r * (1.0 - roughness * rng.uniform());
            [x + rk * a.cos(), y + rk * a.sin()]
        })
        .collect()
}

fn polygon_area(p: &[[f64; 2]]) -> f64 {
    let n = p.len();
    0.5 * (0..n)
        .map(|k| p[k][0] * p[(k + 1) % n][1] - p[(k + 1) % n][0] * p[k][1])
        .sum::<f64>()
        .abs()
}

fn check_params(p: &RockfillParams) -> Result<(), GenerateError> {
    check_grading(&p.grading)?;
    if !(p.rock_fraction.is_finite() && (0.0..0.7).contains(&p.rock_fraction)) {
        return Err(GenerateError::bad(
            "rock_fraction",
            p.rock_fraction,
            "the rock area fraction must lie in [0, 0.7)",
        ));
    }
    if !(p.min_gap.is_finite() && p.min_gap >= 0.0) {
        return Err(GenerateError::bad(
            "min_gap",
            p.min_gap,
            "must be finite and ≥ 0 (moving-disc diameters)",
        ));
    }
    if let RockShape::Polygon {
        vertices,
        roughness,
    } = p.shape
    {
        if !(3..=64).contains(&vertices) {
            return Err(GenerateError::bad(
                "vertices",
                vertices,
                "must lie in [3, 64]",
            ));
        }
        if !(0.0..0.9).contains(&roughness) {
            return Err(GenerateError::bad(
                "roughness",
                roughness,
                "must lie in [0, 0.9): corner radii r·(1 − roughness·u)",
            ));
        }
    }
    check_largest_rock_fits(p)
}

/// The largest rock must fit the domain: across it with a wall gap of min_gap·d each side,
/// and along it. Named after the size that is short: the height, the width, or (when the rock
/// alone fits across) min_gap.
fn check_largest_rock_fits(p: &RockfillParams) -> Result<(), GenerateError> {
    let d_max = p.grading[p.grading.len() - 1][0];
    let gap = p.min_gap * p.particle_diameter;
    let smaller = "or smaller rocks (scene.grading's last d, or scene.rock_d_max)";
    if d_max >= p.height as f64 {
        return Err(GenerateError::bad(
            "height",
            p.height,
            format!("the largest rock (d = {d_max}) does not fit: allowed > {d_max}, {smaller}"),
        ));
    }
    if d_max + 2.0 * gap < p.width as f64 {
        return Ok(());
    }
    if d_max >= p.width as f64 {
        return Err(GenerateError::bad(
            "width",
            p.width,
            format!(
                "the largest rock (d = {d_max}) plus the wall gaps (2 × min_gap·particle_diameter = 2 × {gap}) \
                 does not fit: allowed > {}, {smaller}",
                d_max + 2.0 * gap
            ),
        ));
    }
    Err(GenerateError::bad(
        "min_gap",
        p.min_gap,
        format!(
            "the wall gaps (2 × min_gap·particle_diameter = 2 × {gap}) leave no room across the width {} \
             for the largest rock (d = {d_max}): allowed < {}",
            p.width,
            0.5 * (p.width as f64 - d_max) / p.particle_diameter
        ),
    ))
}

/// Generates the rockfill; see the module docs.
pub fn rockfill(p: &RockfillParams) -> Result<Rockfill, GenerateError> {
    if !(p.particle_diameter.is_finite() && p.particle_diameter > 0.0) {
        return Err(GenerateError::bad(
            "particle_diameter",
            p.particle_diameter,
            "must be finite and > 0",
        ));
    }
    check_params(p)?;
    let (w, h) = (p.width as f64, p.height as f64);
    let polygonal = matches!(p.shape, RockShape::Polygon { .. });
    let rocks = place_rocks(p);
    let reached = rocks.placed / (w * h);
    if p.rocks && (reached - p.rock_fraction).abs() > ROCK_FRACTION_TOLERANCE {
        return Err(GenerateError::bad(
            "rock_fraction",
            p.rock_fraction,
            format!(
                "cannot place rocks to within {ROCK_FRACTION_TOLERANCE} of the target: reached {reached:.4} \
                 with {} rocks (min_gap = {} d keeps them apart)",
                rocks.diameters.len(),
                p.min_gap
            ),
        ));
    }
    let (particles, phi_s_reached) = pack_between_rocks(p, &rocks.bounds, rocks.placed)?;
    let max_width = p.max_ar * p.particle_diameter;
    let throats = if polygonal {
        // The polygons' own gaps, as the channel meter will find them.
        let outlines: Vec<Polygon> = rocks
            .polygons
            .iter()
            .filter_map(|pts| Polygon::new(pts.clone()).ok())
            .collect();
        find_polygon_throats(&outlines, w, h, true, max_width)
    } else {
        find_throats(&rocks.bounds, w, h, true, max_width)
    };
    let throat_ar: Vec<f64> = throats
        .iter()
        .map(|t| t.width / p.particle_diameter)
        .collect();
    let gap_min = throats
        .iter()
        .map(|t| t.width)
        .fold(f64::INFINITY, f64::min);
    Ok(Rockfill {
        scene: GeneratedScene {
            width: p.width,
            height: p.height,
            rocks: if polygonal { Vec::new() } else { rocks.bounds },
            particles,
            phi_s_reached,
            gap: if gap_min.is_finite() { gap_min } else { w },
        },
        polygons: rocks.polygons,
        rock_fraction_reached: reached,
        rock_diameters: rocks.diameters,
        rock_areas: rocks.areas,
        throat_ar,
    })
}

/// The rocks [`place_rocks`] placed.
struct PlacedRocks {
    /// Each rock's circumscribed disc, in placement order.
    bounds: Vec<Disc>,
    /// Polygon rocks' outlines (empty for disc rocks).
    polygons: Vec<Vec<[f64; 2]>>,
    diameters: Vec<f64>,
    areas: Vec<f64>,
    /// Their summed true area.
    placed: f64,
}

/// Places rocks of the grading until their area reaches `rock_fraction` of the domain: first
/// a batch whose summed (disc) area makes the target, largest first; then top-ups, until
/// [`TOP_UP_FAILURES`] rocks in a row find no place. A rock is kept only when it brings the
/// area closer to the target.
fn place_rocks(p: &RockfillParams) -> PlacedRocks {
    let (w, h) = (p.width as f64, p.height as f64);
    let gap = p.min_gap * p.particle_diameter;
    let target = p.rock_fraction * w * h;
    let mut rng = Rng::new(p.seed);
    let d_max = p.grading[p.grading.len() - 1][0];
    let mut grid = RockGrid::new(w, h, d_max + gap);
    let mut rocks = PlacedRocks {
        bounds: Vec::new(),
        polygons: Vec::new(),
        diameters: Vec::new(),
        areas: Vec::new(),
        placed: 0.0,
    };
    let mut batch = Vec::new();
    let mut drawn = 0.0;
    while p.rocks && drawn < target {
        let d = draw_diameter(&p.grading, &mut rng);
        drawn += PI * d * d / 4.0;
        batch.push(d);
    }
    batch.sort_by(|a, b| b.total_cmp(a));
    let mut queue = batch.into_iter();
    let mut failures = 0;
    while p.rocks && (target - rocks.placed) / (w * h) > 0.0 && failures < TOP_UP_FAILURES {
        let d = queue
            .next()
            .unwrap_or_else(|| draw_diameter(&p.grading, &mut rng));
        let done = place_one_rock(p, d, target, &mut grid, &mut rng, &mut rocks);
        failures = if done { 0 } else { failures + 1 };
    }
    rocks.bounds = grid.rocks;
    rocks
}

/// Tries [`PLACE_TRIES`] random spots for one rock of diameter `d` clear of the others by
/// `min_gap` and of the side walls; true when it was placed.
fn place_one_rock(
    p: &RockfillParams,
    d: f64,
    target: f64,
    grid: &mut RockGrid,
    rng: &mut Rng,
    rocks: &mut PlacedRocks,
) -> bool {
    let (w, h) = (p.width as f64, p.height as f64);
    let gap = p.min_gap * p.particle_diameter;
    let r = 0.5 * d;
    let polygonal = matches!(p.shape, RockShape::Polygon { .. });
    let (y_lo, y_hi) = if polygonal { (r, h - r) } else { (0.0, h) };
    for _ in 0..PLACE_TRIES {
        let x = rng.range(r + gap, w - r - gap);
        let y = rng.range(y_lo, y_hi);
        if !grid.clear(x, y, r, gap, true) {
            continue;
        }
        let (shape, area) = match p.shape {
            RockShape::Disc => (None, PI * r * r),
            RockShape::Polygon {
                vertices,
                roughness,
            } => {
                let poly = polygon_rock(x, y, r, vertices, roughness, rng);
                let a = polygon_area(&poly);
                (Some(poly), a)
            }
        };
        // Only a rock that brings the area closer to the target.
        if rocks.placed + area - target > target - rocks.placed {
            return false;
        }
        grid.add(Disc { x, y, radius: r });
        rocks.polygons.extend(shape);
        rocks.diameters.push(d);
        rocks.areas.push(area);
        rocks.placed += area;
        return true;
    }
    false
}

/// Packs the moving discs around the rocks' circumscribed discs `bounds` to φ_s of the true
/// free area (the domain less the rocks' `placed` area): the discs and the φ_s reached.
fn pack_between_rocks(
    p: &RockfillParams,
    bounds: &[Disc],
    placed: f64,
) -> Result<(Vec<Disc>, f64), GenerateError> {
    let (w, h) = (p.width as f64, p.height as f64);
    // The packing sees the circumscribed circles; φ_s counts the true free area.
    let free_true = w * h - placed;
    let free_bound = w * h - obstacle_area_inside(w, h, bounds, true);
    let pack_target = p.phi_s * free_true / free_bound.max(1e-9);
    let (particles, _) = pack_discs(
        w,
        h,
        bounds,
        p.particle_diameter,
        pack_target,
        true,
        p.seed.wrapping_add(1),
    )
    .map_err(|e| match e {
        GenerateError::PhiNotReached {
            reached,
            placed,
            diameter,
            ..
        } => GenerateError::PhiNotReached {
            target: p.phi_s,
            reached: reached * free_bound / free_true,
            placed,
            diameter,
        },
        other => other,
    })?;
    let disc_area = PI * 0.25 * p.particle_diameter * p.particle_diameter;
    let phi_s_reached = particles.len() as f64 * disc_area / free_true;
    Ok((particles, phi_s_reached))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> RockfillParams {
        RockfillParams {
            width: 200,
            height: 200,
            grading: vec![[20.0, 0.0], [30.0, 0.4], [50.0, 1.0]],
            rock_fraction: 0.4,
            min_gap: 1.0,
            phi_s: 0.2,
            particle_diameter: 6.0,
            seed: 3,
            rocks: true,
            shape: RockShape::Disc,
            max_ar: 6.0,
        }
    }

    #[test]
    fn grading_inverse_inverts_the_cdf() {
        let g = params().grading;
        for u in [0.0, 0.1, 0.4, 0.77, 1.0] {
            assert!((grading_cdf(&g, grading_inverse(&g, u)) - u).abs() < 1e-12);
        }
    }

    #[test]
    fn rocks_keep_their_gaps() {
        let p = params();
        let r = rockfill(&p).unwrap();
        let rocks = &r.scene.rocks;
        let gap = p.min_gap * p.particle_diameter;
        for (i, a) in rocks.iter().enumerate() {
            assert!(a.x - a.radius >= gap - 1e-9 && a.x + a.radius <= 200.0 - gap + 1e-9);
            for b in &rocks[i + 1..] {
                let mut dy = a.y - b.y;
                dy -= 200.0 * (dy / 200.0).round();
                let dist = (a.x - b.x).hypot(dy);
                assert!(dist >= a.radius + b.radius + gap - 1e-9, "{a:?} {b:?}");
            }
        }
    }
}
