//! The domain's sides: along each axis either walls or a period, and the two operations every
//! layer needs of it — the minimum-image separation of two points and the wrap of a point into
//! the box. The fluid's covered cells (torque arms), the DEM's contacts, the flux meters'
//! crossings, the scene generators and the case validation all use these, so a periodic
//! distance is written once (its WGSL twin is the wrap in shaders/cover.wgsl).

/// Boundary treatment along one axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BoundaryKind {
    /// Populations leaving one side enter the other.
    Periodic,
    /// Half-way bounce-back: a no-slip wall half a cell beyond the last fluid cell.
    Wall,
}

/// One axis of the box [0, length): walled, or periodic with period `length`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Axis {
    pub length: f64,
    pub periodic: bool,
}

impl Axis {
    pub fn new(length: f64, kind: BoundaryKind) -> Self {
        Self {
            length,
            periodic: kind == BoundaryKind::Periodic,
        }
    }

    /// A periodic axis of period `length`.
    pub fn periodic(length: f64) -> Self {
        Self {
            length,
            periodic: true,
        }
    }

    /// The difference `d` of two coordinates brought to its nearest image on a periodic axis,
    /// d − L·round(d/L) ∈ [−L/2, L/2] (unchanged on a walled axis).
    #[inline]
    pub fn min_image(&self, d: f64) -> f64 {
        if self.periodic {
            d - self.length * (d / self.length).round()
        } else {
            d
        }
    }

    /// `to − from` along this axis, nearest image on a periodic one.
    #[inline]
    pub fn separation(&self, from: f64, to: f64) -> f64 {
        self.min_image(to - from)
    }

    /// `x` brought into [0, L) on a periodic axis (unchanged on a walled one).
    #[inline]
    pub fn wrap(&self, x: f64) -> f64 {
        if !self.periodic || (0.0..self.length).contains(&x) {
            // Inside the period rem_euclid would return x itself (the remainder is exact).
            return x;
        }
        let w = x.rem_euclid(self.length);
        // rem_euclid of a tiny negative number can round up to L itself.
        if w >= self.length {
            0.0
        } else {
            w
        }
    }
}

/// Both axes of a 2-D box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Periodicity {
    pub axes: [Axis; 2],
}

impl Periodicity {
    pub fn new(x: Axis, y: Axis) -> Self {
        Self { axes: [x, y] }
    }

    /// `to − from`, using the nearest periodic image on periodic axes.
    #[inline]
    pub fn separation(&self, from: [f64; 2], to: [f64; 2]) -> [f64; 2] {
        [
            self.axes[0].separation(from[0], to[0]),
            self.axes[1].separation(from[1], to[1]),
        ]
    }

    /// `p` brought into the box on periodic axes.
    #[inline]
    pub fn wrap(&self, p: [f64; 2]) -> [f64; 2] {
        [self.axes[0].wrap(p[0]), self.axes[1].wrap(p[1])]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_image_and_wrap() {
        let p = Axis::periodic(100.0);
        assert_eq!(p.min_image(90.0), -10.0);
        assert_eq!(p.min_image(-90.0), 10.0);
        assert_eq!(p.min_image(10.0), 10.0);
        assert_eq!(p.separation(95.0, 3.0), 8.0);
        assert_eq!(p.wrap(-0.5), 99.5);
        assert_eq!(p.wrap(100.0), 0.0);
        // A tiny negative coordinate must not wrap onto L itself.
        assert!(p.wrap(-1e-18) < 100.0);
        let w = Axis::new(100.0, BoundaryKind::Wall);
        assert_eq!(w.min_image(90.0), 90.0);
        assert_eq!(w.wrap(-0.5), -0.5);
        let box2 = Periodicity::new(w, p);
        assert_eq!(box2.separation([1.0, 99.0], [2.0, 1.0]), [1.0, 2.0]);
        assert_eq!(box2.wrap([5.0, 101.0]), [5.0, 1.0]);
    }
}
