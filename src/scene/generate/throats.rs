//! Finds the throats (channels) of any rockfill: the narrow passages between neighbouring
//! solids, where the moving discs may jam (the paper's Ar = throat width / d).
//!
//! The solids are the rocks and the side walls at x = 0 and x = width. A pair (rock–rock or
//! rock–wall; never wall–wall) forms a throat when
//! - its surface gap w (centre distance − Ra − Rb; for a wall, the distance from the centre
//!   to the wall line − R) is in (0, max_width], and
//! - no third rock intersects the disc whose diameter is the segment of closest approach
//!   (the Gabriel-graph test generalised to discs), so that e.g. a rock sitting between two
//!   others blocks the outer pair.
//!
//! With periodic y, rock pairs and the blocking test use the minimum image in y, so the far
//! end `p1` of a throat across y = 0/height lies outside [0, height): it is the image nearest
//! to `p0`, not wrapped back. Touching or overlapping pairs (w ≤ 0) are not throats.

use super::Disc;
use crate::domain::Axis;
use crate::scene::polygon::{nearest_on_segment, segment_distance, Polygon};

/// One side of a throat.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Side {
    /// Index into the rock list.
    Rock(usize),
    /// The wall at x = 0.
    LeftWall,
    /// The wall at x = width.
    RightWall,
}

/// A throat (channel) between two neighbouring solids: the segment of closest approach.
#[derive(Clone, Debug, PartialEq)]
pub struct Throat {
    pub a: Side,
    pub b: Side,
    /// Point of closest approach on `a`'s surface.
    pub p0: [f64; 2],
    /// Point of closest approach on `b`'s surface (or wall); see the module docs for
    /// periodic y.
    pub p1: [f64; 2],
    /// |p1 − p0|, cells.
    pub width: f64,
}

/// Throats among rocks and the side walls at x = 0 and x = width, found automatically.
///
/// Order: rock–rock pairs (i < j, lexicographic), then for each rock its left- and
/// right-wall throats. O(n³) in the number of rocks, which is fine for rockfills of tens to
/// hundreds of rocks.
pub fn find_throats(
    rocks: &[Disc],
    width: f64,
    height: f64,
    periodic_y: bool,
    max_width: f64,
) -> Vec<Throat> {
    let y_axis = Axis {
        length: height,
        periodic: periodic_y,
    };
    let dy = |a: f64, b: f64| y_axis.min_image(a - b);
    // Whether any rock other than `skip` cuts the disc on the segment p0–p1.
    let blocked = |p0: [f64; 2], p1: [f64; 2], skip: &[usize]| {
        let m = [0.5 * (p0[0] + p1[0]), 0.5 * (p0[1] + p1[1])];
        let half = 0.5 * (p1[0] - p0[0]).hypot(p1[1] - p0[1]);
        rocks.iter().enumerate().any(|(k, c)| {
            !skip.contains(&k)
                && (c.x - m[0]).hypot(dy(c.y, m[1])) < half + c.radius - 1e-9 * (1.0 + half)
        })
    };
    let in_range = |w: f64| w > 0.0 && w <= max_width;
    let mut throats = Vec::new();
    for (i, a) in rocks.iter().enumerate() {
        for (j, b) in rocks.iter().enumerate().skip(i + 1) {
            let (ux, uy) = (b.x - a.x, dy(b.y, a.y));
            let dist = ux.hypot(uy);
            let w = dist - a.radius - b.radius;
            if !in_range(w) {
                continue;
            }
            let (ux, uy) = (ux / dist, uy / dist);
            let p0 = [a.x + a.radius * ux, a.y + a.radius * uy];
            let p1 = [a.x + (dist - b.radius) * ux, a.y + (dist - b.radius) * uy];
            if !blocked(p0, p1, &[i, j]) {
                throats.push(Throat::from_rock(i, Side::Rock(j), p0, p1, w));
            }
        }
    }
    for (i, a) in rocks.iter().enumerate() {
        let walls = [
            (Side::LeftWall, a.x - a.radius, -1.0, 0.0),
            (Side::RightWall, width - a.x - a.radius, 1.0, width),
        ];
        for (side, w, dir, wall_x) in walls {
            if !in_range(w) {
                continue;
            }
            let p0 = [a.x + dir * a.radius, a.y];
            let p1 = [wall_x, a.y];
            if !blocked(p0, p1, &[i]) {
                throats.push(Throat::from_rock(i, side, p0, p1, w));
            }
        }
    }
    throats
}

impl Throat {
    /// The throat from rock `i` to `b` along p0 → p1, of width `width`.
    fn from_rock(i: usize, b: Side, p0: [f64; 2], p1: [f64; 2], width: f64) -> Throat {
        Throat {
            a: Side::Rock(i),
            b,
            p0,
            p1,
            width,
        }
    }
}

/// Throats among polygon rocks and the side walls, by the same definition as
/// [`find_throats`] with each rock's own surface in place of a circle:
/// - a rock pair's throat is the segment of closest approach between the two polygons (the
///   nearest vertex–edge pair either way, which is where two disjoint polygons come closest),
///   its width the polygon gap;
/// - a rock–wall throat runs horizontally from the rock's leftmost (rightmost) vertex to the
///   wall, its width that vertex's distance to the wall;
/// - it counts when the width is in (0, max_width] and no third rock comes within the disc
///   whose diameter is the segment (polygon–point distance below the radius, or containing
///   the centre).
///
/// With periodic y the pairs and the blocking test use the nearest image in y (`p1` may then
/// lie outside [0, height), as for discs). Order as [`find_throats`]: pairs (i < j), then each
/// rock's left- and right-wall throats. Pairs whose bounding boxes are more than `max_width`
/// apart are skipped before any distance is computed.
pub fn find_polygon_throats(
    rocks: &[Polygon],
    width: f64,
    height: f64,
    periodic_y: bool,
    max_width: f64,
) -> Vec<Throat> {
    let boxes: Vec<[f64; 4]> = rocks.iter().map(Polygon::bbox).collect();
    let shifts: &[f64] = if periodic_y {
        &[0.0, -height, height]
    } else {
        &[0.0]
    };
    // Gap between the boxes of a and of b shifted by sh in y.
    let box_gap = |a: &[f64; 4], b: &[f64; 4], sh: f64| {
        let gx = (b[0] - a[2]).max(a[0] - b[2]).max(0.0);
        let gy = (b[1] + sh - a[3]).max(a[1] - b[3] - sh).max(0.0);
        gx.hypot(gy)
    };
    // Whether a rock other than `skip` comes within the disc of diameter p0–p1.
    let blocked = |p0: [f64; 2], p1: [f64; 2], skip: &[usize]| {
        let m = [0.5 * (p0[0] + p1[0]), 0.5 * (p0[1] + p1[1])];
        let half = 0.5 * (p1[0] - p0[0]).hypot(p1[1] - p0[1]);
        let reach = half - 1e-9 * (1.0 + half);
        let disc_box = [m[0] - half, m[1] - half, m[0] + half, m[1] + half];
        rocks.iter().enumerate().any(|(k, poly)| {
            !skip.contains(&k)
                && shifts.iter().any(|&sh| {
                    if box_gap(&disc_box, &boxes[k], sh) > half {
                        return false;
                    }
                    let q = [m[0], m[1] - sh];
                    poly.contains(q) || point_distance(poly, q) < reach
                })
        })
    };
    let in_range = |w: f64| w > 0.0 && w <= max_width;
    let mut throats = Vec::new();
    for i in 0..rocks.len() {
        for j in i + 1..rocks.len() {
            let best = shifts
                .iter()
                .filter(|&&sh| box_gap(&boxes[i], &boxes[j], sh) <= max_width)
                .map(|&sh| closest_approach(&rocks[i], &rocks[j], sh))
                .min_by(|a, b| a.2.total_cmp(&b.2));
            let Some((p0, p1, w)) = best else {
                continue;
            };
            if in_range(w) && !blocked(p0, p1, &[i, j]) {
                throats.push(Throat::from_rock(i, Side::Rock(j), p0, p1, w));
            }
        }
    }
    for (i, poly) in rocks.iter().enumerate() {
        let left = poly
            .points
            .iter()
            .copied()
            .min_by(|a, b| a[0].total_cmp(&b[0]));
        let right = poly
            .points
            .iter()
            .copied()
            .max_by(|a, b| a[0].total_cmp(&b[0]));
        let walls = [(Side::LeftWall, left, 0.0), (Side::RightWall, right, width)];
        for (side, vertex, wall_x) in walls {
            let Some(v) = vertex else { continue };
            let w = (wall_x - v[0]).abs();
            let p1 = [wall_x, v[1]];
            if in_range(w) && !blocked(v, p1, &[i]) {
                throats.push(Throat::from_rock(i, side, v, p1, w));
            }
        }
    }
    throats
}

/// Distance from p to the polygon's boundary.
fn point_distance(poly: &Polygon, p: [f64; 2]) -> f64 {
    poly.edges()
        .map(|(a, b)| segment_distance(p, a, b))
        .fold(f64::INFINITY, f64::min)
}

/// The segment of closest approach from polygon a to polygon b shifted by sh in y: (point on
/// a, point on b shifted, gap), over every vertex of one against every edge of the other.
fn closest_approach(a: &Polygon, b: &Polygon, sh: f64) -> ([f64; 2], [f64; 2], f64) {
    let shift = |p: [f64; 2]| [p[0], p[1] + sh];
    let mut best = ([0.0; 2], [0.0; 2], f64::INFINITY);
    let mut consider = |pa: [f64; 2], pb: [f64; 2]| {
        let d = (pb[0] - pa[0]).hypot(pb[1] - pa[1]);
        if d < best.2 {
            best = (pa, pb, d);
        }
    };
    for &v in &a.points {
        for (e0, e1) in b.edges() {
            consider(v, nearest_on_segment(v, shift(e0), shift(e1)));
        }
    }
    for &v in &b.points {
        let v = shift(v);
        for (e0, e1) in a.edges() {
            consider(nearest_on_segment(v, e0, e1), v);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::super::single_channel::{single_channel, SingleChannelParams};
    use super::*;

    fn disc(x: f64, y: f64, radius: f64) -> Disc {
        Disc { x, y, radius }
    }

    #[test]
    fn single_channel_has_one_throat_of_width_ar_d() {
        for ar in [1.3, 1.7, 2.5, 5.0, 9.0] {
            let s = single_channel(&SingleChannelParams {
                ar,
                phi_s: 0.25,
                particle_diameter: 8.0,
                width: 80,
                height: 100,
                seed: 1,
                rocks: true,
                rock_layout: super::super::RockLayout::TouchingWalls,
            })
            .unwrap();
            let t = find_throats(&s.rocks, 80.0, 100.0, true, 80.0);
            assert_eq!(t.len(), 1, "ar {ar}: {t:?}");
            let t = &t[0];
            assert_eq!((t.a, t.b), (Side::Rock(0), Side::Rock(1)));
            assert!((t.width - ar * 8.0).abs() < 1e-9);
            let (a, b) = (s.rocks[0], s.rocks[1]);
            assert!((t.p0[0] - (a.x + a.radius)).abs() < 1e-9 && t.p0[1] == 50.0);
            assert!((t.p1[0] - (b.x - b.radius)).abs() < 1e-9 && t.p1[1] == 50.0);
        }
    }

    #[test]
    fn touching_wall_is_not_a_throat() {
        let rocks = [disc(10.0, 50.0, 10.0), disc(70.0, 50.0, 10.0)];
        let t = find_throats(&rocks, 80.0, 100.0, true, 100.0);
        assert!(t.iter().all(|t| matches!(t.b, Side::Rock(_))), "{t:?}");
    }

    #[test]
    fn middle_rock_blocks_the_outer_pair() {
        let row = [
            disc(20.0, 50.0, 5.0),
            disc(50.0, 50.0, 5.0),
            disc(80.0, 50.0, 5.0),
        ];
        let t = find_throats(&row, 100.0, 100.0, false, 100.0);
        let pairs: Vec<(Side, Side, f64)> = t.iter().map(|t| (t.a, t.b, t.width)).collect();
        assert_eq!(
            pairs,
            vec![
                (Side::Rock(0), Side::Rock(1), 20.0),
                (Side::Rock(1), Side::Rock(2), 20.0),
                (Side::Rock(0), Side::LeftWall, 15.0),
                (Side::Rock(2), Side::RightWall, 15.0),
            ]
        );
        // Lifted well clear of the line, the middle rock no longer blocks the outer pair.
        let mut lifted = row;
        lifted[1].y = 90.0;
        let t = find_throats(&lifted, 100.0, 100.0, false, 100.0);
        assert!(t
            .iter()
            .any(|t| (t.a, t.b) == (Side::Rock(0), Side::Rock(2)) && t.width == 50.0));
    }

    #[test]
    fn max_width_filters() {
        let row = [disc(20.0, 50.0, 5.0), disc(50.0, 50.0, 5.0)];
        let t = find_throats(&row, 70.0, 100.0, false, 16.0);
        assert_eq!(t.len(), 2, "{t:?}");
        assert!(t.iter().all(|t| t.width <= 16.0));
    }

    #[test]
    fn periodic_pairs_use_the_minimum_image() {
        let rocks = [disc(40.0, 5.0, 4.0), disc(40.0, 95.0, 4.0)];
        let t = find_throats(&rocks, 80.0, 100.0, true, 5.0);
        assert_eq!(t.len(), 1, "{t:?}");
        assert!((t[0].width - 2.0).abs() < 1e-9);
        assert_eq!(t[0].p0, [40.0, 1.0]);
        assert!(
            (t[0].p1[1] - -1.0).abs() < 1e-9,
            "p1 stays on the image below y = 0"
        );
        // Without periodicity they are 82 cells apart.
        assert!(find_throats(&rocks, 80.0, 100.0, false, 5.0).is_empty());
    }
}
