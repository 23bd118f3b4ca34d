//! The paper's §4.1 findings, checked on a sweep's results (`findings.md` beside results.csv).
//! Each finding is computed from the data with a stated rule and reported as holding or not,
//! with its numbers; nothing here is fitted to the expected answer.
//!
//! Ranges: "jamming" = Ar < 2, "free flow" = Ar > 3.5 (the paper's stages, Fig 13). Slopes are
//! least-squares slopes dPF/dAr within a range, per (φ_s, Gn) series, then averaged.

use super::results::{ResultRow, ResultsTable};
use std::collections::BTreeMap;

/// One finding: what the paper says, whether the data show it, and the numbers.
#[derive(Clone, Debug, PartialEq)]
pub struct Finding {
    pub claim: &'static str,
    pub holds: bool,
    pub detail: String,
}

struct Point {
    ar: f64,
    phi: f64,
    gn: f64,
    pf: f64,
    pf_s: f64,
    pf_f: f64,
    phi_p: f64,
    jammed: bool,
}

fn points(table: &ResultsTable) -> Vec<Point> {
    table
        .rows
        .iter()
        .filter(|r| r.ok())
        .filter_map(|r: &ResultRow| {
            let p = r.passing.as_ref()?;
            Some(Point {
                ar: r.axis_f64("ar")?,
                phi: r.axis_f64("phi_s")?,
                gn: r.axis_f64("gn")?,
                pf: p.pf,
                pf_s: p.pf_s,
                pf_f: p.pf_f,
                phi_p: p.phi_s_passed,
                jammed: p.jammed,
            })
        })
        .collect()
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Least-squares slope of y over x (NaN with fewer than two distinct x).
pub fn slope(xy: &[(f64, f64)]) -> f64 {
    let n = xy.len() as f64;
    let mx = xy.iter().map(|p| p.0).sum::<f64>() / n;
    let my = xy.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = xy.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = xy.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        f64::NAN
    }
}

fn key(x: f64) -> i64 {
    (x * 1e6).round() as i64
}

/// The findings of the paper's §4.1 on `table` (needs the axes ar, phi_s and gn).
pub fn findings(table: &ResultsTable) -> Vec<Finding> {
    let pts = points(table);
    if pts.is_empty() {
        return Vec::new();
    }
    let low = |p: &&Point| p.ar < 2.0;
    let high = |p: &&Point| p.ar > 3.5;
    let mut series: BTreeMap<(i64, i64), Vec<&Point>> = BTreeMap::new();
    for p in &pts {
        series.entry((key(p.phi), key(p.gn))).or_default().push(p);
    }
    let mut out = Vec::new();

    // 1. PF → 1 as Ar → 10.
    let ar_max = pts.iter().map(|p| p.ar).fold(f64::MIN, f64::max);
    let ar_next = pts
        .iter()
        .map(|p| p.ar)
        .filter(|&a| a < ar_max)
        .fold(f64::MIN, f64::max);
    let pf_max = mean(pts.iter().filter(|p| p.ar == ar_max).map(|p| p.pf));
    let pf_next = mean(pts.iter().filter(|p| p.ar == ar_next).map(|p| p.pf));
    out.push(Finding {
        claim: "PF → 1 as Ar → 10",
        holds: (pf_max - 1.0).abs() < 0.1 && pf_next > 0.5,
        detail: format!(
            "mean PF = {pf_max:.3} at Ar = {ar_max} (at Ar = width/d the rocks vanish, so this run is the reference scene), {pf_next:.3} at Ar = {ar_next}"
        ),
    });

    // 2. PF falls as Ar falls, markedly faster below Ar ≈ 2.
    let slopes = |f: &dyn Fn(&&Point) -> bool| -> Vec<f64> {
        series
            .values()
            .map(|s| {
                let xy: Vec<(f64, f64)> = s.iter().filter(|p| f(p)).map(|p| (p.ar, p.pf)).collect();
                slope(&xy)
            })
            .filter(|v| v.is_finite())
            .collect()
    };
    let s_low = mean(slopes(&low).into_iter());
    let s_high = mean(slopes(&high).into_iter());
    let overall = mean(
        series
            .values()
            .map(|s| slope(&s.iter().map(|p| (p.ar, p.pf)).collect::<Vec<_>>()))
            .filter(|v| v.is_finite()),
    );
    out.push(Finding {
        claim: "PF decreases as Ar falls, with a markedly steeper drop below Ar ≈ 2",
        holds: overall > 0.0 && s_low > 0.0 && s_low > 2.0 * s_high.max(0.0),
        detail: format!(
            "mean dPF/dAr: {s_low:.3} over Ar < 2, {s_high:.3} over Ar > 3.5 (ratio {:.1}); over all Ar {overall:.3} (rule: both positive overall and below 2, and the Ar < 2 slope > 2× the Ar > 3.5 slope)",
            s_low / s_high
        ),
    });

    // 3. φ_s^p ≈ φ_s for Ar > 3.5 and clearly lower for Ar < 2.
    let ratio =
        |f: &dyn Fn(&&Point) -> bool| mean(pts.iter().filter(|p| f(p)).map(|p| p.phi_p / p.phi));
    let (r_high, r_low) = (ratio(&high), ratio(&low));
    out.push(Finding {
        claim: "φ_s^p stays close to φ_s for Ar > 3.5 and is clearly lower for Ar < 2",
        holds: (r_high - 1.0).abs() < 0.2 && r_low < r_high - 0.2,
        detail: format!(
            "mean φ_s^p/φ_s = {r_high:.3} over Ar > 3.5, {r_low:.3} over Ar < 2 (rule: within 0.2 of 1, and at least 0.2 lower)"
        ),
    });

    // 4. PF_s falls faster than PF_f below Ar = 2.
    let frac = |f: &dyn Fn(&Point) -> f64| {
        mean(pts.iter().filter(low).map(f)) / mean(pts.iter().filter(high).map(f))
    };
    let (keep_s, keep_f) = (frac(&|p| p.pf_s), frac(&|p| p.pf_f));
    out.push(Finding {
        claim: "PF_s falls faster than PF_f below Ar = 2",
        holds: keep_s < keep_f,
        detail: format!(
            "mean over Ar < 2 / mean over Ar > 3.5: PF_s keeps {keep_s:.3}, PF_f keeps {keep_f:.3}"
        ),
    });

    // 5. PF lower at the largest φ_s than at the smallest in the jamming range.
    let phis: Vec<f64> = {
        let mut v: Vec<f64> = pts.iter().map(|p| p.phi).collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    };
    let pf_at = |phi: f64| {
        mean(
            pts.iter()
                .filter(low)
                .filter(|p| p.phi == phi)
                .map(|p| p.pf),
        )
    };
    let per_phi: Vec<String> = phis
        .iter()
        .map(|&f| format!("φ_s = {f}: {:.3}", pf_at(f)))
        .collect();
    let (lo, hi) = (phis[0], phis[phis.len() - 1]);
    out.push(Finding {
        claim: "PF is lower at φ_s = 0.46 than at 0.25 in the jamming range (Ar < 2)",
        holds: phis.len() > 1 && pf_at(hi) < pf_at(lo),
        detail: format!("mean PF over Ar < 2: {}", per_phi.join(", ")),
    });

    // 5b. Jams (no particle crossing over the last windows) appear below Ar ≈ 2 (the paper's
    // critical Ar, §5).
    let jam_share = |f: &dyn Fn(&&Point) -> bool| {
        let sel: Vec<&Point> = pts.iter().filter(|p| f(p)).collect();
        (sel.iter().filter(|p| p.jammed).count(), sel.len())
    };
    let (j_low, n_low) = jam_share(&low);
    let (j_mid, n_mid) = jam_share(&|p: &&Point| p.ar >= 2.0 && p.ar <= 3.5);
    let (j_high, n_high) = jam_share(&high);
    out.push(Finding {
        claim: "jamming sets in below a critical Ar ≈ 2",
        holds: j_low > 0 && j_high == 0 && (j_mid as f64) / (n_mid.max(1) as f64) < (j_low as f64) / (n_low.max(1) as f64),
        detail: format!(
            "cases flagged jammed (no particle crossed S over the last jam_windows windows): {j_low}/{n_low} at Ar < 2, {j_mid}/{n_mid} at 2 ≤ Ar ≤ 3.5, {j_high}/{n_high} at Ar > 3.5"
        ),
    });

    // 6. Gn has a weak effect: the spread over Gn at fixed (Ar, φ_s) is small next to the
    // spread over Ar.
    let mut by_ar_phi: BTreeMap<(i64, i64), Vec<f64>> = BTreeMap::new();
    for p in &pts {
        by_ar_phi
            .entry((key(p.ar), key(p.phi)))
            .or_default()
            .push(p.pf);
    }
    let spread = |v: &[f64]| {
        v.iter().copied().fold(f64::MIN, f64::max) - v.iter().copied().fold(f64::MAX, f64::min)
    };
    let gn_spread = mean(
        by_ar_phi
            .values()
            .filter(|v| v.len() > 1)
            .map(|v| spread(v)),
    );
    let ar_spread = mean(
        series
            .values()
            .map(|s| spread(&s.iter().map(|p| p.pf).collect::<Vec<_>>())),
    );
    out.push(Finding {
        claim: "the pressure gradient Gn has a weak effect on PF",
        holds: gn_spread < 0.25 * ar_spread,
        detail: format!(
            "mean PF range over Gn at fixed (Ar, φ_s) = {gn_spread:.3}; mean PF range over Ar at fixed (φ_s, Gn) = {ar_spread:.3} (rule: the first < ¼ of the second)"
        ),
    });
    out
}

/// `findings.md`: a Markdown table of the findings.
pub fn to_markdown(findings: &[Finding]) -> String {
    let mut s = String::from(
        "# Paper §4.1 findings on these results\n\n| finding (paper) | shown here | numbers |\n|---|---|---|\n",
    );
    for f in findings {
        s += &format!(
            "| {} | {} | {} |\n",
            f.claim,
            if f.holds { "yes" } else { "**no**" },
            f.detail
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::slope;

    #[test]
    fn least_squares_slope() {
        assert!((slope(&[(1.0, 2.0), (2.0, 4.0), (3.0, 6.0)]) - 2.0).abs() < 1e-12);
        assert!((slope(&[(1.0, 1.0), (2.0, 0.0), (3.0, 1.0)])).abs() < 1e-12);
        assert!(slope(&[(1.0, 1.0)]).is_nan());
    }
}
