//! Simple polygons (lattice cells): validation, inside test, distance to the boundary and the
//! exact area they cover of a cell (the solid fraction ε of `[[obstacles]] shape = "polygon"`).

/// A simple polygon, vertices in order (either orientation), the last joined to the first.
#[derive(Clone, Debug, PartialEq)]
pub struct Polygon {
    pub points: Vec<[f64; 2]>,
}

/// Why a vertex list is not a simple polygon.
#[derive(Debug, PartialEq)]
pub enum PolygonError {
    /// Fewer than 3 vertices.
    TooFew(usize),
    /// A vertex is not finite.
    NotFinite(usize),
    /// The last vertex repeats the first (a closed ring; the closing edge is implied).
    ClosedRing { last: usize },
    /// Vertices `k` and `k + 1` coincide.
    Repeated(usize),
    /// All vertices on one line.
    Collinear,
    /// Edge `edge` (from vertex `edge` to `(edge + 1) % points`) crosses or touches edge
    /// `other`, of a polygon of `points` vertices.
    SelfIntersection {
        edge: usize,
        other: usize,
        points: usize,
    },
    /// The vertices enclose no area.
    ZeroArea,
}

impl std::fmt::Display for PolygonError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PolygonError::TooFew(n) => write!(f, "{n} points: a polygon needs at least 3"),
            PolygonError::NotFinite(k) => write!(f, "point {k} is not finite"),
            PolygonError::ClosedRing { last } => write!(
                f,
                "point {last} repeats point 0: list each vertex once (the closing edge is implied)"
            ),
            PolygonError::Repeated(k) => write!(
                f,
                "points {k} and {} coincide: list each vertex once",
                k + 1
            ),
            PolygonError::Collinear => write!(f, "the points lie on one line: they enclose no area"),
            PolygonError::SelfIntersection {
                edge,
                other,
                points,
            } => write!(
                f,
                "edge {edge} (points {edge}–{}) intersects edge {other}: the polygon must be simple",
                (edge + 1) % points
            ),
            PolygonError::ZeroArea => write!(f, "the points enclose no area"),
        }
    }
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Whether closed segments p1–p2 and q1–q2 share a point.
fn segments_touch(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> bool {
    let (d1, d2) = (cross(q1, q2, p1), cross(q1, q2, p2));
    let (d3, d4) = (cross(p1, p2, q1), cross(p1, p2, q2));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |a: [f64; 2], b: [f64; 2], p: [f64; 2], d: f64| {
        d == 0.0
            && p[0] >= a[0].min(b[0])
            && p[0] <= a[0].max(b[0])
            && p[1] >= a[1].min(b[1])
            && p[1] <= a[1].max(b[1])
    };
    on(q1, q2, p1, d1) || on(q1, q2, p2, d2) || on(p1, p2, q1, d3) || on(p1, p2, q2, d4)
}

impl Polygon {
    /// Checks the vertex list is a simple polygon: ≥ 3 finite points, non-adjacent edges
    /// disjoint, adjacent edges meeting only at their shared vertex. O(n²), once at set-up.
    pub fn new(points: Vec<[f64; 2]>) -> Result<Polygon, PolygonError> {
        let n = points.len();
        if n < 3 {
            return Err(PolygonError::TooFew(n));
        }
        if let Some(k) = points
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(PolygonError::NotFinite(k));
        }
        // Named before the intersection test, which would report each as edges touching.
        if points[n - 1] == points[0] {
            return Err(PolygonError::ClosedRing { last: n - 1 });
        }
        if let Some(k) = (0..n - 1).find(|&k| points[k] == points[k + 1]) {
            return Err(PolygonError::Repeated(k));
        }
        if points
            .iter()
            .all(|&p| cross(points[0], points[1], p) == 0.0)
        {
            return Err(PolygonError::Collinear);
        }
        let e = |k: usize| (points[k], points[(k + 1) % n]);
        for i in 0..n {
            let (a1, a2) = e(i);
            for j in i + 1..n {
                let (b1, b2) = e(j);
                let adjacent = j == i + 1 || (i == 0 && j == n - 1);
                if adjacent {
                    // Shared vertex only: the edges must not fold back onto each other.
                    let (shared, other_a, other_b) = if j == i + 1 {
                        (a2, a1, b2)
                    } else {
                        (a1, a2, b1)
                    };
                    let folds = cross(shared, other_a, other_b) == 0.0
                        && (other_a[0] - shared[0]) * (other_b[0] - shared[0])
                            + (other_a[1] - shared[1]) * (other_b[1] - shared[1])
                            > 0.0;
                    if folds || a1 == a2 {
                        return Err(PolygonError::SelfIntersection {
                            edge: i,
                            other: j,
                            points: n,
                        });
                    }
                } else if segments_touch(a1, a2, b1, b2) {
                    return Err(PolygonError::SelfIntersection {
                        edge: j,
                        other: i,
                        points: n,
                    });
                }
            }
        }
        let p = Polygon { points };
        if p.area() <= 0.0 {
            return Err(PolygonError::ZeroArea);
        }
        Ok(p)
    }

    /// Enclosed area (shoelace formula).
    pub fn area(&self) -> f64 {
        signed_area(&self.points).abs()
    }

    /// Bounding box (x0, y0, x1, y1).
    pub fn bbox(&self) -> [f64; 4] {
        self.points.iter().fold(
            [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            |b, p| {
                [
                    b[0].min(p[0]),
                    b[1].min(p[1]),
                    b[2].max(p[0]),
                    b[3].max(p[1]),
                ]
            },
        )
    }

    /// The edges as (start, end) pairs.
    pub fn edges(&self) -> impl Iterator<Item = ([f64; 2], [f64; 2])> + '_ {
        let n = self.points.len();
        (0..n).map(move |k| (self.points[k], self.points[(k + 1) % n]))
    }

    /// Even–odd inside test (a point on the boundary may fall either way).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        let mut inside = false;
        for (a, b) in self.edges() {
            if (a[1] > p[1]) != (b[1] > p[1]) {
                let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
                if p[0] < x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// The x where the edges cross the horizontal line at y (sorted): between consecutive
    /// pairs the line is inside (the scanline form of `contains`).
    pub fn crossings(&self, y: f64) -> Vec<f64> {
        let mut xs: Vec<f64> = self
            .edges()
            .filter(|(a, b)| (a[1] > y) != (b[1] > y))
            .map(|(a, b)| a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]))
            .collect();
        xs.sort_by(f64::total_cmp);
        xs
    }

    /// Exact area of the polygon inside the axis-aligned box [x0, x1] × [y0, y1]: the polygon
    /// clipped by the box's four half-planes (Sutherland–Hodgman; the box is convex, so the
    /// clip of any simple polygon has the right area, degenerate seams having none).
    pub fn area_in_box(&self, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
        let mut poly = self.points.clone();
        let planes: [(usize, f64, bool); 4] =
            [(0, x0, true), (0, x1, false), (1, y0, true), (1, y1, false)];
        for (axis, c, keep_above) in planes {
            if poly.is_empty() {
                return 0.0;
            }
            let inside = |p: &[f64; 2]| {
                if keep_above {
                    p[axis] >= c
                } else {
                    p[axis] <= c
                }
            };
            let mut out = Vec::with_capacity(poly.len() + 4);
            for k in 0..poly.len() {
                let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
                let (ia, ib) = (inside(&a), inside(&b));
                if ia {
                    out.push(a);
                }
                if ia != ib {
                    let t = (c - a[axis]) / (b[axis] - a[axis]);
                    out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
                }
            }
            poly = out;
        }
        signed_area(&poly).abs()
    }
}

fn signed_area(pts: &[[f64; 2]]) -> f64 {
    let n = pts.len();
    0.5 * (0..n)
        .map(|k| {
            let (a, b) = (pts[k], pts[(k + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
}

/// The parameter t ∈ [0, 1] of the point of the segment a–b nearest to p, with the segment's
/// direction b − a (t = 0 for a degenerate segment).
fn nearest_parameter(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> (f64, f64, f64) {
    let (ux, uy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = ux * ux + uy * uy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * ux + (p[1] - a[1]) * uy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (t, ux, uy)
}

/// The point of the segment a–b nearest to p.
pub fn nearest_on_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    let (t, ux, uy) = nearest_parameter(p, a, b);
    [a[0] + t * ux, a[1] + t * uy]
}

/// Distance from p to the segment a–b.
pub fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (t, ux, uy) = nearest_parameter(p, a, b);
    let (dx, dy) = (p[0] - a[0] - t * ux, p[1] - a[1] - t * uy);
    (dx * dx + dy * dy).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_bad_vertex_lists_naming_the_edge() {
        assert_eq!(
            Polygon::new(vec![[0.0, 0.0], [1.0, 0.0]]),
            Err(PolygonError::TooFew(2))
        );
        // A bow tie: edge 2 (points 2–3) crosses edge 0.
        let e = Polygon::new(vec![[0.0, 0.0], [2.0, 2.0], [2.0, 0.0], [0.0, 2.0]]).unwrap_err();
        assert_eq!(
            e,
            PolygonError::SelfIntersection {
                edge: 2,
                other: 0,
                points: 4
            }
        );
        // The closing edge of a bow tie is named from its last point back to point 0.
        let e = Polygon::new(vec![[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [2.0, 2.0]]).unwrap_err();
        assert!(e.to_string().contains("edge 3 (points 3–0)"), "{e}");
        // Collinear points, a closed ring and a repeated point are named as what they are,
        // not as the edges touching that they also make.
        assert_eq!(
            Polygon::new(vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]),
            Err(PolygonError::Collinear)
        );
        assert_eq!(
            Polygon::new(vec![[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 0.0]]),
            Err(PolygonError::ClosedRing { last: 3 })
        );
        assert_eq!(
            Polygon::new(vec![[0.0, 0.0], [2.0, 0.0], [2.0, 0.0], [0.0, 2.0]]),
            Err(PolygonError::Repeated(1))
        );
    }

    #[test]
    fn area_in_box_of_a_triangle_is_exact() {
        // Right triangle (0,0)-(4,0)-(0,4): the unit cell [1,2]×[1,2] lies wholly below
        // x + y = 4; the cell [2,3]×[1,2] is cut by it through (3,1)-(2,2): half inside.
        let t = Polygon::new(vec![[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]]).unwrap();
        assert_eq!(t.area(), 8.0);
        assert!((t.area_in_box(1.0, 2.0, 1.0, 2.0) - 1.0).abs() < 1e-15);
        assert!((t.area_in_box(2.0, 3.0, 1.0, 2.0) - 0.5).abs() < 1e-15);
        assert!((t.area_in_box(-1.0, 9.0, -1.0, 9.0) - 8.0).abs() < 1e-15);
        assert!(t.contains([1.0, 1.0]) && !t.contains([3.0, 3.0]));
    }
}
