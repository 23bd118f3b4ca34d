//! D2Q9 lattice and the Lallemand–Luo MRT moment basis: the one source of truth for every
//! constant. The CPU kernels use these tables directly (loops over `const` tables that the
//! compiler unrolls and folds) and `gpu::shadergen` writes them into the WGSL header, so the two
//! backends can never disagree on a velocity, a weight or a matrix entry.

/// Number of discrete velocities.
pub const Q: usize = 9;

/// Lattice velocities c_i: rest, the four axis links (E, N, W, S), then the diagonals
/// (NE, NW, SW, SE).
pub const C: [[i32; 2]; Q] = [
    [0, 0],
    [1, 0],
    [0, 1],
    [-1, 0],
    [0, -1],
    [1, 1],
    [-1, 1],
    [-1, -1],
    [1, -1],
];

/// Quadrature weights w_i.
pub const W: [f64; Q] = [
    4.0 / 9.0,
    1.0 / 9.0,
    1.0 / 9.0,
    1.0 / 9.0,
    1.0 / 9.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
];

/// Index of the velocity opposite to each c_i (bounce-back partner).
pub const OPPOSITE: [usize; Q] = [0, 3, 4, 1, 2, 7, 8, 5, 6];

/// Lattice speed of sound squared.
pub const CS2: f64 = 1.0 / 3.0;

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

/// Lallemand–Luo transformation matrix M (rows: ρ, e, ε, jx, qx, jy, qy, pxx, pxy).
/// Its rows are orthogonal, so M⁻¹ = Mᵀ · diag(1 / |row|²).
pub const M: [[i32; Q]; Q] = [
    [1, 1, 1, 1, 1, 1, 1, 1, 1],
    [-4, -1, -1, -1, -1, 2, 2, 2, 2],
    [4, -2, -2, -2, -2, 1, 1, 1, 1],
    [0, 1, 0, -1, 0, 1, -1, -1, 1],
    [0, -2, 0, 2, 0, 1, -1, -1, 1],
    [0, 0, 1, 0, -1, 1, 1, -1, -1],
    [0, 0, -2, 0, 2, 1, 1, -1, -1],
    [0, 1, -1, 1, -1, 0, 0, 0, 0],
    [0, 0, 0, 0, 0, 1, -1, 1, -1],
];

/// Squared norms of the rows of M: the diagonal of M Mᵀ.
pub const M_ROW_NORM2: [i32; Q] = row_norms();

const fn row_norms() -> [i32; Q] {
    let mut out = [0; Q];
    let mut k = 0;
    while k < Q {
        let mut i = 0;
        while i < Q {
            out[k] += M[k][i] * M[k][i];
            i += 1;
        }
        k += 1;
    }
    out
}

/// Entry (i, k) of M⁻¹ as a float.
pub fn m_inverse(i: usize, k: usize) -> f64 {
    M[k][i] as f64 / M_ROW_NORM2[k] as f64
}

/// The Guo forcing term projected on the moments: M · F̄ with
/// F̄_i = w_i [ (c_i − u)/c_s² + (c_i·u) c_i / c_s⁴ ] · F (Guo, Zheng & Shi 2002).
/// Returned in the order of `moment`.
pub fn forcing_moments(ux: f64, uy: f64, fx: f64, fy: f64) -> [f64; Q] {
    let uf = ux * fx + uy * fy;
    [
        0.0,
        6.0 * uf,
        -6.0 * uf,
        fx,
        -fx,
        fy,
        -fy,
        2.0 * (ux * fx - uy * fy),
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
        for a in 0..2 {
            for b in 0..2 {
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
        let fm = forcing_moments(ux, uy, fx, fy);
        for k in 0..Q {
            let s: f64 = (0..Q).map(|i| M[k][i] as f64 * fbar[i]).sum();
            assert!((s - fm[k]).abs() < 1e-15, "moment {k}: {s} vs {}", fm[k]);
        }
    }
}
