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
    /// The rule as margins: it holds when every margin is > 0 (the replicas' intervals of
    /// these decide the verdict, [`evaluate`]).
    pub margins: Vec<f64>,
}

/// Which passing factor the findings read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Norm {
    /// The paper's PF against the no-rock reference.
    Literal,
    /// PF_rel = PF/PF_hyd, PF_hyd the fluid-only flux through the rocks against the open
    /// channel's (PF_s and PF_f divided by PF_hyd too).
    Relative,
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

/// With `one_gn` (a table without a `gn` axis: a sweep of one Gn) every row is that Gn;
/// otherwise a row without a Gn value does not count.
fn points<'a>(rows: impl Iterator<Item = &'a ResultRow>, norm: Norm, one_gn: bool) -> Vec<Point> {
    rows.filter(|r| r.ok())
        .filter_map(|r: &ResultRow| {
            let p = r.passing.as_ref()?;
            let scale = match norm {
                Norm::Literal => 1.0,
                Norm::Relative => 1.0 / p.pf_hyd?,
            };
            Some(Point {
                ar: r.axis_f64("ar")?,
                phi: r.axis_f64("phi_s")?,
                // One Gn: NaN groups all the points together.
                gn: match r.axis_f64("gn") {
                    Some(g) => g,
                    None if one_gn => f64::NAN,
                    None => return None,
                },
                pf: p.pf * scale,
                pf_s: p.pf_s * scale,
                pf_f: p.pf_f * scale,
                phi_p: p.phi_s_passed,
                jammed: p.jammed == Some(true),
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

/// The findings of the paper's §4.1 on `table`, read on the literal PF, all runs pooled
/// (needs the axes ar, phi_s and gn).
pub fn findings(table: &ResultsTable) -> Vec<Finding> {
    findings_of(&points(table.rows.iter(), Norm::Literal, one_gn(table)))
}

/// Whether no row of `table` has a Gn value: a sweep of one Gn, set outside the axes.
fn one_gn(table: &ResultsTable) -> bool {
    table.rows.iter().all(|r| r.axis_f64("gn").is_none())
}

/// The findings of a set of points.
fn findings_of(pts: &[Point]) -> Vec<Finding> {
    if pts.is_empty() {
        return Vec::new();
    }
    let mut series: Series<'_> = BTreeMap::new();
    for p in pts {
        series.entry((key(p.phi), key(p.gn))).or_default().push(p);
    }
    let mut out = vec![
        pf_tends_to_one(pts),
        pf_falls_with_ar(&series),
        phi_passed_follows_phi(pts),
        solids_fall_faster(pts),
    ];
    out.extend(pf_lower_at_high_phi(pts));
    out.push(jamming_below_critical_ar(pts));
    out.extend(gn_weak_effect(pts, &series));
    out
}

/// The points of each (φ_s, Gn), over Ar.
type Series<'a> = BTreeMap<(i64, i64), Vec<&'a Point>>;

/// The jamming range of the paper (Ar < 2).
fn low(p: &&Point) -> bool {
    p.ar < 2.0
}

/// Wide gaps, where the rocks hardly matter (Ar > 3.5).
fn high(p: &&Point) -> bool {
    p.ar > 3.5
}

/// Finding 1: PF → 1 as Ar → 10.
fn pf_tends_to_one(pts: &[Point]) -> Finding {
    let ar_max = pts.iter().map(|p| p.ar).fold(f64::MIN, f64::max);
    let ar_next = pts
        .iter()
        .map(|p| p.ar)
        .filter(|&a| a < ar_max)
        .fold(f64::MIN, f64::max);
    let pf_max = mean(pts.iter().filter(|p| p.ar == ar_max).map(|p| p.pf));
    let pf_next = mean(pts.iter().filter(|p| p.ar == ar_next).map(|p| p.pf));
    Finding {
        claim: "PF → 1 as Ar → 10",
        holds: (pf_max - 1.0).abs() < 0.1 && pf_next > 0.5,
        margins: vec![0.1 - (pf_max - 1.0).abs(), pf_next - 0.5],
        detail: format!(
            "mean PF = {pf_max:.3} at Ar = {ar_max} (at Ar = width/d the rocks vanish, so this run is the reference scene), {pf_next:.3} at Ar = {ar_next}"
        ),
    }
}

/// Finding 2: PF falls as Ar falls, markedly faster below Ar ≈ 2.
fn pf_falls_with_ar(series: &Series<'_>) -> Finding {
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
    Finding {
        claim: "PF decreases as Ar falls, with a markedly steeper drop below Ar ≈ 2",
        holds: overall > 0.0 && s_low > 0.0 && s_low > 2.0 * s_high.max(0.0),
        margins: vec![overall, s_low, s_low - 2.0 * s_high.max(0.0)],
        detail: format!(
            "mean dPF/dAr: {s_low:.3} over Ar < 2, {s_high:.3} over Ar > 3.5 (ratio {:.1}); over all Ar {overall:.3} (rule: both positive overall and below 2, and the Ar < 2 slope > 2× the Ar > 3.5 slope)",
            s_low / s_high
        ),
    }
}

/// Finding 3: φ_s^p ≈ φ_s for Ar > 3.5 and clearly lower for Ar < 2.
fn phi_passed_follows_phi(pts: &[Point]) -> Finding {
    let ratio =
        |f: &dyn Fn(&&Point) -> bool| mean(pts.iter().filter(|p| f(p)).map(|p| p.phi_p / p.phi));
    let (r_high, r_low) = (ratio(&high), ratio(&low));
    Finding {
        claim: "φ_s^p stays close to φ_s for Ar > 3.5 and is clearly lower for Ar < 2",
        holds: (r_high - 1.0).abs() < 0.2 && r_low < r_high - 0.2,
        margins: vec![0.2 - (r_high - 1.0).abs(), r_high - 0.2 - r_low],
        detail: format!(
            "mean φ_s^p/φ_s = {r_high:.3} over Ar > 3.5, {r_low:.3} over Ar < 2 (rule: within 0.2 of 1, and at least 0.2 lower)"
        ),
    }
}

/// Finding 4: PF_s falls faster than PF_f below Ar = 2.
fn solids_fall_faster(pts: &[Point]) -> Finding {
    let frac = |f: &dyn Fn(&Point) -> f64| {
        mean(pts.iter().filter(low).map(f)) / mean(pts.iter().filter(high).map(f))
    };
    let (keep_s, keep_f) = (frac(&|p| p.pf_s), frac(&|p| p.pf_f));
    Finding {
        claim: "PF_s falls faster than PF_f below Ar = 2",
        holds: keep_s < keep_f,
        margins: vec![keep_f - keep_s],
        detail: format!(
            "mean over Ar < 2 / mean over Ar > 3.5: PF_s keeps {keep_s:.3}, PF_f keeps {keep_f:.3}"
        ),
    }
}

/// Finding 5: PF lower at the largest φ_s than at the smallest in the jamming range. A sweep
/// of one φ_s has nothing to compare: no verdict (as a sweep of one Gn in [`gn_weak_effect`]).
fn pf_lower_at_high_phi(pts: &[Point]) -> Option<Finding> {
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
    if phis.len() < 2 {
        return None;
    }
    let (lo, hi) = (phis[0], phis[phis.len() - 1]);
    Some(Finding {
        claim: "PF is lower at φ_s = 0.46 than at 0.25 in the jamming range (Ar < 2)",
        holds: pf_at(hi) < pf_at(lo),
        margins: vec![pf_at(lo) - pf_at(hi)],
        detail: format!("mean PF over Ar < 2: {}", per_phi.join(", ")),
    })
}

/// Finding 5b: jams (no particle crossing over the last windows) appear below Ar ≈ 2 (the
/// paper's critical Ar, §5).
fn jamming_below_critical_ar(pts: &[Point]) -> Finding {
    let jam_share = |f: &dyn Fn(&&Point) -> bool| {
        let sel: Vec<&Point> = pts.iter().filter(|p| f(p)).collect();
        (sel.iter().filter(|p| p.jammed).count(), sel.len())
    };
    let (j_low, n_low) = jam_share(&low);
    let (j_mid, n_mid) = jam_share(&|p: &&Point| p.ar >= 2.0 && p.ar <= 3.5);
    let (j_high, n_high) = jam_share(&high);
    Finding {
        claim: "jamming sets in below a critical Ar ≈ 2",
        holds: j_low > 0 && j_high == 0 && (j_mid as f64) / (n_mid.max(1) as f64) < (j_low as f64) / (n_low.max(1) as f64),
        // Counts are integers: 0.5 − j_high > 0 ⇔ no jam above 3.5.
        margins: vec![
            j_low as f64,
            0.5 - j_high as f64,
            (j_low as f64) / (n_low.max(1) as f64) - (j_mid as f64) / (n_mid.max(1) as f64),
        ],
        detail: format!(
            "cases flagged jammed (no particle crossed S over the last jam_windows windows): {j_low}/{n_low} at Ar < 2, {j_mid}/{n_mid} at 2 ≤ Ar ≤ 3.5, {j_high}/{n_high} at Ar > 3.5"
        ),
    }
}

/// Finding 6: Gn has a weak effect: the spread over Gn at fixed (Ar, φ_s) is small next to the
/// spread over Ar. Not evaluated on a sweep of one Gn.
fn gn_weak_effect(pts: &[Point], series: &Series<'_>) -> Option<Finding> {
    let mut gns: Vec<i64> = pts.iter().map(|p| key(p.gn)).collect();
    gns.sort_unstable();
    gns.dedup();
    if gns.len() < 2 {
        return None;
    }
    let mut by_ar_phi: BTreeMap<(i64, i64), Vec<f64>> = BTreeMap::new();
    for p in pts {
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
    Some(Finding {
        claim: "the pressure gradient Gn has a weak effect on PF",
        holds: gn_spread < 0.25 * ar_spread,
        margins: vec![0.25 * ar_spread - gn_spread],
        detail: format!(
            "mean PF range over Gn at fixed (Ar, φ_s) = {gn_spread:.3}; mean PF range over Ar at fixed (φ_s, Gn) = {ar_spread:.3} (rule: the first < ¼ of the second)"
        ),
    })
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

/// What the data say about one finding.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Every margin > 0: with replicas, every margin's 95 % interval lies above 0.
    Holds,
    /// With replicas, some margin's interval lies below 0 (without, some margin ≤ 0).
    Failed,
    /// With replicas, no margin's interval lies below 0 but some interval contains 0.
    Undecided,
}

/// A finding read on one normalisation: the pooled finding, its verdict, and with replicas
/// the mean ± 95 % half-width of each margin over them.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluated {
    pub finding: Finding,
    pub verdict: Verdict,
    pub margins: Vec<(f64, Option<f64>)>,
}

/// The findings on both normalisations.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    /// Distinct replica values (1 without replicas).
    pub replicas: usize,
    pub literal: Vec<Evaluated>,
    pub relative: Vec<Evaluated>,
}

/// Evaluates every finding on the literal PF and on PF_rel. Without replicas the verdict is
/// the rule on the pooled numbers (holds or failed). With N ≥ 2 replicas the findings are
/// computed on each replica's runs alone, giving N values of each margin; a finding holds
/// when every margin's Student-t 95 % interval lies above 0, fails when one lies below 0, and
/// is undecided at this N otherwise.
pub fn evaluate(table: &ResultsTable) -> Evaluation {
    let replicas = replica_values(table);
    Evaluation {
        replicas: replicas.len().max(1),
        literal: evaluate_norm(table, &replicas, Norm::Literal),
        relative: evaluate_norm(table, &replicas, Norm::Relative),
    }
}

/// The distinct values of the replica column, sorted (empty without replicas).
fn replica_values(table: &ResultsTable) -> Vec<String> {
    let mut values: Vec<String> = table
        .rows
        .iter()
        .filter_map(|r| super::results::axis_value(&r.axes, super::spec::REPLICA_KEY))
        .map(str::to_string)
        .collect();
    values.sort();
    values.dedup();
    values
}

/// The findings of the pooled points under `norm`, each judged on the per-replica margins
/// ([`judged`]).
fn evaluate_norm(table: &ResultsTable, replicas: &[String], norm: Norm) -> Vec<Evaluated> {
    let single = one_gn(table);
    let pooled = findings_of(&points(table.rows.iter(), norm, single));
    let per_replica: Vec<Vec<Finding>> = if replicas.len() > 1 {
        replicas
            .iter()
            .map(|v| {
                findings_of(&points(
                    table.rows.iter().filter(|r| {
                        super::results::axis_value(&r.axes, super::spec::REPLICA_KEY)
                            == Some(v.as_str())
                    }),
                    norm,
                    single,
                ))
            })
            .filter(|f| f.len() == pooled.len())
            .collect()
    } else {
        Vec::new()
    };
    pooled
        .into_iter()
        .enumerate()
        .map(|(i, f)| judged(f, i, &per_replica))
        .collect()
}

/// Finding `i` (pooled) judged on its margins over the replicas' findings: failed when a
/// margin's 95 % interval lies below 0 (or a margin is undefined), holds when every interval
/// lies above 0, else undecided. With fewer than two replicas, its own verdict.
fn judged(f: Finding, i: usize, per_replica: &[Vec<Finding>]) -> Evaluated {
    if per_replica.len() < 2 {
        let verdict = if f.holds {
            Verdict::Holds
        } else {
            Verdict::Failed
        };
        let margins = f.margins.iter().map(|&m| (m, None)).collect();
        return Evaluated {
            finding: f,
            verdict,
            margins,
        };
    }
    let margins: Vec<(f64, Option<f64>)> = (0..f.margins.len())
        .map(|j| {
            let v: Vec<f64> = per_replica
                .iter()
                .map(|g| g[i].margins[j])
                .filter(|m| m.is_finite())
                .collect();
            super::stats::mean_ci95(&v).unwrap_or((f64::NAN, None))
        })
        .collect();
    let interval = |&(m, h): &(f64, Option<f64>)| h.map(|h| (m - h, m + h));
    let verdict = if margins
        .iter()
        .any(|x| interval(x).is_some_and(|(_, hi)| hi < 0.0) || x.0.is_nan())
    {
        Verdict::Failed
    } else if margins
        .iter()
        .all(|x| interval(x).is_some_and(|(lo, _)| lo > 0.0))
    {
        Verdict::Holds
    } else {
        Verdict::Undecided
    };
    Evaluated {
        finding: f,
        verdict,
        margins,
    }
}

/// `findings.md`: the findings on both readings, with verdicts and the margins' intervals.
pub fn evaluation_markdown(e: &Evaluation) -> String {
    let mut s = String::from("# Paper §4.1 findings on these results\n\n");
    s += &format!(
        "Runs per point: {}. {}\n",
        e.replicas,
        if e.replicas > 1 {
            "A finding holds when the 95 % Student-t interval over the replicas of every margin of its rule lies above 0, fails when one lies below 0, and is undecided at this N otherwise."
        } else {
            "One run per point: no interval, the verdict is the rule on the numbers (set `replicas` in the sweep file for intervals)."
        }
    );
    for (title, list) in [
        ("Literal PF (against the no-rock reference)", &e.literal),
        (
            "PF_rel = PF/PF_hyd (PF_hyd: the rocks with no moving discs against the open channel, fluid only)",
            &e.relative,
        ),
    ] {
        s += &format!("\n## {title}\n\n");
        if list.is_empty() {
            s += "No usable rows (PF_rel needs the hydraulic reference's pf_hyd).\n";
            continue;
        }
        s += "| finding (paper) | verdict | margins (> 0 when it holds) | numbers |\n|---|---|---|---|\n";
        for x in list.iter() {
            let verdict = match x.verdict {
                Verdict::Holds => "holds".to_string(),
                Verdict::Failed => "**failed**".to_string(),
                Verdict::Undecided => format!("undecided at N = {}", e.replicas),
            };
            let margins: Vec<String> = x
                .margins
                .iter()
                .map(|(m, h)| match h {
                    Some(h) => format!("{m:.3} ± {h:.3}"),
                    None => format!("{m:.3}"),
                })
                .collect();
            s += &format!(
                "| {} | {verdict} | {} | {} |\n",
                x.finding.claim,
                margins.join("; "),
                x.finding.detail
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    //! Each rule of [`findings`] on synthetic results: a paper-like table for which every
    //! finding holds, and for each rule's thresholds a pair of variants just inside and just
    //! outside them, for which that finding (and only that one) holds or fails.

    use super::*;
    use crate::passing::PassingResult;

    #[test]
    fn least_squares_slope() {
        assert!((slope(&[(1.0, 2.0), (2.0, 4.0), (3.0, 6.0)]) - 2.0).abs() < 1e-12);
        assert!((slope(&[(1.0, 1.0), (2.0, 0.0), (3.0, 1.0)])).abs() < 1e-12);
        assert!(slope(&[(1.0, 1.0)]).is_nan());
        assert!(slope(&[(2.0, 1.0), (2.0, 3.0)]).is_nan(), "one distinct x");
        // Not through the origin: y = 5 − 0.5 x.
        assert!((slope(&[(0.0, 5.0), (4.0, 3.0), (10.0, 0.0)]) + 0.5).abs() < 1e-12);
    }

    const AR: [f64; 10] = [1.3, 1.5, 1.7, 1.9, 2.5, 3.0, 4.0, 6.0, 8.0, 10.0];
    const PHI: [f64; 2] = [0.25, 0.46];
    const GN: [f64; 2] = [67.0, 266.0];

    /// The claims, in the order `findings` reports them.
    const CLAIMS: [&str; 7] = [
        "PF → 1 as Ar → 10",
        "PF decreases as Ar falls, with a markedly steeper drop below Ar ≈ 2",
        "φ_s^p stays close to φ_s for Ar > 3.5 and is clearly lower for Ar < 2",
        "PF_s falls faster than PF_f below Ar = 2",
        "PF is lower at φ_s = 0.46 than at 0.25 in the jamming range (Ar < 2)",
        "jamming sets in below a critical Ar ≈ 2",
        "the pressure gradient Gn has a weak effect on PF",
    ];

    /// Synthetic results. PF(Ar) is `pf10 + k_high (Ar − 10)` for Ar ≥ 2 and falls with slope
    /// `k_low` below 2 (unless `pf_of` gives a value), then `phi_off` is added at the largest
    /// φ_s below Ar = 2 and ±`gn_half` at the largest / smallest Gn. φ_s^p = r·φ_s with
    /// r = `r_high` for Ar ≥ 2 and `r_low` (or `r_low_of`) below; PF_s = PF·φ_s^p.
    #[derive(Clone, Copy)]
    struct Model {
        pf10: f64,
        k_high: f64,
        k_low: f64,
        pf_of: fn(f64) -> Option<f64>,
        phi_off: f64,
        gn_half: f64,
        r_high: f64,
        r_low: f64,
        r_low_of: fn(f64) -> Option<f64>,
        jammed: fn(f64, f64, f64) -> bool,
    }

    /// Every finding holds: PF = 1 at Ar = 10, 0.8 at Ar = 2, slope 0.025 above 2 and 1.0
    /// below, φ_s^p/φ_s = 1 above 2 and 0.5 below, 0.05 lower PF at φ_s = 0.46 below 2, a
    /// ±0.005 Gn effect, jams at Ar < 1.6 only.
    const BASE: Model = Model {
        pf10: 1.0,
        k_high: 0.025,
        k_low: 1.0,
        pf_of: |_| None,
        phi_off: -0.05,
        gn_half: 0.005,
        r_high: 1.0,
        r_low: 0.5,
        r_low_of: |_| None,
        jammed: |ar, _, _| ar < 1.6,
    };

    impl Model {
        fn pf(&self, ar: f64, phi: f64, gn: f64) -> f64 {
            let pf2 = self.pf10 - 8.0 * self.k_high;
            let mut v = match (self.pf_of)(ar) {
                Some(v) => v,
                None if ar >= 2.0 => pf2 + self.k_high * (ar - 2.0),
                None => pf2 - self.k_low * (2.0 - ar),
            };
            if ar < 2.0 && phi == PHI[1] {
                v += self.phi_off;
            }
            v + if gn == GN[1] {
                self.gn_half
            } else {
                -self.gn_half
            }
        }
        fn ratio(&self, ar: f64) -> f64 {
            if ar >= 2.0 {
                self.r_high
            } else {
                (self.r_low_of)(ar).unwrap_or(self.r_low)
            }
        }
        fn row(&self, index: usize, ar: f64, phi: f64, gn: f64) -> ResultRow {
            let pf = self.pf(ar, phi, gn);
            let phi_p = phi * self.ratio(ar);
            ResultRow {
                index,
                name: format!("ar={ar}_phi_s={phi}_gn={gn}"),
                axes: vec![
                    ("ar".into(), format!("{ar}")),
                    ("phi_s".into(), format!("{phi}")),
                    ("gn".into(), format!("{gn}")),
                ],
                passing: Some(PassingResult {
                    pf,
                    pf_s: pf * phi_p,
                    pf_f: pf * (1.0 - phi_p),
                    phi_s_passed: phi_p,
                    jammed: Some((self.jammed)(ar, phi, gn)),
                    ..Default::default()
                }),
                status: "ok".into(),
                seconds: 1.0,
                reference: "ref".into(),
                hydraulic: "hyd".into(),
                message: String::new(),
            }
        }
        fn table_over(&self, phis: &[f64]) -> ResultsTable {
            let mut rows = Vec::new();
            for &ar in &AR {
                for &phi in phis {
                    for &gn in &GN {
                        rows.push(self.row(rows.len(), ar, phi, gn));
                    }
                }
            }
            ResultsTable {
                axis_keys: vec!["ar".into(), "phi_s".into(), "gn".into()],
                rows,
            }
        }
        fn table(&self) -> ResultsTable {
            self.table_over(&PHI)
        }
    }

    /// The findings of `table`, with their claims checked; the indices of those that fail.
    fn failing(table: &ResultsTable) -> (Vec<Finding>, Vec<usize>) {
        let f = findings(table);
        let claims: Vec<&str> = f.iter().map(|x| x.claim).collect();
        assert_eq!(claims, CLAIMS);
        let bad = (0..f.len()).filter(|&i| !f[i].holds).collect();
        (f, bad)
    }

    #[test]
    fn a_sweep_of_one_gn_without_a_gn_axis_has_every_finding_but_the_gn_one() {
        // The paper-like table at its middle Gn, with the gn axis left out of the rows (a
        // sweep that sets Gn in `set`): the first six findings as on the full table, and
        // no verdict on the effect of Gn.
        let full = BASE.table();
        let mut rows: Vec<ResultRow> = full
            .rows
            .into_iter()
            .filter(|r| r.axis_f64("gn") == Some(GN[1]))
            .collect();
        for r in &mut rows {
            r.axes.retain(|(k, _)| k != "gn");
        }
        let one_gn = ResultsTable {
            axis_keys: vec!["ar".into(), "phi_s".into()],
            rows,
        };
        let f = findings(&one_gn);
        let claims: Vec<&str> = f.iter().map(|x| x.claim).collect();
        assert_eq!(claims, CLAIMS[..CLAIMS.len() - 1].to_vec());
        assert!(f.iter().all(|x| x.holds), "{f:#?}");
    }

    #[test]
    fn a_sweep_of_one_phi_s_has_every_finding_but_the_phi_s_one() {
        // The paper-like table at its largest φ_s (a phi_s axis of one value): no verdict on
        // φ_s (before, "failed" on a NaN margin), the other six as on the full table; the
        // same at its smallest φ_s.
        let low = findings(&BASE.table_over(&[PHI[0]]));
        assert!(
            low.iter().all(|x| x.holds && x.claim != CLAIMS[4]),
            "{low:#?}"
        );
        let full = BASE.table();
        let one_phi = ResultsTable {
            axis_keys: full.axis_keys.clone(),
            rows: full
                .rows
                .into_iter()
                .filter(|r| r.axis_f64("phi_s") == Some(PHI[1]))
                .collect(),
        };
        let f = findings(&one_phi);
        let claims: Vec<&str> = f.iter().map(|x| x.claim).collect();
        let mut want = CLAIMS.to_vec();
        want.remove(4);
        assert_eq!(claims, want);
        assert!(f.iter().all(|x| x.holds), "{f:#?}");
    }

    #[test]
    fn every_finding_holds_on_the_paper_like_table() {
        let (f, bad) = failing(&BASE.table());
        assert!(bad.is_empty(), "{f:#?}");
        // The details carry the data's numbers.
        assert!(
            f[0].detail.contains("mean PF = 1.000 at Ar = 10"),
            "{}",
            f[0].detail
        );
        assert!(f[0].detail.contains("0.950 at Ar = 8"), "{}", f[0].detail);
        assert!(
            f[1].detail
                .contains("1.000 over Ar < 2, 0.025 over Ar > 3.5"),
            "{}",
            f[1].detail
        );
        assert!(
            f[2].detail
                .contains("1.000 over Ar > 3.5, 0.500 over Ar < 2"),
            "{}",
            f[2].detail
        );
        assert!(
            f[4].detail.contains("φ_s = 0.25: 0.400, φ_s = 0.46: 0.350"),
            "{}",
            f[4].detail
        );
        assert!(
            f[5].detail
                .contains("8/16 at Ar < 2, 0/8 at 2 ≤ Ar ≤ 3.5, 0/16 at Ar > 3.5"),
            "{}",
            f[5].detail
        );
        assert!(f[6].detail.contains("= 0.010;"), "{}", f[6].detail);
        assert!(f[6].detail.contains("= 0.925 (rule"), "{}", f[6].detail);
    }

    /// For each rule, variants of [`BASE`] on either side of each of its thresholds: the rule
    /// must give the expected answer and every other finding must still hold (so each variant
    /// tests its rule alone).
    #[test]
    fn each_rule_holds_and_fails_on_its_own_thresholds() {
        let low_shape = |ar: f64| {
            [(1.3, 0.01), (1.5, 0.02), (1.7, 0.03), (1.9, 0.8)]
                .iter()
                .find(|p| p.0 == ar)
                .map(|p| p.1)
        };
        let cases: Vec<(&str, usize, bool, Model)> = vec![
            // 0: |mean PF at the largest Ar − 1| < 0.1 and mean PF at the next Ar > 0.5.
            ("PF(10) = 1.09", 0, true, Model { pf10: 1.09, ..BASE }),
            ("PF(10) = 1.11", 0, false, Model { pf10: 1.11, ..BASE }),
            ("PF(10) = 0.91", 0, true, Model { pf10: 0.91, ..BASE }),
            ("PF(10) = 0.89", 0, false, Model { pf10: 0.89, ..BASE }),
            (
                "PF(8) = 0.51",
                0,
                true,
                Model {
                    pf_of: |ar| (ar == 8.0).then_some(0.51),
                    ..BASE
                },
            ),
            (
                "PF(8) = 0.49",
                0,
                false,
                Model {
                    pf_of: |ar| (ar == 8.0).then_some(0.49),
                    ..BASE
                },
            ),
            // 1: overall slope > 0, and the Ar < 2 slope > 2 × max(Ar > 3.5 slope, 0).
            (
                "slopes 0.0525 / 0.025",
                1,
                true,
                Model {
                    k_low: 0.0525,
                    ..BASE
                },
            ),
            (
                "slopes 0.0475 / 0.025",
                1,
                false,
                Model {
                    k_low: 0.0475,
                    ..BASE
                },
            ),
            (
                "Ar < 2 slope +0.005, Ar > 3.5 slope −0.01",
                1,
                true,
                Model {
                    k_high: -0.01,
                    pf_of: |ar| (ar < 2.0).then_some(0.3 + 0.005 * (ar - 2.0)),
                    ..BASE
                },
            ),
            (
                "Ar < 2 slope −0.005, Ar > 3.5 slope −0.01",
                1,
                false,
                Model {
                    k_high: -0.01,
                    pf_of: |ar| (ar < 2.0).then_some(0.3 - 0.005 * (ar - 2.0)),
                    ..BASE
                },
            ),
            (
                "falls below 2 but rises overall as Ar falls",
                1,
                false,
                Model {
                    k_high: -0.05,
                    k_low: 0.05,
                    ..BASE
                },
            ),
            // 2: |r over Ar > 3.5 − 1| < 0.2 and r over Ar < 2 < that − 0.2 (r = φ_s^p/φ_s).
            (
                "r_high = 1.19",
                2,
                true,
                Model {
                    r_high: 1.19,
                    ..BASE
                },
            ),
            (
                "r_high = 1.21",
                2,
                false,
                Model {
                    r_high: 1.21,
                    ..BASE
                },
            ),
            (
                "r_high = 0.81",
                2,
                true,
                Model {
                    r_high: 0.81,
                    r_low: 0.6,
                    ..BASE
                },
            ),
            (
                "r_high = 0.79",
                2,
                false,
                Model {
                    r_high: 0.79,
                    r_low: 0.55,
                    ..BASE
                },
            ),
            (
                "r_low = 0.79",
                2,
                true,
                Model {
                    r_low: 0.79,
                    ..BASE
                },
            ),
            (
                "r_low = 0.81",
                2,
                false,
                Model {
                    r_low: 0.81,
                    ..BASE
                },
            ),
            // 3: PF_s keeps less of its Ar > 3.5 mean below 2 than PF_f does. The mean
            // φ_s^p/φ_s below 2 stays low (rule 2 holds) while the PF-weighted φ_s^p there
            // crosses φ_s, which decides this rule.
            (
                "PF-weighted φ_s^p below 2 under φ_s",
                3,
                true,
                Model {
                    pf_of: low_shape,
                    r_low: 0.0,
                    r_low_of: |ar| (ar == 1.9).then_some(0.8),
                    ..BASE
                },
            ),
            (
                "PF-weighted φ_s^p below 2 over φ_s",
                3,
                false,
                Model {
                    pf_of: low_shape,
                    r_low: 0.0,
                    r_low_of: |ar| (ar == 1.9).then_some(1.2),
                    ..BASE
                },
            ),
            // 4: mean PF below 2 lower at the largest φ_s than at the smallest.
            (
                "φ_s = 0.46 lower by 0.01",
                4,
                true,
                Model {
                    phi_off: -0.01,
                    ..BASE
                },
            ),
            (
                "φ_s = 0.46 higher by 0.01",
                4,
                false,
                Model {
                    phi_off: 0.01,
                    ..BASE
                },
            ),
            // 5: jams below 2, none above 3.5, a smaller jammed share at 2 ≤ Ar ≤ 3.5.
            (
                "no jam",
                5,
                false,
                Model {
                    jammed: |_, _, _| false,
                    ..BASE
                },
            ),
            (
                "one jam at Ar = 4",
                5,
                false,
                Model {
                    jammed: |ar, phi, gn| ar < 1.6 || (ar == 4.0 && phi == 0.25 && gn == 67.0),
                    ..BASE
                },
            ),
            (
                "3 of 8 jammed at Ar = 2.5 (below 2: 8 of 16)",
                5,
                true,
                Model {
                    jammed: |ar, phi, gn| ar < 1.6 || (ar == 2.5 && !(phi == 0.46 && gn == 266.0)),
                    ..BASE
                },
            ),
            (
                "4 of 8 jammed at Ar = 2.5 (below 2: 8 of 16)",
                5,
                false,
                Model {
                    jammed: |ar, _, _| ar < 1.6 || ar == 2.5,
                    ..BASE
                },
            ),
            // 6: mean PF range over Gn < ¼ of the mean PF range over Ar (here 0.925).
            (
                "Gn range 0.22",
                6,
                true,
                Model {
                    gn_half: 0.11,
                    ..BASE
                },
            ),
            (
                "Gn range 0.24",
                6,
                false,
                Model {
                    gn_half: 0.12,
                    ..BASE
                },
            ),
        ];
        for (name, rule, holds, model) in cases {
            let (f, bad) = failing(&model.table());
            let want: Vec<usize> = if holds { vec![] } else { vec![rule] };
            assert_eq!(
                bad,
                want,
                "{name}: expected finding {rule} ({}) to {}, the others to hold\n{f:#?}",
                CLAIMS[rule],
                if holds { "hold" } else { "fail" }
            );
        }
    }

    /// Failed cases, rows without passing results and rows lacking an axis are left out; the
    /// axes may be named `scene.ar` etc.; without usable rows there are no findings.
    #[test]
    fn only_ok_rows_with_the_three_axes_count() {
        let base = BASE.table();
        let expected = findings(&base);
        let mut t = base.clone();
        // Outliers that would break findings 0, 3 and 6 if counted.
        let mut failed = BASE.row(t.rows.len(), 10.0, 0.25, 67.0);
        failed.status = "error".into();
        failed.passing.as_mut().unwrap().pf = 50.0;
        t.rows.push(failed);
        let mut unstable = BASE.row(t.rows.len(), 1.3, 0.25, 67.0);
        unstable.status = "unstable".into();
        unstable.passing.as_mut().unwrap().pf_s = 9.0;
        t.rows.push(unstable);
        let mut no_result = BASE.row(t.rows.len(), 4.0, 0.25, 67.0);
        no_result.passing = None;
        t.rows.push(no_result);
        let mut no_gn = BASE.row(t.rows.len(), 4.0, 0.25, 133.0);
        no_gn.axes.retain(|(k, _)| k != "gn");
        no_gn.passing.as_mut().unwrap().pf = 7.0;
        t.rows.push(no_gn);
        assert_eq!(findings(&t), expected);

        let mut scene = base.clone();
        for r in &mut scene.rows {
            for (k, _) in &mut r.axes {
                *k = format!("scene.{k}");
            }
        }
        assert_eq!(findings(&scene), expected);

        let mut none_ok = base.clone();
        for r in &mut none_ok.rows {
            r.status = "error".into();
        }
        assert!(findings(&none_ok).is_empty());
        let mut no_phi = base;
        for r in &mut no_phi.rows {
            r.axes.retain(|(k, _)| k != "phi_s");
        }
        assert!(findings(&no_phi).is_empty());
    }

    #[test]
    fn markdown_marks_each_finding() {
        let (f, _) = failing(
            &Model {
                phi_off: 0.01,
                ..BASE
            }
            .table(),
        );
        let md = to_markdown(&f);
        let lines: Vec<&str> = md
            .lines()
            .filter(|l| l.starts_with("| ") && !l.starts_with("| finding"))
            .collect();
        assert_eq!(lines.len(), 7, "{md}");
        for (line, finding) in lines.iter().zip(&f) {
            assert!(
                line.starts_with(&format!("| {} | ", finding.claim)),
                "{line}"
            );
            let mark = if finding.holds {
                " | yes | "
            } else {
                " | **no** | "
            };
            assert!(line.contains(mark), "{line}");
            assert!(line.ends_with(&format!("{} |", finding.detail)), "{line}");
        }
        assert!(lines[4].contains("**no**") && !lines[0].contains("**no**"));
    }
}
