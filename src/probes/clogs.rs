//! Passages and clogs as events (the clogging literature's measure: Zuriguel et al. 2005,
//! Janda et al. 2008, Marin et al. 2018). A passage is one downstream crossing of the section
//! S by a moving disc's centre; a clog is a stop of the passages longer than
//! [`ClogRule::intervals`] times the run's own mean passage interval. Each clog carries the
//! discs passed before it since the last clog cleared (the avalanche size s), whether the
//! fluid still flowed through it (an arch) or not (a seal), and the step of the first passage
//! after it (None while it holds).

use serde::{Deserialize, Serialize};

/// One disc centre crossing S downstream (`passages.csv`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Passage {
    /// The sample step at which the crossing was seen (at most `flux.sample_every` after it).
    pub step: u64,
    pub disc: usize,
    /// The disc centre's x at that sample (lattice units).
    pub x: f64,
}

/// `summary.json` `passing.clogs[]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Clog {
    /// The step of the last passage before the stop (the clog formed after it).
    pub step: u64,
    /// Discs passed since the start of the measurement or the last clog's clearing: the
    /// avalanche size s.
    pub passed_before: u64,
    /// The fluid flux through S during the clog was below [`SEAL_FRACTION`] of its flux
    /// during the avalanche before it: the clog sealed the gap (else it is an arch the fluid
    /// still passes).
    pub sealing: bool,
    /// The step of the first passage after the stop; None while the clog holds.
    pub cleared_step: Option<u64>,
}

/// A clog seals when the fluid flux during it falls below this fraction of the flux during
/// the avalanche before it. In 2D two touching discs close a gap but for the seepage through
/// their partially covered boundary cells (ε < 1), a few % of an open gap's flux; an arch of
/// discs with gaps between them passes most of it.
pub const SEAL_FRACTION: f64 = 0.1;

/// When a stop of the passages is a clog.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClogRule {
    /// A stop longer than this many mean passage intervals is a clog. For passages at a
    /// steady rate (a Poisson process) a gap exceeds k mean intervals with probability
    /// e^(−k): 4.5·10⁻⁵ per interval at the default k = 10.
    pub intervals: f64,
}

/// The mean interval between passages outside clogs: the mean of all intervals, then again
/// without those longer than `rule.intervals` times it, until no interval is left out anew.
/// None with fewer than two passages (no interval to measure).
pub fn mean_interval(steps: &[u64], rule: ClogRule) -> Option<f64> {
    let gaps: Vec<f64> = steps.windows(2).map(|w| (w[1] - w[0]) as f64).collect();
    if gaps.is_empty() {
        return None;
    }
    let mut mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
    loop {
        let kept: Vec<f64> = gaps
            .iter()
            .copied()
            .filter(|&g| g <= rule.intervals * mean)
            .collect();
        // Every gap longer than k·mean is left out; at least the shortest is kept.
        let next = kept.iter().sum::<f64>() / kept.len().max(1) as f64;
        if next == mean || kept.is_empty() {
            return Some(mean.max(1.0));
        }
        mean = next;
    }
}

/// The clogs of a run measured from `start` to `end` with passages at `steps` (ascending, in
/// the measured part) and the fluid flux sampled as `fluid` = (step, Q_f).
pub fn find_clogs(
    steps: &[u64],
    start: u64,
    end: u64,
    fluid: &[(u64, f64)],
    rule: ClogRule,
) -> Vec<Clog> {
    let Some(mean) = mean_interval(steps, rule) else {
        return Vec::new();
    };
    let limit = rule.intervals * mean;
    let mut clogs = Vec::new();
    let mut avalanche_from = start;
    let mut passed = 0u64;
    for (k, &s) in steps.iter().enumerate() {
        passed += 1;
        let next = steps.get(k + 1).copied();
        let stop_end = next.unwrap_or(end);
        if (stop_end - s) as f64 > limit {
            let before = mean_flux(fluid, avalanche_from, s);
            let during = mean_flux(fluid, s, stop_end);
            clogs.push(Clog {
                step: s,
                passed_before: passed,
                sealing: during < SEAL_FRACTION * before,
                cleared_step: next,
            });
            passed = 0;
            avalanche_from = stop_end;
        }
    }
    clogs
}

/// Whether the passages at `steps`, seen up to step `now`, stop in a clog that holds now.
pub fn clogged_now(steps: &[u64], now: u64, rule: ClogRule) -> bool {
    match (mean_interval(steps, rule), steps.last()) {
        (Some(mean), Some(&last)) => (now - last) as f64 > rule.intervals * mean,
        _ => false,
    }
}

/// The mean fluid flux of the samples in (from, to]; 0 with none.
fn mean_flux(fluid: &[(u64, f64)], from: u64, to: u64) -> f64 {
    let (sum, n) = fluid
        .iter()
        .filter(|(s, _)| *s > from && *s <= to)
        .fold((0.0, 0usize), |(a, n), (_, q)| (a + q, n + 1));
    if n == 0 {
        0.0
    } else {
        sum / n as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RULE: ClogRule = ClogRule { intervals: 10.0 };

    /// Passages of a Poisson process of rate 1/mean from a small LCG (exponential gaps).
    fn poisson(n: usize, mean: f64, seed: u64) -> Vec<u64> {
        let mut s = seed;
        let mut t = 0.0;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
                t += -mean * u.ln();
                t.ceil() as u64
            })
            .collect()
    }

    #[test]
    fn steady_passages_give_no_clog_and_their_mean_interval() {
        // 2 000 exponential gaps of mean 50: P(any gap > 10·mean) = 1 − (1 − e^−10)^2000 ≈ 9 %,
        // so the seed is one of the 91 %; the mean is within 4 standard errors (50/√2000·4).
        let steps = poisson(2000, 50.0, 7);
        let mean = mean_interval(&steps, RULE).unwrap();
        assert!(
            (mean - 50.0).abs() < 4.0 * 50.0 / 2000f64.sqrt(),
            "mean {mean}"
        );
        let end = steps.last().unwrap() + 10;
        let fluid: Vec<(u64, f64)> = (0..end / 10).map(|k| (k * 10, 1.0)).collect();
        assert!(find_clogs(&steps, 0, end, &fluid, RULE).is_empty());
    }

    #[test]
    fn a_stop_is_a_clog_with_its_avalanche_and_clearing() {
        // 100 passages every 20 steps, a stop of 1 000 steps with the fluid still flowing at
        // half its flux (an arch), 50 more, then a final stop with no fluid flux (a seal).
        let mut steps: Vec<u64> = (1..=100).map(|k| 20 * k).collect();
        let cleared = 2000 + 1000;
        steps.extend((0..50).map(|k| cleared + 20 * k));
        let last = *steps.last().unwrap();
        let end = last + 5000;
        let fluid: Vec<(u64, f64)> = (1..=end / 10)
            .map(|k| {
                let s = k * 10;
                let q = if s > 2000 && s <= cleared {
                    0.5
                } else if s > last {
                    0.01
                } else {
                    1.0
                };
                (s, q)
            })
            .collect();
        let clogs = find_clogs(&steps, 0, end, &fluid, RULE);
        assert_eq!(clogs.len(), 2, "{clogs:?}");
        assert_eq!(mean_interval(&steps, RULE), Some(20.0));
        assert_eq!(
            clogs[0],
            Clog {
                step: 2000,
                passed_before: 100,
                sealing: false,
                cleared_step: Some(cleared)
            }
        );
        assert_eq!(
            clogs[1],
            Clog {
                step: last,
                passed_before: 50,
                sealing: true,
                cleared_step: None
            }
        );
        assert!(clogged_now(&steps, last + 201, RULE));
        assert!(!clogged_now(&steps, last + 199, RULE));
    }

    #[test]
    fn fewer_than_two_passages_have_no_interval() {
        assert_eq!(mean_interval(&[], RULE), None);
        assert_eq!(mean_interval(&[40], RULE), None);
        assert!(find_clogs(&[40], 0, 10_000, &[], RULE).is_empty());
        assert!(!clogged_now(&[40], 10_000, RULE));
    }
}
