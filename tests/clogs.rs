//! Passages and clogs as events (issue 24; Zuriguel et al. 2005, Marin et al. 2018):
//! - every downstream passage through S is a row of `passages.csv`, and the rows account for
//!   the solid flux the windows report: Σ_w Q_s,w·window = (passages in the windows)·πR²,
//!   to f64 round-off, where no disc crosses S upstream;
//! - `[flux] until = "clog"` runs a wide gap (Ar 6, above Marin's ≈ 3 d, where suspensions do
//!   not clog) to the end of its windows with no clog, and ends a gap narrower than the discs
//!   (Ar 0.9) at the first guarded step at which its stop exceeds 10 mean passage intervals.
//!   (At Ar 1.3–1.9 this tiny 48 × 60 channel sees only 2–9 passages in 10 500 steps,
//!   sporadic rather than stopped: too few for a clog test, issue 24's point about short runs.)
//! - `max_passages` ends the run once that many discs have passed.

mod common;
use common::*;
use rockflow::case::BackendChoice;
use rockflow::passing;
use rockflow::simulation::RunOptions;
use std::path::Path;

struct Ran {
    summary: rockflow::simulation::Summary,
    stats: passing::FluxStats,
    /// passages.csv: (step, disc, x).
    rows: Vec<(u64, usize, f64)>,
}

fn run(sets: &[&str]) -> Ran {
    let dir = tempfile::tempdir().unwrap();
    let c = case(TINY_CHANNEL, sets);
    let (summary, stats) = passing::run_flux(
        &c,
        Path::new("<test>"),
        BackendChoice::Cpu,
        passing::References::default(),
        &RunOptions {
            out_dir: dir.path().to_path_buf(),
            progress: false,
            ..Default::default()
        },
    )
    .unwrap();
    let csv = std::fs::read_to_string(dir.path().join("passages.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("step,disc,x"));
    let rows = lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (
                v[0].parse().unwrap(),
                v[1].parse().unwrap(),
                v[2].parse().unwrap(),
            )
        })
        .collect();
    Ran {
        summary,
        stats,
        rows,
    }
}

/// The disc area πR² of TINY_CHANNEL's moving discs (d = 6 cells).
const AREA: f64 = std::f64::consts::PI * 9.0;

#[test]
fn passages_account_for_the_solid_flux() {
    let r = run(&[]);
    let warmup = 1500;
    let measured = r.rows.iter().filter(|p| p.0 > warmup).count();
    eprintln!(
        "Ar 6: {} passages ({measured} in the windows), Q_s windows {:?}",
        r.rows.len(),
        r.stats.q_s_windows
    );
    assert_eq!(r.stats.passages, r.rows.len());
    assert!(measured >= 10, "the wide gap passes discs: {measured}");
    let counted: f64 = r.stats.q_s_windows.iter().map(|q| q * 1500.0).sum();
    let rows = measured as f64 * AREA;
    assert!(
        (counted - rows).abs() <= 1e-9 * rows,
        "Σ Q_s·window = {counted}, passages·πR² = {rows}"
    );
    // Rows ascend in step, name moving discs, and lie inside the channel.
    assert!(r.rows.windows(2).all(|w| w[0].0 <= w[1].0));
    assert!(r.rows.iter().all(|p| p.2 >= 0.0 && p.2 <= 48.0));
}

#[test]
fn until_clog_runs_a_wide_gap_to_its_end_and_stops_a_blocked_one_at_its_clog() {
    use rockflow::probes::clogs::{mean_interval, ClogRule};
    let wide = run(&["flux.until=\"clog\""]);
    let full = 1500 + 3 * 1500;
    assert_eq!(wide.summary.steps_done, full, "Ar 6 does not clog");
    assert!(wide.stats.clogs.is_empty(), "{:?}", wide.stats.clogs);

    // A gap narrower than the discs (Ar 0.9): the discs below it pass S, then none can follow.
    let sets = [
        "scene.ar=0.9",
        "scene.phi_s=0.4",
        "flux.windows=6",
        "flux.until=\"clog\"",
    ];
    let narrow = run(&sets);
    let clogs = &narrow.stats.clogs;
    eprintln!(
        "Ar 0.9: {} passages {:?}, ended at {}, clogs {clogs:?}",
        narrow.rows.len(),
        narrow.rows.iter().map(|p| p.0).collect::<Vec<_>>(),
        narrow.summary.steps_done
    );
    let end = narrow.summary.steps_done;
    assert!(end < 1500 + 6 * 1500, "the blocked gap ends the run early");
    let last = clogs.last().expect("a clog");
    assert_eq!(last.cleared_step, None, "the clog that ended the run holds");
    assert_eq!(narrow.rows.last().map(|p| p.0), Some(last.step));
    // Its avalanche: the passages since the previous clog cleared (or step 0).
    let from = clogs
        .iter()
        .rev()
        .nth(1)
        .and_then(|c| c.cleared_step)
        .unwrap_or(0);
    let s = narrow
        .rows
        .iter()
        .filter(|p| p.0 >= from && p.0 <= last.step)
        .count() as u64;
    assert_eq!(last.passed_before, s);
    // The run ends at the first guarded step (run.check_every = 100) after the warm-up at
    // which the stop exceeds 10 mean passage intervals.
    let steps: Vec<u64> = narrow.rows.iter().map(|p| p.0).collect();
    let limit = 10.0 * mean_interval(&steps, ClogRule { intervals: 10.0 }).unwrap();
    assert!((end - last.step) as f64 > limit, "ended at {end}");
    let before = end - 100;
    assert!(
        before <= 1500 || (before - last.step) as f64 <= limit,
        "ended late: {end}"
    );
}

#[test]
fn max_passages_ends_the_run_once_that_many_have_passed() {
    let r = run(&["flux.until=\"clog\"", "flux.max_passages=5"]);
    eprintln!(
        "ended at {} with {} passages",
        r.summary.steps_done,
        r.rows.len()
    );
    assert!(r.rows.len() >= 5);
    assert!(r.summary.steps_done < 1500 + 3 * 1500);
    // It ends at the first guarded step (run.check_every = 100) at or after the sample that
    // sees the fifth passage, after the warm-up.
    let fifth = r.rows[4].0.max(1510);
    assert_eq!(r.summary.steps_done, fifth.div_ceil(100) * 100);
}
