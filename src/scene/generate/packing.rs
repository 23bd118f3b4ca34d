//! Packs non-overlapping moving discs of one diameter into the free space around fixed
//! obstacles, to a target area fraction.
//!
//! Random sequential addition of monodisperse discs jams near φ ≈ 0.5 (lower in a narrow
//! box), short of the paper's φ_s = 0.46 once clearances are added. So the packing starts
//! from a dense lattice instead:
//!
//! 1. a hexagonal lattice of spacing `s` (rows adjusted so that, with periodic y, an even
//!    number of rows tiles the height exactly), with a seeded random offset, keeping the
//!    sites that clear the walls and obstacles;
//! 2. `s` is lowered from the spacing that would tile the free area with exactly the target
//!    count until enough sites survive, so the lattice is as loose as the count allows;
//! 3. a seeded random subset of the target count is taken;
//! 4. a few sweeps of hard-disc Monte Carlo shaking (random moves, rejected on any overlap)
//!    break up the lattice order while keeping every clearance.
//!
//! Neighbour checks use a cell grid (cell side ≥ d + clearance), so each check is O(1) and
//! the whole packing is O(N) per lattice try and per sweep.
//!
//! Clearances: discs keep [`DISC_CLEARANCE`] between surfaces and [`WALL_CLEARANCE`] from the
//! side walls (and from y = 0/height when y is not periodic) and from obstacles, so that DEM
//! contacts do not start compressed.

use super::{disc_area_in_rect, Disc, GenerateError, Rng};
use crate::domain::Axis;
use std::f64::consts::PI;

/// Surface-to-surface gap kept between moving discs, cells.
pub const DISC_CLEARANCE: f64 = 0.5;
/// Gap kept between a moving disc and a wall or an obstacle, cells.
pub const WALL_CLEARANCE: f64 = 0.5;
/// Largest |reached − target| accepted for the area fraction.
pub const PHI_TOLERANCE: f64 = 0.02;

const SHAKE_SWEEPS: usize = 40;
const OFFSET_TRIES: usize = 4;

/// Area of the obstacles inside the domain: the strip 0 ≤ x ≤ width for periodic y (a rock
/// crossing y = 0/height counts once), the rectangle otherwise. Obstacles are assumed not
/// to overlap one another.
pub fn obstacle_area_inside(width: f64, height: f64, obstacles: &[Disc], periodic_y: bool) -> f64 {
    let (y0, y1) = if periodic_y {
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        (0.0, height)
    };
    obstacles
        .iter()
        .map(|o| disc_area_in_rect(o, 0.0, width, y0, y1))
        .sum()
}

/// Packs non-overlapping discs of diameter d into the free space (outside `obstacles`,
/// inside the domain) to reach `target_phi` = disc area / free area. `periodic_y`: discs may
/// wrap across y = 0/height (distances use the minimum image); x always has walls at 0 and
/// width (discs must satisfy radius <= x <= width - radius).
///
/// Without periodic y, y = 0 and y = height are walls too. Returns the discs and the area
/// fraction reached (exact: disc area / (width·height − obstacle area inside the domain)),
/// or [`GenerateError::PhiNotReached`] when it differs from the target by more than
/// [`PHI_TOLERANCE`]. The same arguments always give the same discs.
pub fn pack_discs(
    width: f64,
    height: f64,
    obstacles: &[Disc],
    d: f64,
    target_phi: f64,
    periodic_y: bool,
    seed: u64,
) -> Result<(Vec<Disc>, f64), GenerateError> {
    check_positive("width", width)?;
    check_positive("height", height)?;
    check_positive("particle_diameter", d)?;
    if !(0.0..1.0).contains(&target_phi) {
        return Err(GenerateError::bad(
            "phi_s",
            target_phi,
            "the area fraction must be in [0, 1)",
        ));
    }
    if let Some(o) = obstacles
        .iter()
        .find(|o| !(o.x.is_finite() && o.y.is_finite() && o.radius.is_finite() && o.radius >= 0.0))
    {
        return Err(GenerateError::bad(
            "obstacles",
            format!("{o:?}"),
            "an obstacle has a non-finite position or a negative radius",
        ));
    }
    let r = 0.5 * d;
    if d + 2.0 * WALL_CLEARANCE > width {
        return Err(GenerateError::bad(
            "particle_diameter",
            d,
            format!("a disc plus wall clearance does not fit across width {width}"),
        ));
    }
    let free = width * height - obstacle_area_inside(width, height, obstacles, periodic_y);
    if free <= 0.0 {
        return Err(GenerateError::bad(
            "obstacles",
            format!("{} discs", obstacles.len()),
            "the obstacles leave no free area",
        ));
    }
    let disc_area = PI * r * r;
    let target_n = (target_phi * free / disc_area).round() as usize;
    let space = Space::new(width, height, periodic_y, d, obstacles);
    let mut rng = Rng::new(seed);

    let mut sites = if target_n == 0 {
        Vec::new()
    } else {
        lattice_sites(&space, target_n, free, &mut rng)
    };
    let n = sites.len().min(target_n);
    let reached = n as f64 * disc_area / free;
    if (reached - target_phi).abs() > PHI_TOLERANCE {
        return Err(GenerateError::PhiNotReached {
            target: target_phi,
            reached,
            placed: n,
            diameter: d,
        });
    }
    // Random subset, kept in lattice order so the output reads bottom-up.
    let mut order: Vec<usize> = (0..sites.len()).collect();
    rng.shuffle(&mut order);
    order.truncate(n);
    order.sort_unstable();
    sites = order.into_iter().map(|i| sites[i]).collect();

    let discs = shake(&space, sites, &mut rng);
    Ok((discs, reached))
}

fn check_positive(name: &'static str, v: f64) -> Result<(), GenerateError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(GenerateError::bad(name, v, "must be finite and > 0"))
    }
}

/// The domain, its walls and obstacles as seen by the centre of a disc of diameter d.
struct Space {
    width: f64,
    height: f64,
    periodic: bool,
    d: f64,
    /// Obstacles as (x, y, exclusion radius = R + r + wall clearance).
    obstacles: Vec<(f64, f64, f64)>,
    grid: Grid,
    /// Obstacle indices per grid cell (each obstacle in every cell its exclusion box covers).
    obstacle_cells: Vec<Vec<usize>>,
}

/// A uniform cell grid over the domain; cells are at least `min_cell` wide.
struct Grid {
    nx: usize,
    ny: usize,
    cw: f64,
    ch: f64,
    periodic: bool,
}

impl Grid {
    fn new(width: f64, height: f64, min_cell: f64, periodic: bool) -> Grid {
        let nx = ((width / min_cell).floor() as usize).max(1);
        let ny = ((height / min_cell).floor() as usize).max(1);
        Grid {
            nx,
            ny,
            cw: width / nx as f64,
            ch: height / ny as f64,
            periodic,
        }
    }

    fn col(&self, x: f64) -> usize {
        ((x / self.cw).floor().max(0.0) as usize).min(self.nx - 1)
    }

    /// Row of an unwrapped cell index.
    fn row_of(&self, iy: i64) -> Option<usize> {
        let n = self.ny as i64;
        if self.periodic {
            Some(iy.rem_euclid(n) as usize)
        } else if (0..n).contains(&iy) {
            Some(iy as usize)
        } else {
            None
        }
    }

    fn cell(&self, x: f64, y: f64) -> usize {
        let iy = (y / self.ch).floor() as i64;
        let row = self
            .row_of(iy)
            .unwrap_or(if iy < 0 { 0 } else { self.ny - 1 });
        row * self.nx + self.col(x)
    }

    /// Cells overlapping the box [x0, x1] × [y0, y1] (y wrapped when periodic), each once.
    fn cells_in_box(&self, x0: f64, x1: f64, y0: f64, y1: f64) -> Vec<usize> {
        if x1 < 0.0 || x0 > self.nx as f64 * self.cw {
            return Vec::new();
        }
        let (c0, c1) = (self.col(x0), self.col(x1));
        let (r0, r1) = ((y0 / self.ch).floor() as i64, (y1 / self.ch).floor() as i64);
        let mut rows: Vec<usize> = if self.periodic && r1 - r0 + 1 >= self.ny as i64 {
            (0..self.ny).collect()
        } else {
            (r0..=r1).filter_map(|iy| self.row_of(iy)).collect()
        };
        rows.sort_unstable();
        rows.dedup();
        let mut cells = Vec::with_capacity(rows.len() * (c1 - c0 + 1));
        for row in rows {
            for c in c0..=c1 {
                cells.push(row * self.nx + c);
            }
        }
        cells
    }
}

impl Space {
    fn new(width: f64, height: f64, periodic: bool, d: f64, obstacles: &[Disc]) -> Space {
        let grid = Grid::new(width, height, d + DISC_CLEARANCE, periodic);
        let mut obstacle_cells = vec![Vec::new(); grid.nx * grid.ny];
        let obstacles: Vec<(f64, f64, f64)> = obstacles
            .iter()
            .map(|o| (o.x, o.y, o.radius + 0.5 * d + WALL_CLEARANCE))
            .collect();
        for (k, &(x, y, e)) in obstacles.iter().enumerate() {
            for c in grid.cells_in_box(x - e, x + e, y - e, y + e) {
                obstacle_cells[c].push(k);
            }
        }
        Space {
            width,
            height,
            periodic,
            d,
            obstacles,
            grid,
            obstacle_cells,
        }
    }

    /// Lowest and highest admissible centre coordinate across x (and along y without
    /// periodicity).
    fn x_range(&self) -> (f64, f64) {
        let m = 0.5 * self.d + WALL_CLEARANCE;
        (m, self.width - m)
    }

    fn y_range(&self) -> (f64, f64) {
        let m = 0.5 * self.d + WALL_CLEARANCE;
        (m, self.height - m)
    }

    fn y_axis(&self) -> Axis {
        Axis {
            length: self.height,
            periodic: self.periodic,
        }
    }

    fn wrap_y(&self, y: f64) -> f64 {
        self.y_axis().wrap(y)
    }

    fn dy(&self, a: f64, b: f64) -> f64 {
        self.y_axis().min_image(a - b)
    }

    /// Whether a disc centred at (x, y) clears the walls and obstacles.
    fn admissible(&self, x: f64, y: f64) -> bool {
        let (x0, x1) = self.x_range();
        if x < x0 || x > x1 {
            return false;
        }
        if !self.periodic {
            let (y0, y1) = self.y_range();
            if y < y0 || y > y1 {
                return false;
            }
        }
        self.obstacle_cells[self.grid.cell(x, y)].iter().all(|&k| {
            let (ox, oy, e) = self.obstacles[k];
            let (dx, dy) = (x - ox, self.dy(y, oy));
            dx * dx + dy * dy >= e * e
        })
    }
}

/// Sites of the loosest hexagonal lattice (over a descending range of spacings, each with a
/// few seeded offsets) that gives at least `target` admissible sites; the best found when
/// none does.
fn lattice_sites(space: &Space, target: usize, free: f64, rng: &mut Rng) -> Vec<[f64; 2]> {
    let s_min = space.d + DISC_CLEARANCE;
    // The spacing whose hexagonal cells (area s²·√3/2) tile the free area with `target`.
    let s_fit = (2.0 * free / (3f64.sqrt() * target as f64)).sqrt();
    let mut s = s_fit.max(s_min);
    let mut best: Vec<[f64; 2]> = Vec::new();
    loop {
        let at_min = s <= s_min;
        let s_try = s.max(s_min);
        for _ in 0..OFFSET_TRIES {
            let (ux, uy) = (rng.uniform(), rng.uniform());
            let sites = hex_lattice(space, s_try, ux, uy);
            if sites.len() >= target {
                return sites;
            }
            if sites.len() > best.len() {
                best = sites;
            }
        }
        if at_min {
            return best;
        }
        s *= 0.995;
    }
}

/// Admissible sites of a hexagonal lattice of in-row spacing `s`; `ux`, `uy` in [0, 1)
/// shift it. With periodic y the row count is even and the rows tile the height exactly, so
/// the staggering matches across y = 0/height and no pair is closer than `s`.
fn hex_lattice(space: &Space, s: f64, ux: f64, uy: f64) -> Vec<[f64; 2]> {
    let row_gap = s * 3f64.sqrt() / 2.0;
    let rows: Vec<f64> = if space.periodic {
        let mut n = (space.height / row_gap).floor() as usize;
        n -= n % 2;
        if n == 0 && space.height >= s {
            // One row: its own images are `height` ≥ s away.
            n = 1;
        }
        let dy = space.height / n.max(1) as f64;
        (0..n).map(|i| space.wrap_y((uy + i as f64) * dy)).collect()
    } else {
        let (y0, y1) = space.y_range();
        if y1 < y0 {
            return Vec::new();
        }
        let n = ((y1 - y0) / row_gap).floor() as usize + 1;
        let spare = (y1 - y0) - (n - 1) as f64 * row_gap;
        (0..n)
            .map(|i| y0 + uy * spare + i as f64 * row_gap)
            .collect()
    };
    let (x0, x1) = space.x_range();
    let mut sites = Vec::new();
    for (i, &y) in rows.iter().enumerate() {
        let shift = x0 + (ux + 0.5 * (i % 2) as f64) * s;
        let mut x = shift - s * ((shift - x0) / s).floor();
        while x <= x1 {
            if space.admissible(x, y) {
                sites.push([x, y]);
            }
            x += s;
        }
    }
    sites
}

/// Hard-disc Monte Carlo: each sweep tries one random move per disc (random order) and
/// rejects any move that breaks a clearance; the step adapts to keep about 40 % accepted.
fn shake(space: &Space, sites: Vec<[f64; 2]>, rng: &mut Rng) -> Vec<Disc> {
    let mut pos = sites;
    let g = &space.grid;
    let mut cells: Vec<Vec<usize>> = vec![Vec::new(); g.nx * g.ny];
    let mut cell_of: Vec<usize> = pos.iter().map(|p| g.cell(p[0], p[1])).collect();
    for (i, &c) in cell_of.iter().enumerate() {
        cells[c].push(i);
    }
    let min_d2 = (space.d + DISC_CLEARANCE).powi(2);
    let clear = |pos: &[[f64; 2]], cells: &[Vec<usize>], i: usize, x: f64, y: f64| {
        let r = space.d + DISC_CLEARANCE;
        g.cells_in_box(x - r, x + r, y - r, y + r)
            .into_iter()
            .flat_map(|c| cells[c].iter())
            .all(|&j| {
                if j == i {
                    return true;
                }
                let (dx, dy) = (x - pos[j][0], space.dy(y, pos[j][1]));
                dx * dx + dy * dy >= min_d2
            })
    };
    let mut step = 0.25 * space.d;
    let mut order: Vec<usize> = (0..pos.len()).collect();
    for _ in 0..SHAKE_SWEEPS {
        if pos.is_empty() {
            break;
        }
        rng.shuffle(&mut order);
        let mut accepted = 0usize;
        for &i in &order {
            let x = pos[i][0] + step * (2.0 * rng.uniform() - 1.0);
            let y = space.wrap_y(pos[i][1] + step * (2.0 * rng.uniform() - 1.0));
            if !space.admissible(x, y) || !clear(&pos, &cells, i, x, y) {
                continue;
            }
            accepted += 1;
            pos[i] = [x, y];
            let c = g.cell(x, y);
            if c != cell_of[i] {
                cells[cell_of[i]].retain(|&j| j != i);
                cells[c].push(i);
                cell_of[i] = c;
            }
        }
        let rate = accepted as f64 / pos.len() as f64;
        step *= if rate > 0.5 {
            1.2
        } else if rate < 0.3 {
            0.8
        } else {
            1.0
        };
        step = step.clamp(0.02 * space.d, space.d);
    }
    pos.into_iter()
        .map(|[x, y]| Disc {
            x,
            y,
            radius: 0.5 * space.d,
        })
        .collect()
}

/// Test helpers shared by the generators' tests: brute-force (all pairs, periodic images)
/// checks of overlap and clearance.
#[cfg(test)]
pub(crate) mod check {
    use super::*;

    /// Panics unless every disc clears the walls, the obstacles and every other disc
    /// (minimum image along a periodic y), with the packing's clearances.
    pub(crate) fn assert_valid_packing(
        width: f64,
        height: f64,
        obstacles: &[Disc],
        discs: &[Disc],
        periodic_y: bool,
    ) {
        let eps = 1e-9;
        let y_axis = Axis {
            length: height,
            periodic: periodic_y,
        };
        let dy = |a: f64, b: f64| y_axis.min_image(a - b);
        for (i, p) in discs.iter().enumerate() {
            assert!(
                p.x - p.radius >= WALL_CLEARANCE - eps
                    && p.x + p.radius <= width - WALL_CLEARANCE + eps,
                "disc {i} {p:?} crosses a side wall"
            );
            if periodic_y {
                assert!((0.0..height).contains(&p.y), "disc {i} {p:?} not wrapped");
            } else {
                assert!(
                    p.y - p.radius >= WALL_CLEARANCE - eps
                        && p.y + p.radius <= height - WALL_CLEARANCE + eps,
                    "disc {i} {p:?} crosses y = 0 or height"
                );
            }
            for (k, o) in obstacles.iter().enumerate() {
                let dist = (p.x - o.x).hypot(dy(p.y, o.y));
                assert!(
                    dist >= p.radius + o.radius + WALL_CLEARANCE - eps,
                    "disc {i} {p:?} too close to obstacle {k} {o:?}"
                );
            }
            for (j, q) in discs.iter().enumerate().skip(i + 1) {
                let dist = (p.x - q.x).hypot(dy(p.y, q.y));
                assert!(
                    dist >= p.radius + q.radius + DISC_CLEARANCE - eps,
                    "discs {i} {p:?} and {j} {q:?} closer than the clearance"
                );
            }
        }
    }

    /// Disc area / free area, recomputed independently of the packer.
    pub(crate) fn phi(
        width: f64,
        height: f64,
        obstacles: &[Disc],
        discs: &[Disc],
        periodic_y: bool,
    ) -> f64 {
        let area: f64 = discs.iter().map(|p| PI * p.radius * p.radius).sum();
        area / (width * height - obstacle_area_inside(width, height, obstacles, periodic_y))
    }
}

#[cfg(test)]
mod tests {
    use super::check::{assert_valid_packing, phi};
    use super::*;

    #[test]
    fn packs_an_empty_periodic_box_to_the_target() {
        for target in [0.1, 0.25, 0.35, 0.46, 0.5, 0.55] {
            let (discs, reached) = pack_discs(80.0, 100.0, &[], 8.0, target, true, 3).unwrap();
            assert!(
                (reached - target).abs() <= PHI_TOLERANCE,
                "{target}: {reached}"
            );
            assert!((phi(80.0, 100.0, &[], &discs, true) - reached).abs() < 1e-12);
            assert_valid_packing(80.0, 100.0, &[], &discs, true);
        }
    }

    #[test]
    fn packs_a_walled_box_around_obstacles() {
        let rocks = [
            Disc {
                x: 30.0,
                y: 40.0,
                radius: 15.0,
            },
            // Partly outside the domain: only the part inside counts as excluded area.
            Disc {
                x: 115.0,
                y: 90.0,
                radius: 12.0,
            },
        ];
        let (discs, reached) = pack_discs(120.0, 100.0, &rocks, 6.0, 0.46, false, 11).unwrap();
        assert!((reached - 0.46).abs() <= PHI_TOLERANCE);
        assert!((phi(120.0, 100.0, &rocks, &discs, false) - reached).abs() < 1e-12);
        assert_valid_packing(120.0, 100.0, &rocks, &discs, false);
    }

    #[test]
    fn wraps_across_periodic_y() {
        // A rock across y = 0: discs must avoid both of its images.
        let rocks = [Disc {
            x: 40.0,
            y: 2.0,
            radius: 20.0,
        }];
        let (discs, reached) = pack_discs(80.0, 100.0, &rocks, 8.0, 0.46, true, 5).unwrap();
        assert!((reached - 0.46).abs() <= PHI_TOLERANCE);
        assert_valid_packing(80.0, 100.0, &rocks, &discs, true);
        // Free area counts the rock once, although it crosses y = 0.
        let free = 8000.0 - PI * 400.0;
        assert!((reached - discs.len() as f64 * PI * 16.0 / free).abs() < 1e-12);
    }

    #[test]
    fn is_reproducible_from_the_seed() {
        let a = pack_discs(80.0, 100.0, &[], 8.0, 0.35, true, 42).unwrap();
        let b = pack_discs(80.0, 100.0, &[], 8.0, 0.35, true, 42).unwrap();
        let c = pack_discs(80.0, 100.0, &[], 8.0, 0.35, true, 43).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.0.len(), c.0.len());
        assert_ne!(a.0, c.0);
    }

    #[test]
    fn zero_target_gives_no_discs() {
        let (discs, reached) = pack_discs(80.0, 100.0, &[], 8.0, 0.0, true, 1).unwrap();
        assert!(discs.is_empty());
        assert_eq!(reached, 0.0);
    }

    #[test]
    fn unreachable_target_names_phi_s() {
        // Hexagonal packing with 0.5-cell clearance tops out near 0.9069·(8/8.5)² ≈ 0.80.
        let err = pack_discs(80.0, 100.0, &[], 8.0, 0.8, true, 1).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, GenerateError::PhiNotReached { .. }), "{msg}");
        assert!(msg.contains("phi_s") && msg.contains("0.8000"), "{msg}");
    }

    #[test]
    fn rejects_bad_parameters() {
        let e = pack_discs(80.0, 100.0, &[], -1.0, 0.3, true, 1).unwrap_err();
        assert!(e.to_string().contains("particle_diameter"));
        let e = pack_discs(80.0, 100.0, &[], 8.0, 1.2, true, 1).unwrap_err();
        assert!(e.to_string().contains("phi_s"));
        let e = pack_discs(6.0, 100.0, &[], 8.0, 0.3, true, 1).unwrap_err();
        assert!(e.to_string().contains("particle_diameter"));
        let e = pack_discs(0.0, 100.0, &[], 8.0, 0.3, true, 1).unwrap_err();
        assert!(e.to_string().contains("width"));
    }
}
