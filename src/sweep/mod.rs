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
    /// The sweep's case names by index, from its `sweep-plan.json` (empty when the folder has
    /// none: a sweep written before the file existed).
    pub planned: Vec<String>,
    /// Indices of the sweep's cases that no source has (a shard not run or not finished):
    /// every planned index without a row, or without `sweep-plan.json` those below the
    /// largest index found.
    pub missing: Vec<usize>,
    /// Shard files read.
    pub sources: Vec<PathBuf>,
    pub plots: PlotReport,
}

impl MergeReport {
    pub fn failed(&self) -> impl Iterator<Item = &ResultRow> {
        self.rows.iter().filter(|r| !r.ok())
    }

    /// `index name` of each missing case (the name when the plan is known).
    pub fn missing_cases(&self) -> Vec<String> {
        self.missing
            .iter()
            .map(|&i| match self.planned.get(i) {
                Some(name) => format!("{i} {name}"),
                None => i.to_string(),
            })
            .collect()
    }
}

/// The best row of every case index found in a sweep folder, and where it came from.
#[derive(Default)]
struct MergedRows {
    /// index → (rank, row, source): higher rank wins. ok: +2; from result.json / error.json: +1.
    best: BTreeMap<usize, (u8, ResultRow, String)>,
    /// The axis keys of the first row, and its source.
    axis_keys: Option<(Vec<String>, String)>,
}

impl MergedRows {
    /// Offers `row` from `source`: kept when it beats the row of its index found so far. Rows
    /// of other axes or of another name at the same index are not of one sweep.
    fn offer(&mut self, row: ResultRow, json: bool, source: String) -> anyhow::Result<()> {
        let keys: Vec<String> = row.axes.iter().map(|(k, _)| k.clone()).collect();
        match &self.axis_keys {
            None => self.axis_keys = Some((keys, source.clone())),
            Some((k, first)) if *k != keys => bail!(
                "{source} has the axes [{}] but {first} has [{}]: not one sweep",
                keys.join(", "),
                k.join(", ")
            ),
            _ => {}
        }
        let rank = 2 * u8::from(row.ok()) + u8::from(json);
        match self.best.get(&row.index) {
            Some((_, old, old_src)) if old.name != row.name => bail!(
                "case {} is `{}` in {old_src} but `{}` in {source}: not one sweep",
                row.index,
                old.name,
                row.name
            ),
            Some((r, _, _)) if *r >= rank => {}
            _ => {
                self.best.insert(row.index, (rank, row, source));
            }
        }
        Ok(())
    }
}

/// The `results-shard-*.csv` files of a sweep folder, sorted.
fn shard_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read the sweep folder {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("results-shard-") && n.ends_with(".csv"))
        })
        .collect();
    files.sort();
    Ok(files)
}

/// Offers the `result.json` (or a case's `error.json`) of every folder in `dir/cases`.
fn offer_case_folders(dir: &Path, merged: &mut MergedRows) -> anyhow::Result<()> {
    let cases = dir.join("cases");
    if !cases.is_dir() {
        return Ok(());
    }
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&cases)
        .with_context(|| format!("cannot read {}", cases.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    for d in dirs {
        let (result, error) = (d.join(RESULT_FILE), d.join(ERROR_FILE));
        if let Some(r) = read_json::<CaseResult>(&result) {
            merged.offer(ResultRow::from(&r), true, result.display().to_string())?;
        } else if let Some(f) = read_json::<FailedRun>(&error).filter(|f| f.index.is_some()) {
            merged.offer(ResultRow::from(&f), true, error.display().to_string())?;
        }
    }
    Ok(())
}

/// The indices of `planned` (or, without a plan, below the largest one in `rows`) that no row
/// has; a row outside the plan, or named otherwise, is not of this sweep.
fn missing_indices(
    rows: &[ResultRow],
    planned: &[String],
    plan_file: &Path,
) -> anyhow::Result<Vec<usize>> {
    let have: std::collections::BTreeSet<usize> = rows.iter().map(|r| r.index).collect();
    if planned.is_empty() {
        let last = rows.last().map_or(0, |r| r.index);
        return Ok((0..last).filter(|i| !have.contains(i)).collect());
    }
    for r in rows {
        match planned.get(r.index) {
            Some(name) if *name == r.name => {}
            other => bail!(
                "case {} `{}` is not case {} of {} ({}): not one sweep",
                r.index,
                r.name,
                r.index,
                plan_file.display(),
                other.map_or_else(
                    || format!("it has {} cases", planned.len()),
                    |n| format!("`{n}`")
                )
            ),
        }
    }
    Ok((0..planned.len()).filter(|i| !have.contains(i)).collect())
}

/// `rockflow sweep --merge DIR`: the union of every `results-shard-*.csv` and every
/// `cases/*/result.json` (and `error.json`) in `dir`, one row per case index, written to
/// `dir/results.csv` sorted by index, then the plots in `dir/plots/`. Where a case appears
/// more than once, a successful row beats a failed one, and a result.json beats a CSV row.
/// The sweep's cases come from `dir/sweep-plan.json`: the report names those without a row
/// ([`MergeReport::missing`]), trailing ones too.
pub fn merge(dir: &Path) -> anyhow::Result<MergeReport> {
    let mut merged = MergedRows::default();
    let sources = shard_files(dir)?;
    for f in &sources {
        for row in read_csv(f)?.rows {
            merged.offer(row, false, f.display().to_string())?;
        }
    }
    offer_case_folders(dir, &mut merged)?;
    if merged.best.is_empty() {
        bail!(
            "{}: no results-shard-*.csv and no cases/*/result.json to merge",
            dir.display()
        );
    }
    let keys = merged.axis_keys.map(|(k, _)| k).unwrap_or_default();
    let rows: Vec<ResultRow> = merged.best.into_values().map(|(_, r, _)| r).collect();
    let plan_file = dir.join(results::PLAN_FILE);
    let planned = read_json::<results::PlanRecord>(&plan_file).map_or(Vec::new(), |p| p.cases);
    let missing = missing_indices(&rows, &planned, &plan_file)?;
    let report = MergeReport {
        results_csv: dir.join("results.csv"),
        planned,
        missing,
        sources,
        ..Default::default()
    };
    results::write_csv(&report.results_csv, &keys, &rows)?;
    let table = ResultsTable {
        axis_keys: keys,
        rows,
    };
    let plots = make_plots(&table, &dir.join("plots"))?;
    summary::write(&table, dir)?;
    write_findings(&table, dir)?;
    Ok(MergeReport {
        rows: table.rows,
        plots,
        ..report
    })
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
