//! Fixed geometry as the DEM sees it: a signed distance field d(x) sampled on nodes of spacing
//! h = 1/refine cells (nodes at (i·h, j·h), so for an even `refine` the cell centres are
//! nodes), negative inside a solid, and exact circles beside it. A moving disc of radius R
//! touches the geometry where d(X) < R; the overlap is δ = R − d(X) and the contact normal
//! n = −∇d/|∇d| points from the disc into the solid, so the contact takes the same
//! spring–dashpot and Coulomb friction as a disc–rock contact (Eq 6, `contact::resolve`).
//!
//! d and ∇d come from the bilinear interpolant of the nodes. Near a straight edge the field is
//! exactly linear, so the interpolant reproduces it to f32 round-off; near a convex corner
//! the error of d is O(h²/ρ) for a surface of radius of curvature ρ. Circles are kept
//! analytic (|X − C| − R_c), as the disc–disc contact is. The field is built once, at scene
//! set-up, only within a band of width `band` around the surfaces (values beyond are clamped
//! to ±band), which is all a contact needs: band > the largest moving radius.

/// A signed distance field of the fixed geometry, lattice units.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DistanceField {
    /// Nodes per cell along each axis (h = 1/refine).
    pub refine: usize,
    /// Nodes along x and y: nx·refine + 1 and ny·refine + 1.
    pub nodes: [usize; 2],
    /// Domain size (cells).
    pub size: [f64; 2],
    /// Periodic axes (node nx·refine is then node 0).
    pub periodic: [bool; 2],
    /// d at node (i, j), index i + nodes[0]·j (cells); clamped to [−band, band].
    pub values: Vec<f32>,
    /// Distances at or beyond this are not resolved (cells).
    pub band: f64,
    /// Exact circles (x, y, radius), cells: contacts with them are analytic.
    pub circles: Vec<[f64; 3]>,
}

impl DistanceField {
    /// An empty field (+band everywhere) over an nx × ny grid.
    pub fn new(nx: usize, ny: usize, refine: usize, periodic: [bool; 2], band: f64) -> Self {
        let nodes = [nx * refine + 1, ny * refine + 1];
        Self {
            refine,
            nodes,
            size: [nx as f64, ny as f64],
            periodic,
            values: vec![band as f32; nodes[0] * nodes[1]],
            band,
            circles: Vec::new(),
        }
    }

    /// Whether any non-circle geometry was rasterised into the nodes.
    pub fn has_nodes(&self) -> bool {
        self.values.iter().any(|&v| (v as f64) < self.band)
    }

    /// Node spacing h (cells).
    pub fn spacing(&self) -> f64 {
        1.0 / self.refine as f64
    }

    /// Node position (cells).
    pub fn node_pos(&self, i: usize, j: usize) -> [f64; 2] {
        let h = self.spacing();
        [i as f64 * h, j as f64 * h]
    }

    /// Node index of grid coordinates (i, j), wrapped on periodic axes, clamped on walled ones.
    fn node(&self, i: i64, j: i64) -> usize {
        let fold = |k: i64, axis: usize| -> usize {
            let n = self.nodes[axis] as i64;
            if self.periodic[axis] {
                k.rem_euclid(n - 1) as usize
            } else {
                k.clamp(0, n - 1) as usize
            }
        };
        fold(i, 0) + self.nodes[0] * fold(j, 1)
    }

    /// Bilinear d and ∇d of the nodes at `p` (cells).
    pub fn sample_nodes(&self, p: [f64; 2]) -> (f64, [f64; 2]) {
        let r = self.refine as f64;
        let (gx, gy) = (p[0] * r, p[1] * r);
        let (fx, fy) = (gx.floor(), gy.floor());
        let (tx, ty) = (gx - fx, gy - fy);
        let (i, j) = (fx as i64, fy as i64);
        let v = |a: i64, b: i64| self.values[self.node(i + a, j + b)] as f64;
        let (v00, v10, v01, v11) = (v(0, 0), v(1, 0), v(0, 1), v(1, 1));
        let d = v00 * (1.0 - tx) * (1.0 - ty)
            + v10 * tx * (1.0 - ty)
            + v01 * (1.0 - tx) * ty
            + v11 * tx * ty;
        // ∂/∂x of the interpolant, in cells⁻¹ (the node coordinates are scaled by refine).
        let ddx = ((v10 - v00) * (1.0 - ty) + (v11 - v01) * ty) * r;
        let ddy = ((v01 - v00) * (1.0 - tx) + (v11 - v10) * tx) * r;
        (d, [ddx, ddy])
    }

    /// Signed distance from `p` to the nearest fixed surface and the unit outward normal of
    /// that surface (∇d normalised), or None when nothing lies within `band`.
    pub fn distance(&self, p: [f64; 2]) -> Option<(f64, [f64; 2])> {
        let mut best: Option<(f64, [f64; 2])> = None;
        if !self.values.is_empty() {
            let (d, g) = self.sample_nodes(p);
            let len = g[0].hypot(g[1]);
            if d < self.band && len > 1e-12 {
                best = Some((d, [g[0] / len, g[1] / len]));
            }
        }
        for c in &self.circles {
            let mut s = [p[0] - c[0], p[1] - c[1]];
            for (a, v) in s.iter_mut().enumerate() {
                if self.periodic[a] {
                    let l = self.size[a];
                    *v -= l * (*v / l).round();
                }
            }
            let dist = s[0].hypot(s[1]);
            let d = dist - c[2];
            if best.is_none_or(|(b, _)| d < b) {
                let n = if dist > 0.0 {
                    [s[0] / dist, s[1] / dist]
                } else {
                    [1.0, 0.0]
                };
                best = Some((d, n));
            }
        }
        best
    }

    /// Lowers node values to `d` where it is smaller (union of solids).
    pub fn merge_node(&mut self, i: usize, j: usize, d: f64) {
        let k = i + self.nodes[0] * j;
        let d = d.clamp(-self.band, self.band) as f32;
        if d < self.values[k] {
            self.values[k] = d;
        }
    }

    /// Bytes held by the field.
    pub fn bytes(&self) -> usize {
        self.values.len() * 4 + self.circles.len() * 24
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_edge_is_reproduced_exactly() {
        // A floor y < 10: d = y − 10 at every node within the band.
        let mut f = DistanceField::new(20, 20, 2, [true, false], 6.0);
        for j in 0..f.nodes[1] {
            for i in 0..f.nodes[0] {
                let p = f.node_pos(i, j);
                f.merge_node(i, j, p[1] - 10.0);
            }
        }
        for p in [[3.3, 12.7], [19.9, 14.1], [0.1, 10.0]] {
            let (d, n) = f.distance(p).unwrap();
            assert!((d - (p[1] - 10.0)).abs() < 1e-5, "{p:?}: {d}");
            assert!((n[1] - 1.0).abs() < 1e-9 && n[0].abs() < 1e-9, "{n:?}");
        }
        assert!(f.distance([5.0, 17.0]).is_none(), "beyond the band");
    }

    #[test]
    fn circles_are_analytic_and_periodic() {
        let mut f = DistanceField::new(20, 20, 2, [true, true], 6.0);
        f.values.clear();
        f.circles.push([1.0, 10.0, 3.0]);
        // Across the periodic x side: the image at x = 21.
        let (d, n) = f.distance([17.0, 10.0]).unwrap();
        assert!(
            (d - 1.0).abs() < 1e-12 && (n[0] - -1.0).abs() < 1e-12,
            "{d} {n:?}"
        );
    }
}
