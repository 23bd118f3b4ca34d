//! One representation of the fixed geometry (`[[obstacles]]`): every shape — circle,
//! rectangle, polygon, image mask — is rasterised once, at scene set-up, into
//! - the bounce-back solids of the fluid: a cell is solid when its centre lies inside a shape
//!   (the rule obstacles have always had, so circles and rectangles keep their cells);
//! - the solid fraction ε of every cell: exact area for rectangles and polygons
//!   (`Polygon::area_in_box`), `samples × samples` sub-cell points for circles and images.
//!   Shapes that meet in one cell add up (capped at 1). ε is what the rock fraction reports;
//!   for a straight edge, centre inside ⇔ ε ≥ ½, so the solid cells are the ε ≥ ½ cells away
//!   from corners;
//! - the signed distance field the moving discs touch (`dem::wall_sdf`): nodes of spacing
//!   h = 1/[`SDF_REFINE`] cells within a band of the largest moving radius + 2 cells around
//!   each surface. Polygons and rectangles get the exact distance to their edges, images the
//!   Euclidean distance transform of their pixels sampled at the nodes (error ≤ h/2 plus the
//!   pixel staircase itself), circles stay analytic.

use super::image_mask::ImageMask;
use super::polygon::{segment_distance, Polygon};
use crate::dem::wall_sdf::DistanceField;

/// Distance-field nodes per cell along each axis: h = ½ cell, cell centres are nodes.
pub const SDF_REFINE: usize = 2;

/// A fixed shape in lattice cells.
#[derive(Clone, Debug)]
pub enum Shape {
    Circle { centre: [f64; 2], radius: f64 },
    Rectangle { lo: [f64; 2], hi: [f64; 2] },
    Polygon(Polygon),
    Image(ImageMask),
}

impl Shape {
    /// Whether cell centre p is inside (the bounce-back rule).
    fn contains_centre(&self, p: [f64; 2]) -> bool {
        match self {
            Shape::Circle { centre, radius } => {
                let (dx, dy) = (p[0] - centre[0], p[1] - centre[1]);
                dx * dx + dy * dy <= radius * radius
            }
            Shape::Rectangle { lo, hi } => {
                p[0] >= lo[0] && p[0] <= hi[0] && p[1] >= lo[1] && p[1] <= hi[1]
            }
            Shape::Polygon(poly) => poly.contains(p),
            Shape::Image(img) => img.contains(p),
        }
    }

    /// Extent (x0, y0, x1, y1), cells.
    fn bbox(&self) -> [f64; 4] {
        match self {
            Shape::Circle { centre, radius } => [
                centre[0] - radius,
                centre[1] - radius,
                centre[0] + radius,
                centre[1] + radius,
            ],
            Shape::Rectangle { lo, hi } => [lo[0], lo[1], hi[0], hi[1]],
            Shape::Polygon(p) => p.bbox(),
            Shape::Image(img) => img.bbox(),
        }
    }

    /// ε of the cell with lower-left corner (x, y).
    fn cell_fraction(&self, x: f64, y: f64, samples: usize) -> f64 {
        match self {
            Shape::Rectangle { lo, hi } => {
                let w = (hi[0].min(x + 1.0) - lo[0].max(x)).max(0.0);
                let h = (hi[1].min(y + 1.0) - lo[1].max(y)).max(0.0);
                w * h
            }
            Shape::Polygon(p) => p.area_in_box(x, x + 1.0, y, y + 1.0),
            Shape::Circle { .. } | Shape::Image(_) => {
                let n = samples.max(1);
                let mut inside = 0usize;
                for a in 0..n {
                    for b in 0..n {
                        let p = [
                            x + (a as f64 + 0.5) / n as f64,
                            y + (b as f64 + 0.5) / n as f64,
                        ];
                        inside += usize::from(self.contains_centre(p));
                    }
                }
                inside as f64 / (n * n) as f64
            }
        }
    }
}

/// The fixed geometry rasterised once.
#[derive(Clone, Debug, Default)]
pub struct FixedGeometry {
    /// 1 at the bounce-back solid cells, 0 elsewhere (index x + nx·y); empty without shapes.
    pub solid: Vec<f32>,
    /// Solid fraction ε per cell (empty without shapes).
    pub fraction: Vec<f32>,
    /// The distance field the moving discs touch (None when no disc moves or no shape).
    pub field: Option<DistanceField>,
}

impl FixedGeometry {
    /// Rasterises `shapes` on an nx × ny grid. `band`: the distance the field must resolve
    /// (largest moving radius + margin), None when no disc moves. `samples`: sub-cell points
    /// per direction for the sampled ε.
    pub fn build(
        shapes: &[Shape],
        nx: usize,
        ny: usize,
        periodic: [bool; 2],
        band: Option<f64>,
        samples: usize,
    ) -> FixedGeometry {
        if shapes.is_empty() {
            return FixedGeometry::default();
        }
        let mut solid = vec![0.0f32; nx * ny];
        let mut fraction = vec![0.0f32; nx * ny];
        for shape in shapes {
            let [x0, y0, x1, y1] = shape.bbox();
            let (i0, i1) = cell_range(x0, x1, nx);
            let (j0, j1) = cell_range(y0, y1, ny);
            for y in j0..j1 {
                for x in i0..i1 {
                    let k = x + nx * y;
                    let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
                    if shape.contains_centre([cx, cy]) {
                        solid[k] = 1.0;
                    }
                    let eps = shape.cell_fraction(x as f64, y as f64, samples) as f32;
                    fraction[k] = (fraction[k] + eps).min(1.0);
                }
            }
        }
        let field = band.map(|band| {
            let mut f = DistanceField::new(nx, ny, SDF_REFINE, periodic, band);
            for shape in shapes {
                rasterise_distance(&mut f, shape);
            }
            f
        });
        FixedGeometry {
            solid,
            fraction,
            field,
        }
    }

    /// Total ε (cells²): the fixed solid area on the grid.
    pub fn solid_area(&self) -> f64 {
        self.fraction.iter().map(|&e| e as f64).sum()
    }

    /// The shapes as immersed-boundary cells (`[coupling] obstacles = "immersed"`): every cell
    /// with ε > [`EPS_ROUND`] that is not deep inside becomes a static covered cell (index
    /// x + nx·y, ε), in cell order; a cell is deep when it and its 8 neighbours are all full
    /// (ε ≥ 1 − `EPS_ROUND`; a neighbour beyond a walled side counts as full) and stays a
    /// bounce-back solid, returned as the new solid mask: the fluid there is shielded either
    /// way (B = 1), and a rock interior costs no partially saturated collisions. ε within
    /// `EPS_ROUND` of 0 or 1 is snapped there (round-off of the exact clipped areas).
    pub fn immersed(&self, nx: usize, ny: usize, periodic: [bool; 2]) -> ImmersedCells {
        if self.fraction.is_empty() {
            return ImmersedCells::default();
        }
        let full = |x: i64, y: i64| -> bool {
            let wrap = |v: i64, n: usize, per: bool| -> Option<usize> {
                if (0..n as i64).contains(&v) {
                    Some(v as usize)
                } else if per {
                    Some(v.rem_euclid(n as i64) as usize)
                } else {
                    None
                }
            };
            match (wrap(x, nx, periodic[0]), wrap(y, ny, periodic[1])) {
                (Some(a), Some(b)) => self.fraction[a + nx * b] >= 1.0 - EPS_ROUND,
                _ => true,
            }
        };
        let mut solid = vec![0.0f32; nx * ny];
        let mut cells = Vec::new();
        for y in 0..ny {
            for x in 0..nx {
                let k = x + nx * y;
                let eps = self.fraction[k];
                if eps <= EPS_ROUND {
                    continue;
                }
                let (xi, yi) = (x as i64, y as i64);
                let deep = (-1..=1).all(|dy| (-1..=1).all(|dx| full(xi + dx, yi + dy)));
                if deep {
                    solid[k] = 1.0;
                } else {
                    let eps = if eps >= 1.0 - EPS_ROUND { 1.0 } else { eps };
                    cells.push((k as u32, eps));
                }
            }
        }
        ImmersedCells { solid, cells }
    }
}

/// ε this close to 0 or 1 counts as 0 or 1 for the immersed obstacle cells.
pub const EPS_ROUND: f32 = 1e-6;

/// The obstacles as the immersed boundary sees them.
#[derive(Clone, Debug, Default)]
pub struct ImmersedCells {
    /// 1 at the deep cells that stay bounce-back solids (index x + nx·y).
    pub solid: Vec<f32>,
    /// (x + nx·y, ε) of the cells the partially saturated collision covers, in cell order.
    pub cells: Vec<(u32, f32)>,
}

/// Cells [lo, hi) whose square meets [a, b], clamped to the grid.
fn cell_range(a: f64, b: f64, n: usize) -> (usize, usize) {
    let lo = a.floor().max(0.0).min(n as f64) as usize;
    let hi = (b.ceil() + 1.0).max(0.0).min(n as f64) as usize;
    (lo, hi.max(lo))
}

/// Node index range [lo, hi] covering [a − band, b + band] (may leave the grid: it wraps or
/// is dropped when merged).
fn node_range(a: f64, b: f64, band: f64, refine: usize) -> (i64, i64) {
    let r = refine as f64;
    (
        ((a - band) * r).floor() as i64,
        ((b + band) * r).ceil() as i64,
    )
}

/// Writes node (i, j) of an unwrapped index, folding periodic axes and dropping nodes off a
/// walled side.
fn merge(f: &mut DistanceField, i: i64, j: i64, d: f64) {
    let fold = |k: i64, axis: usize| -> Option<usize> {
        let n = f.nodes[axis] as i64;
        if f.periodic[axis] {
            Some(k.rem_euclid(n - 1) as usize)
        } else if (0..n).contains(&k) {
            Some(k as usize)
        } else {
            None
        }
    };
    if let (Some(a), Some(b)) = (fold(i, 0), fold(j, 1)) {
        f.merge_node(a, b, d);
        // The last node of a periodic axis is the first one again.
        let per = f.periodic;
        let last = |axis: usize, v: usize| per[axis] && v == 0;
        if last(0, a) {
            let n0 = f.nodes[0] - 1;
            f.merge_node(n0, b, d);
        }
        if last(1, b) {
            let n1 = f.nodes[1] - 1;
            f.merge_node(a, n1, d);
            if last(0, a) {
                let n0 = f.nodes[0] - 1;
                f.merge_node(n0, n1, d);
            }
        }
    }
}

fn rasterise_distance(f: &mut DistanceField, shape: &Shape) {
    match shape {
        Shape::Circle { centre, radius } => f.circles.push([centre[0], centre[1], *radius]),
        Shape::Rectangle { lo, hi } => {
            let square = Polygon {
                points: vec![
                    [lo[0], lo[1]],
                    [hi[0], lo[1]],
                    [hi[0], hi[1]],
                    [lo[0], hi[1]],
                ],
            };
            polygon_distance(f, &square);
        }
        Shape::Polygon(p) => polygon_distance(f, p),
        Shape::Image(img) => image_distance(f, img),
    }
}

/// Exact signed distance of a polygon at the nodes within the band: the distance to the
/// nearest edge (each edge visits only the nodes of its own box ± band), signed by the
/// scanline crossings of each node row.
fn polygon_distance(f: &mut DistanceField, poly: &Polygon) {
    let (band, r, h) = (f.band, f.refine, f.spacing());
    let [x0, y0, x1, y1] = poly.bbox();
    let (i0, i1) = node_range(x0, x1, band, r);
    let (j0, j1) = node_range(y0, y1, band, r);
    let w = (i1 - i0 + 1) as usize;
    let mut dist = vec![band; w * (j1 - j0 + 1) as usize];
    for (a, b) in poly.edges() {
        let (ei0, ei1) = node_range(a[0].min(b[0]), a[0].max(b[0]), band, r);
        let (ej0, ej1) = node_range(a[1].min(b[1]), a[1].max(b[1]), band, r);
        for j in ej0.max(j0)..=ej1.min(j1) {
            for i in ei0.max(i0)..=ei1.min(i1) {
                let p = [i as f64 * h, j as f64 * h];
                let k = (i - i0) as usize + w * (j - j0) as usize;
                dist[k] = dist[k].min(segment_distance(p, a, b));
            }
        }
    }
    for j in j0..=j1 {
        let y = j as f64 * h;
        let xs = poly.crossings(y);
        for i in i0..=i1 {
            let x = i as f64 * h;
            let inside = xs.iter().filter(|&&c| x < c).count() % 2 == 1;
            let d = dist[(i - i0) as usize + w * (j - j0) as usize];
            merge(f, i, j, if inside { -d } else { d });
        }
    }
}

/// Signed distance of an image mask at the nodes: the exact Euclidean distance transform of
/// the nodes' inside flags (Felzenszwalb–Huttenlocher), less half a node spacing so the
/// surface sits between the last solid and the first fluid node.
fn image_distance(f: &mut DistanceField, img: &ImageMask) {
    let (band, r, h) = (f.band, f.refine, f.spacing());
    let [x0, y0, x1, y1] = img.bbox();
    let (i0, i1) = node_range(x0, x1, band, r);
    let (j0, j1) = node_range(y0, y1, band, r);
    let (w, ht) = ((i1 - i0 + 1) as usize, (j1 - j0 + 1) as usize);
    let inside: Vec<bool> = (0..w * ht)
        .map(|k| {
            let (i, j) = ((k % w) as i64 + i0, (k / w) as i64 + j0);
            img.contains([i as f64 * h, j as f64 * h])
        })
        .collect();
    let to_solid = distance_transform(&inside, w, ht);
    let outside: Vec<bool> = inside.iter().map(|&s| !s).collect();
    let to_fluid = distance_transform(&outside, w, ht);
    for k in 0..w * ht {
        let d = if inside[k] {
            -(to_fluid[k].sqrt() - 0.5) * h
        } else {
            (to_solid[k].sqrt() - 0.5) * h
        };
        merge(f, (k % w) as i64 + i0, (k / w) as i64 + j0, d);
    }
}

/// Squared distance (in nodes) from every node to the nearest `feature` node: separable
/// exact transform, O(w·h).
pub fn distance_transform(feature: &[bool], w: usize, h: usize) -> Vec<f64> {
    const FAR: f64 = 1e20;
    let mut g: Vec<f64> = feature.iter().map(|&s| if s { 0.0 } else { FAR }).collect();
    let mut line = Vec::new();
    let mut out = Vec::new();
    for j in 0..h {
        line.clear();
        line.extend_from_slice(&g[j * w..(j + 1) * w]);
        lower_envelope(&line, &mut out);
        g[j * w..(j + 1) * w].copy_from_slice(&out);
    }
    for i in 0..w {
        line.clear();
        line.extend((0..h).map(|j| g[i + w * j]));
        lower_envelope(&line, &mut out);
        for j in 0..h {
            g[i + w * j] = out[j];
        }
    }
    g
}

/// 1-D squared distance transform of sampled function f (lower envelope of parabolas).
fn lower_envelope(f: &[f64], out: &mut Vec<f64>) {
    let n = f.len();
    out.clear();
    out.resize(n, 0.0);
    let mut v = vec![0usize; n];
    let mut z = vec![0.0f64; n + 1];
    let mut k = 0usize;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    let sq = |q: usize| (q * q) as f64;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + sq(q)) - (f[p] + sq(p))) / (2.0 * (q as f64 - p as f64));
            if s <= z[k] && k > 0 {
                k -= 1;
            } else {
                k += 1;
                v[k] = q;
                z[k] = s;
                z[k + 1] = f64::INFINITY;
                break;
            }
        }
    }
    k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        *o = (q as f64 - p as f64).powi(2) + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circles_and_rectangles_keep_the_cell_centre_rule() {
        // The solid cells obstacles always had: every cell whose centre is inside, and no
        // other, whatever the bounding-box loops visit.
        let shapes = [
            Shape::Circle {
                centre: [10.3, 7.5],
                radius: 4.5,
            },
            Shape::Rectangle {
                lo: [20.0, 0.0],
                hi: [23.5, 9.5],
            },
        ];
        let g = FixedGeometry::build(&shapes, 30, 16, [true, false], None, 4);
        for y in 0..16 {
            for x in 0..30 {
                let c = [x as f64 + 0.5, y as f64 + 0.5];
                let inside = shapes.iter().any(|s| s.contains_centre(c));
                assert_eq!(g.solid[x + 30 * y] == 1.0, inside, "cell ({x}, {y})");
            }
        }
        // Circle ε by 4 × 4 sampling: the area within the sampling error (π·9 ≈ 0.6 % here).
        let circle: f64 = (0..16 * 30)
            .filter(|k| k % 30 < 16)
            .map(|k| g.fraction[k] as f64)
            .sum();
        let exact = std::f64::consts::PI * 4.5 * 4.5;
        assert!((circle - exact).abs() < 0.01 * exact, "{circle} vs {exact}");
    }

    #[test]
    fn distance_transform_matches_brute_force() {
        let (w, h) = (13, 9);
        let feature: Vec<bool> = (0..w * h).map(|k| k % 17 == 3 || k == 50).collect();
        let d = distance_transform(&feature, w, h);
        for k in 0..w * h {
            let (x, y) = ((k % w) as f64, (k / w) as f64);
            let brute = (0..w * h)
                .filter(|&m| feature[m])
                .map(|m| ((m % w) as f64 - x).powi(2) + ((m / w) as f64 - y).powi(2))
                .fold(f64::INFINITY, f64::min);
            assert_eq!(d[k], brute, "node {k}");
        }
    }

    #[test]
    fn polygon_field_is_the_distance_to_its_edges() {
        let tri = Polygon::new(vec![[10.0, 10.0], [30.0, 10.0], [20.0, 25.0]]).unwrap();
        let g = FixedGeometry::build(
            &[Shape::Polygon(tri.clone())],
            40,
            40,
            [false, false],
            Some(6.0),
            4,
        );
        let f = g.field.unwrap();
        for p in [[20.0, 7.0], [20.0, 12.0], [33.0, 8.0], [12.5, 15.0]] {
            let exact = tri
                .edges()
                .map(|(a, b)| segment_distance(p, a, b))
                .fold(f64::INFINITY, f64::min);
            let signed = if tri.contains(p) { -exact } else { exact };
            let (d, _) = f.distance(p).unwrap();
            // Bilinear on h = ½: exact along straight edges, O(h²) at a vertex.
            assert!((d - signed).abs() < 0.05, "{p:?}: {d} vs {signed}");
        }
    }
}
