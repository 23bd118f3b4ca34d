//! Confidence intervals of a sweep's ensembles over seeds (`replicas`):
//! - means over replicas: Student-t, half-width t_{0.975, N−1}·s/√N (s the sample standard
//!   deviation);
//! - probabilities (of a jam): the Wilson score interval at 95 % (Wilson, JASA 22, 209
//!   (1927); Newcombe, Stat. Med. 17, 857 (1998), method 3), which stays inside [0, 1] and is
//!   not empty at 0 or N successes.
//!
//! The t quantile is computed here rather than taken from a statistics crate: the one in the
//! registry (statrs) pulls in nalgebra, a large build for one function. The t distribution
//! function is the regularised incomplete beta function, I_x(ν/2, ½) with x = ν/(ν + t²)
//! (Abramowitz & Stegun 26.7.1 and 26.5.27), evaluated by its continued fraction (Lentz's
//! method, Numerical Recipes §6.4) with ln Γ from the Lanczos series (g = 7, 9 terms); the
//! quantile is found by bisection on it to 1e-12. Checked against the printed tables in the
//! tests below.

/// z_{0.975} of the standard normal distribution.
pub const Z_975: f64 = 1.959_963_984_540_054;

/// ln Γ(x) for x > 0 (Lanczos, g = 7, n = 9; relative error ~1e-15).
fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x)Γ(1 − x) = π / sin(πx).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (k, c) in C.iter().enumerate().skip(1) {
        a += c / (x + k as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The continued fraction of the incomplete beta function (Numerical Recipes `betacf`), by the
/// modified Lentz method: each coefficient aa updates d ← 1/(1 + aa·d), c ← 1 + aa/c (both kept
/// off zero) and multiplies the value by c·d.
fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let off_zero = |v: f64| if v.abs() < TINY { TINY } else { v };
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 / off_zero(1.0 - qab * x / qap);
    let mut h = d;
    let mut lentz = |aa: f64| {
        d = 1.0 / off_zero(1.0 + aa * d);
        c = off_zero(1.0 + aa / c);
        d * c
    };
    for m in 1..=300 {
        let m = m as f64;
        let m2 = 2.0 * m;
        h *= lentz(m * (b - m) * x / ((qam + m2) * (a + m2)));
        let del = lentz(-(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)));
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// The regularised incomplete beta function I_x(a, b), 0 ≤ x ≤ 1.
fn inc_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front =
        (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_cf(a, b, x) / a
    } else {
        1.0 - front * beta_cf(b, a, 1.0 - x) / b
    }
}

/// P(T ≤ t) for Student's t with ν degrees of freedom.
pub fn student_t_cdf(t: f64, nu: f64) -> f64 {
    let tail = 0.5 * inc_beta(0.5 * nu, 0.5, nu / (nu + t * t));
    if t >= 0.0 {
        1.0 - tail
    } else {
        tail
    }
}

/// The quantile t_{p, ν} (0.5 ≤ p < 1): bisection on [`student_t_cdf`] to 1e-12.
pub fn student_t_quantile(p: f64, nu: f64) -> f64 {
    assert!((0.5..1.0).contains(&p) && nu > 0.0, "p = {p}, ν = {nu}");
    let (mut lo, mut hi) = (0.0, 1.0);
    while student_t_cdf(hi, nu) < p {
        hi *= 2.0;
    }
    while hi - lo > 1e-12 * hi.max(1.0) {
        let mid = 0.5 * (lo + hi);
        if student_t_cdf(mid, nu) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Mean and Student-t 95 % half-width of `v`; the half-width is `None` with fewer than two
/// values (no spread to estimate).
pub fn mean_ci95(v: &[f64]) -> Option<(f64, Option<f64>)> {
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return Some((mean, None));
    }
    let s = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    Some((
        mean,
        Some(student_t_quantile(0.975, n - 1.0) * s / n.sqrt()),
    ))
}

/// The Wilson score 95 % interval of `k` successes in `n` trials: (k/n, low, high); `None`
/// for n = 0.
pub fn wilson95(k: usize, n: usize) -> Option<(f64, f64, f64)> {
    if n == 0 {
        return None;
    }
    let (k, n) = (k as f64, n as f64);
    let z2 = Z_975 * Z_975;
    let p = k / n;
    let centre = (k + 0.5 * z2) / (n + z2);
    let half = Z_975 / (n + z2) * (k * (n - k) / n + 0.25 * z2).sqrt();
    // Exactly 0 (1) at no (all) successes, where the bounds cancel analytically.
    let lo = if k == 0.0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let hi = if k == n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    Some((p, lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// t_{0.975, ν}: the two-sided 5 % points of Student's t as printed in Abramowitz &
    /// Stegun Table 26.10 and every textbook table (to the 6 digits printed; bound 5e-6).
    #[test]
    fn t_quantiles_match_the_table() {
        for (nu, t) in [
            (1.0, 12.7062),
            (2.0, 4.30265),
            (3.0, 3.18245),
            (4.0, 2.77645),
            (5.0, 2.57058),
            (9.0, 2.26216),
            (10.0, 2.22814),
            (20.0, 2.08596),
            (30.0, 2.04227),
            (120.0, 1.97993),
        ] {
            let q = student_t_quantile(0.975, nu);
            assert!((q - t).abs() < 5e-6 * t.max(1.0), "ν = {nu}: {q} vs {t}");
        }
        // ν → ∞: the normal quantile (1e6 degrees of freedom: within 1e-5).
        assert!((student_t_quantile(0.975, 1e6) - Z_975).abs() < 1e-5);
        // t_{0.95, 4} = 2.13185 (one-sided 5 %).
        assert!((student_t_quantile(0.95, 4.0) - 2.13185).abs() < 5e-6);
    }

    /// ν = 1 is the Cauchy distribution, F(t) = ½ + atan(t)/π; ν = 2 has
    /// F(t) = ½ + t/(2√(2 + t²)). Closed forms, so round-off only (bound 1e-12).
    #[test]
    fn t_cdf_matches_closed_forms() {
        for t in [-5.0, -1.0, -0.2, 0.0, 0.3, 1.0, 2.5, 40.0] {
            let cauchy = 0.5 + f64::atan(t) / std::f64::consts::PI;
            assert!((student_t_cdf(t, 1.0) - cauchy).abs() < 1e-12, "t = {t}");
            let two = 0.5 + t / (2.0 * (2.0 + t * t).sqrt());
            assert!((student_t_cdf(t, 2.0) - two).abs() < 1e-12, "t = {t}");
        }
    }

    /// Newcombe (1998), Table I, method 3 (Wilson score, no continuity correction), to the 4
    /// digits printed (bound 5e-5); and 5/10, whose interval is symmetric about ½.
    #[test]
    fn wilson_intervals_match_newcombe() {
        for (k, n, lo, hi) in [
            (81, 263, 0.2553, 0.3662),
            (15, 148, 0.0624, 0.1605),
            (0, 20, 0.0, 0.1611),
            (1, 29, 0.0061, 0.1718),
            (5, 10, 0.2366, 0.7634),
        ] {
            let (p, a, b) = wilson95(k, n).unwrap();
            assert_eq!(p, k as f64 / n as f64);
            assert!(
                (a - lo).abs() < 5e-5 && (b - hi).abs() < 5e-5,
                "{k}/{n}: ({a:.4}, {b:.4}) vs ({lo}, {hi})"
            );
        }
        // All successes: the mirror of none.
        let (_, a, b) = wilson95(20, 20).unwrap();
        assert!((a - (1.0 - 0.1611)).abs() < 5e-5 && b == 1.0);
        assert!(wilson95(0, 0).is_none());
    }

    /// The t interval of a textbook sample: 5.1, 4.9, 5.6, 5.8, 6.0 has mean 5.48,
    /// s = 0.4658, half-width t_{0.975,4}·s/√5 = 2.776445 × 0.208327 = 0.5784 (bound 5e-5).
    #[test]
    fn t_interval_of_a_sample() {
        let (m, h) = mean_ci95(&[5.1, 4.9, 5.6, 5.8, 6.0]).unwrap();
        assert!((m - 5.48).abs() < 1e-12);
        assert!((h.unwrap() - 0.5784).abs() < 5e-5, "{h:?}");
        assert_eq!(mean_ci95(&[2.0]), Some((2.0, None)));
        assert_eq!(mean_ci95(&[]), None);
    }
}
