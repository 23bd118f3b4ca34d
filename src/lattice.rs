//! The lattice descriptor: D2Q9 and the Lallemand–Luo MRT moment basis, the one source of truth
//! for every constant (D, Q, c_i, w_i, the opposite directions, M and its row norms, the moment
//! equilibrium and forcing). The CPU kernels use these tables directly (loops over `const`
//! tables that the compiler unrolls and folds) and `gpu::shadergen` writes them into the WGSL
//! header, so the two backends can never disagree on a velocity, a weight or a matrix entry.

use crate::real::Lane;

/// A DdQq velocity set with its MRT moment basis: the only code that knows which lattice the
/// fluid runs on. The kernels read it through the items below (`D`, `Q`, `C`, `W`, …), which
/// are the fields of [`D2Q9`]; a second lattice is a second constant of this type.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Descriptor<const DIM: usize, const NQ: usize> {
    /// Lattice velocities c_i.
    pub velocities: [[i32; DIM]; NQ],
    /// Quadrature weights w_i.
    pub weights: [f64; NQ],
    /// Index of the velocity opposite to each c_i (bounce-back partner).
    pub opposite: [usize; NQ],
    /// The moment matrix M (rows orthogonal, so M⁻¹ = Mᵀ · diag(1 / |row|²)).
    pub moments: [[i32; NQ]; NQ],
    /// Lattice speed of sound squared.
    pub cs2: f64,
}

impl<const DIM: usize, const NQ: usize> Descriptor<DIM, NQ> {
    /// Squared norms of the rows of M: the diagonal of M Mᵀ.
    pub const fn row_norms2(&self) -> [i32; NQ] {
        let mut out = [0; NQ];
        let mut k = 0;
        while k < NQ {
            let mut i = 0;
            while i < NQ {
                out[k] += self.moments[k][i] * self.moments[k][i];
                i += 1;
            }
            k += 1;
        }
        out
    }

    /// Component `axis` of every velocity, as a row of coefficients over the populations.
    pub const fn velocity_component(&self, axis: usize) -> [i32; NQ] {
        let mut out = [0; NQ];
        let mut i = 0;
        while i < NQ {
            out[i] = self.velocities[i][axis];
            i += 1;
        }
        out
    }
}

/// D2Q9: rest, the four axis links (E, N, W, S), then the diagonals (NE, NW, SW, SE), with the
/// Lallemand–Luo MRT basis (rows: ρ, e, ε, jx, qx, jy, qy, pxx, pxy; see [`moment`]).
pub const D2Q9: Descriptor<2, 9> = Descriptor {
    velocities: [
        [0, 0],
        [1, 0],
        [0, 1],
        [-1, 0],
        [0, -1],
        [1, 1],
        [-1, 1],
        [-1, -1],
        [1, -1],
    ],
    weights: [
        4.0 / 9.0,
        1.0 / 9.0,
        1.0 / 9.0,
        1.0 / 9.0,
        1.0 / 9.0,
        1.0 / 36.0,
        1.0 / 36.0,
        1.0 / 36.0,
        1.0 / 36.0,
    ],
    opposite: [0, 3, 4, 1, 2, 7, 8, 5, 6],
    moments: [
        [1, 1, 1, 1, 1, 1, 1, 1, 1],
        [-4, -1, -1, -1, -1, 2, 2, 2, 2],
        [4, -2, -2, -2, -2, 1, 1, 1, 1],
        [0, 1, 0, -1, 0, 1, -1, -1, 1],
        [0, -2, 0, 2, 0, 1, -1, -1, 1],
        [0, 0, 1, 0, -1, 1, 1, -1, -1],
        [0, 0, -2, 0, 2, 1, 1, -1, -1],
        [0, 1, -1, 1, -1, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 1, -1, 1, -1],
    ],
    cs2: 1.0 / 3.0,
};

/// Spatial dimension of the fluid's lattice.
pub const D: usize = 2;
/// Number of discrete velocities.
pub const Q: usize = 9;
/// Lattice velocities c_i.
pub const C: [[i32; D]; Q] = D2Q9.velocities;
/// Quadrature weights w_i.
pub const W: [f64; Q] = D2Q9.weights;
/// Index of the velocity opposite to each c_i (bounce-back partner).
pub const OPPOSITE: [usize; Q] = D2Q9.opposite;
/// Lattice speed of sound squared.
pub const CS2: f64 = D2Q9.cs2;
/// The moment matrix M of the lattice (Lallemand–Luo for D2Q9).
pub const M: [[i32; Q]; Q] = D2Q9.moments;
/// Squared norms of the rows of M: the diagonal of M Mᵀ.
pub const M_ROW_NORM2: [i32; Q] = D2Q9.row_norms2();
/// c_i along each axis, as coefficient rows over the populations (the momentum sums).
pub const C_AXES: [[i32; Q]; D] = [D2Q9.velocity_component(0), D2Q9.velocity_component(1)];

/// Row indices of the moment vector m = M f.
pub mod moment {
    pub const RHO: usize = 0;
    pub const E: usize = 1;
    pub const EPS: usize = 2;
    pub const JX: usize = 3;
    pub const QX: usize = 4;
    pub const JY: usize = 5;
    pub const QY: usize = 6;
    pub const PXX: usize = 7;
    pub const PXY: usize = 8;
}

/// Entry (i, k) of M⁻¹ as a float.
pub fn m_inverse(i: usize, k: usize) -> f64 {
    M[k][i] as f64 / M_ROW_NORM2[k] as f64
}

/// The shifted moment equilibrium m^eq − M w ρ0 of the Lallemand–Luo basis (order of
/// [`moment`]) from δρ = ρ − ρ0, ρ and j = ρu.
#[inline(always)]
pub fn equilibrium_moments<V: Lane>(drho: V, rho: V, j: [V; D]) -> [V; Q] {
    let [jx, jy] = j;
    let three = V::lit(3.0);
    let j2_over_rho = (jx * jx + jy * jy) / rho;
    [
        drho,
        -V::lit(2.0) * drho + three * j2_over_rho,
        drho - three * j2_over_rho,
        jx,
        -jx,
        jy,
        -jy,
        (jx * jx - jy * jy) / rho,
        jx * jy / rho,
    ]
}

/// The Guo forcing term projected on the moments: M · F̄ with
/// F̄_i = w_i [ (c_i − u)/c_s² + (c_i·u) c_i / c_s⁴ ] · F (Guo, Zheng & Shi 2002).
/// Returned in the order of `moment`.
#[inline(always)]
pub fn forcing_moments<V: Lane>(u: [V; D], force: [V; D]) -> [V; Q] {
    let ([ux, uy], [fx, fy]) = (u, force);
    let uf = ux * fx + uy * fy;
    let (six, two) = (V::lit(6.0), V::lit(2.0));
    [
        V::lit(0.0),
        six * uf,
        -six * uf,
        fx,
        -fx,
        fy,
        -fy,
        two * (ux * fx - uy * fy),
        ux * fy + uy * fx,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn m_times_m_inverse_is_identity() {
        for r in 0..Q {
            for c in 0..Q {
                let s: f64 = (0..Q).map(|i| M[r][i] as f64 * m_inverse(i, c)).sum();
                let expect = if r == c { 1.0 } else { 0.0 };
                assert!((s - expect).abs() < 1e-14, "({r},{c}) = {s}");
            }
        }
    }

    #[test]
    fn weights_and_isotropy() {
        let sw: f64 = W.iter().sum();
        assert!((sw - 1.0).abs() < 1e-15);
        for a in 0..D {
            for b in 0..D {
                let s: f64 = (0..Q).map(|i| W[i] * (C[i][a] * C[i][b]) as f64).sum();
                let expect = if a == b { CS2 } else { 0.0 };
                assert!((s - expect).abs() < 1e-15);
            }
        }
        for i in 0..Q {
            let o = OPPOSITE[i];
            assert_eq!([C[i][0], C[i][1]], [-C[o][0], -C[o][1]]);
        }
    }

    #[test]
    fn momentum_rows_match_velocities() {
        for i in 0..Q {
            assert_eq!(M[moment::JX][i], C[i][0]);
            assert_eq!(M[moment::JY][i], C[i][1]);
            assert_eq!(M[moment::PXX][i], C[i][0] * C[i][0] - C[i][1] * C[i][1]);
            assert_eq!(M[moment::PXY][i], C[i][0] * C[i][1]);
        }
    }

    /// The moment-space forcing must equal M applied to Guo's velocity-space term.
    #[test]
    fn forcing_moments_match_guo_term() {
        let (ux, uy, fx, fy) = (0.03, -0.02, 1e-3, 2e-3);
        let fbar: Vec<f64> = (0..Q)
            .map(|i| {
                let (cx, cy) = (C[i][0] as f64, C[i][1] as f64);
                let cu = cx * ux + cy * uy;
                W[i] * (((cx - ux) / CS2 + cu * cx / (CS2 * CS2)) * fx
                    + ((cy - uy) / CS2 + cu * cy / (CS2 * CS2)) * fy)
            })
            .collect();
        let fm = forcing_moments([ux, uy], [fx, fy]);
        for k in 0..Q {
            let s: f64 = (0..Q).map(|i| M[k][i] as f64 * fbar[i]).sum();
            assert!((s - fm[k]).abs() < 1e-15, "moment {k}: {s} vs {}", fm[k]);
        }
    }
}
