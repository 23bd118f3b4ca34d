//! Parameter sweeps (`rockflow sweep`): the paper's §4.1 matrix of single-channel cases
//! (Ar × φ_s × Gn, 135 cases) run with shared no-rock references, resumably, in parallel or in
//! shards, summarised in results.csv and plotted like Figs 10–13. Users' reference:
//! `docs/sweep-format.md`.
//!
//! # Sweep file
//! ```toml
//! base = "single_channel.toml"      # case file, relative to the sweep file
//! set = ["flux.windows=10"]         # optional overrides applied to every case
//! [axes]                            # each key a dotted case path; a bare key means scene.<key>
//! ar = [1.3, 1.5, 1.7, 2.0, 2.5, 3.0, 4.0, 5.0, 6.5, 8.0, 10.0]
//! phi_s = [0.25, 0.35, 0.46]
//! gn = [67, 133, 266]
//! ```
//! The cases are the Cartesian product of the axes in file order, the last axis fastest: case
//! `index` has the value `index / (product of the later axis lengths) % len` of each axis. Each
//! is the base case with `set` and then `path=value` of every axis applied as `--set`
//! overrides, named `key=value` joined by `_` (`ar=1.3_phi_s=0.25_gn=67`; characters other than
//! ASCII letters, digits and `._=+-` become `-`). Every axis value is checked alone against the
//! base case, and then every case, before anything runs; an error names the sweep file, the
//! axis key and value, and the case error.
//!
//! # References
//! A case's reference is [`crate::passing::reference_case`]: the rocks removed (a porous
//! scene: no narrow channel), regenerated, with the single channel's unused `scene.ar` reset.
//! Cases whose reference has the same canonical TOML
//! (`toml::to_string`) share one reference run in `references/<hash>/`; the paper's matrix needs
//! 9, one per (φ_s, Gn). References run first, then the cases, each in `cases/<name>/`.
//!
//! # Resuming
//! A finished run writes `result.json` (atomically) in its folder, holding the hash of its
//! canonical case text. A run whose result.json parses and matches its case is not rerun, so a
//! killed sweep, started again, continues where it stopped; a changed base case or `set` reruns
//! what it changed. Anything else (no result.json, a failed run's `error.json`) is rerun from
//! an emptied folder. A sweep holds a lock file in its folder ([`lock`]): a second sweep into
//! a folder that a live sweep holds refuses at once and deletes nothing. A reference runs in `references/.partial/<id>-<pid>-<n>/` and is moved
//! into place when done, so shards sharing an output folder may both run one reference (the
//! later keeps the earlier's result), but never write into one folder. A killed sweep may leave
//! folders in `references/.partial/`; they can be deleted while no sweep runs.
//!
//! # Interruptions
//! SIGINT/SIGTERM stops the sweep: each run in flight writes its checkpoint and is recorded
//! as `interrupted`; no new run starts; the process exits with 128 + the signal number. The
//! next sweep into the folder resumes a case whose folder holds a checkpoint of the same case
//! text (references are run again from the start).
//!
//! # Results
//! `results.csv` (or `results-shard-I-of-N.csv`): one row per case of the run, by index, with
//! the axis values, the [`crate::passing::PassingResult`] fields, status (`ok`, `error`,
//! `unstable`, `interrupted`), seconds, reference id and the error message; rewritten atomically after each
//! case. `--merge` ([`merge`]) joins shard files and case results into `results.csv` and makes
//! the plots ([`plots`]) in `plots/`.

pub mod findings;
pub mod lock;
pub mod plots;
pub mod results;
pub mod runner;
pub mod spec;
pub mod stats;
pub mod summary;

#[cfg(test)]
mod tests;

pub use plots::{make_plots, PlotReport, PLOT_FILES};
pub use results::{ResultRow, ResultsTable};
pub use runner::{
    run_plan, run_sweep, CaseRunner, InterruptedRun, SimulationRunner, SweepInterrupted,
    SweepOptions, SweepReport, UnstableRun,
};
pub use spec::{Shard, SweepError, SweepPlan, SweepSpec};

use anyhow::{bail, Context};
use results::{read_csv, read_json, CaseResult, FailedRun, ERROR_FILE, RESULT_FILE};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What [`merge`] did.
#[derive(Clone, Debug, Default)]
pub struct MergeReport {
    pub results_csv: PathBuf,
    /// All rows, by index.
    pub rows: Vec<ResultRow>,
    /// Indices below the largest one that no source has (a shard not run or not finished).
    pub missing: Vec<usize>,
    /// Shard files read.
    pub sources: Vec<PathBuf>,
    pub plots: PlotReport,
}

impl MergeReport {
    pub fn failed(&self) -> impl Iterator<Item = &ResultRow> {
        self.rows.iter().filter(|r| !r.ok())
    }
}

/// `rockflow sweep --merge DIR`: the union of every `results-shard-*.csv` and every
/// `cases/*/result.json` (and `error.json`) in `dir`, one row per case index, written to
/// `dir/results.csv` sorted by index, then the plots in `dir/plots/`. Where a case appears
/// more than once, a successful row beats a failed one, and a result.json beats a CSV row.
pub fn merge(dir: &Path) -> anyhow::Result<MergeReport> {
    let mut report = MergeReport {
        results_csv: dir.join("results.csv"),
        ..Default::default()
    };
    // (rank, row): higher rank wins. ok: +2; from result.json / error.json: +1.
    let mut best: BTreeMap<usize, (u8, ResultRow, String)> = BTreeMap::new();
    let mut axis_keys: Option<(Vec<String>, String)> = None;
    let mut offer = |row: ResultRow, json: bool, source: String| -> anyhow::Result<()> {
        let keys: Vec<String> = row.axes.iter().map(|(k, _)| k.clone()).collect();
        match &axis_keys {
            None => axis_keys = Some((keys, source.clone())),
            Some((k, first)) if *k != keys => bail!(
                "{source} has the axes [{}] but {first} has [{}]: not one sweep",
                keys.join(", "),
                k.join(", ")
            ),
            _ => {}
        }
        let rank = 2 * u8::from(row.ok()) + u8::from(json);
        match best.get(&row.index) {
            Some((_, old, old_src)) if old.name != row.name => bail!(
                "case {} is `{}` in {old_src} but `{}` in {source}: not one sweep",
                row.index,
                old.name,
                row.name
            ),
            Some((r, _, _)) if *r >= rank => {}
            _ => {
                best.insert(row.index, (rank, row, source));
            }
        }
        Ok(())
    };

    let mut shard_files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read the sweep folder {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("results-shard-") && n.ends_with(".csv"))
        })
        .collect();
    shard_files.sort();
    for f in &shard_files {
        let table = read_csv(f)?;
        for row in table.rows {
            offer(row, false, f.display().to_string())?;
        }
    }
    let cases = dir.join("cases");
    if cases.is_dir() {
        let mut dirs: Vec<PathBuf> = std::fs::read_dir(&cases)
            .with_context(|| format!("cannot read {}", cases.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_dir())
            .collect();
        dirs.sort();
        for d in dirs {
            if let Some(r) = read_json::<CaseResult>(&d.join(RESULT_FILE)) {
                offer(
                    ResultRow::from(&r),
                    true,
                    d.join(RESULT_FILE).display().to_string(),
                )?;
            } else if let Some(f) = read_json::<FailedRun>(&d.join(ERROR_FILE)) {
                if f.index.is_some() {
                    offer(
                        ResultRow::from(&f),
                        true,
                        d.join(ERROR_FILE).display().to_string(),
                    )?;
                }
            }
        }
    }
    if best.is_empty() {
        bail!(
            "{}: no results-shard-*.csv and no cases/*/result.json to merge",
            dir.display()
        );
    }
    let keys = axis_keys.map(|(k, _)| k).unwrap_or_default();
    report.rows = best.into_values().map(|(_, r, _)| r).collect();
    let last = report.rows.last().map_or(0, |r| r.index);
    let have: std::collections::BTreeSet<usize> = report.rows.iter().map(|r| r.index).collect();
    report.missing = (0..last).filter(|i| !have.contains(i)).collect();
    report.sources = shard_files;
    results::write_csv(&report.results_csv, &keys, &report.rows)?;
    let table = ResultsTable {
        axis_keys: keys,
        rows: report.rows.clone(),
    };
    report.plots = make_plots(&table, &dir.join("plots"))?;
    summary::write(&table, dir)?;
    write_findings(&table, dir)?;
    Ok(report)
}

/// Writes `findings.md` (the paper's §4.1 findings checked on `table`) when the table has the
/// axes they need.
pub fn write_findings(table: &ResultsTable, dir: &Path) -> anyhow::Result<()> {
    let e = findings::evaluate(table);
    if !e.literal.is_empty() {
        crate::output::atomic::write_atomic(
            &dir.join("findings.md"),
            findings::evaluation_markdown(&e).as_bytes(),
        )?;
    }
    Ok(())
}
