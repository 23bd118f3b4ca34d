//! Running a sweep: references first, then cases, each by a pool of `jobs` workers; skipping
//! what is already done; recording failures without stopping; rewriting results.csv.

use super::plots::{make_plots, PlotReport};
use super::results::{
    csv_path, read_json, write_csv, CaseResult, FailedRun, PlanRecord, ReferenceResult, ResultRow,
    ResultsTable, ERROR_FILE, PLAN_FILE, RESULT_FILE,
};
use super::spec::{PlannedCase, PlannedReference, Shard, SweepError, SweepPlan, SweepSpec};
use crate::case::{BackendChoice, Case};
use crate::output::atomic::{write_atomic, write_json_atomic};
use crate::passing::{passing_factor, FluxStats, Hydraulic, PassingResult, References};
use anyhow::Context;
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Runs one case (or reference) and returns its flux statistics. `out_dir` exists and is
/// empty apart from `case.toml`; the runner writes its own outputs there. A case gets its
/// no-rock, hydraulic and open-channel references' fluxes (for summary.json's `passing`), a
/// reference
/// none. A run that ended unstable should return an [`UnstableRun`] error, so the sweep
/// records it as "unstable".
pub trait CaseRunner: Sync {
    fn run(
        &self,
        case: &Case,
        case_file: &Path,
        references: References<'_>,
        out_dir: &Path,
    ) -> anyhow::Result<FluxStats>;

    /// The [`batch_key`] of a case as this runner will run it.
    fn batch_key(&self, case: &Case) -> String {
        batch_key(case, None)
    }

    /// Runs a batch of cases of one [`batch_key`] (`--batch K`); one result per run, in order.
    /// By default one after another with [`CaseRunner::run`].
    fn run_batch(&self, runs: &[BatchRun<'_>]) -> Vec<anyhow::Result<FluxStats>> {
        runs.iter()
            .map(|r| self.run(r.case, r.case_file, r.references, r.out_dir))
            .collect()
    }
}

/// One run of a [`CaseRunner::run_batch`].
#[derive(Clone, Copy)]
pub struct BatchRun<'a> {
    pub case: &'a Case,
    pub case_file: &'a Path,
    pub references: References<'a>,
    pub out_dir: &'a Path,
}

/// What two runs must share to be stepped in one batch: the grid size and the compiled
/// variant of the solver (backend, precision, collision operator, rheology, walls). Runs of
/// different keys go into separate batches.
pub fn batch_key(case: &Case, backend: Option<BackendChoice>) -> String {
    format!(
        "{}x{} {:?} {:?} {:?} {:?} x:{:?} y:{:?}",
        case.domain.nx,
        case.domain.ny,
        backend.unwrap_or(case.run.backend),
        case.run.precision,
        case.run.collision,
        case.fluid.rheology_kind(),
        case.boundary.x,
        case.boundary.y
    )
}

/// Splits `tasks` into batches of at most `batch` tasks of one [`batch_key`], in order of
/// first appearance of each key.
fn make_batches<T: Copy>(tasks: &[T], batch: usize, key: impl Fn(&T) -> String) -> Vec<Vec<T>> {
    let mut groups: Vec<(String, Vec<T>)> = Vec::new();
    for t in tasks {
        let k = key(t);
        match groups.iter_mut().find(|(g, _)| *g == k) {
            Some((_, v)) => v.push(*t),
            None => groups.push((k, vec![*t])),
        }
    }
    groups
        .into_iter()
        .flat_map(|(_, v)| {
            v.chunks(batch.max(1))
                .map(<[T]>::to_vec)
                .collect::<Vec<_>>()
        })
        .collect()
}

/// A run that went unstable (status "unstable" in results.csv).
#[derive(Debug, thiserror::Error)]
#[error("unstable: {message}")]
pub struct UnstableRun {
    pub message: String,
}

/// A run stopped by SIGINT/SIGTERM after writing its checkpoint (status "interrupted" in
/// results.csv; the next sweep resumes it).
#[derive(Debug, thiserror::Error)]
#[error("interrupted: {message}")]
pub struct InterruptedRun {
    pub message: String,
}

/// The sweep stopped on a signal: the runs in flight were checkpointed and marked
/// "interrupted", the rest not started. The process exits with 128 + `signal`.
#[derive(Debug, thiserror::Error)]
#[error("sweep interrupted by {}: running cases were checkpointed and marked \"interrupted\"; run the same sweep again to resume them", crate::run::signals::name(*.signal))]
pub struct SweepInterrupted {
    pub signal: i32,
}

/// The real runner: [`crate::passing::run_flux`] without a progress display; a case folder
/// holding a checkpoint is resumed from it.
pub struct SimulationRunner {
    /// `None`: each case's own `run.backend`.
    pub backend: Option<BackendChoice>,
}

impl CaseRunner for SimulationRunner {
    fn run(
        &self,
        case: &Case,
        case_file: &Path,
        references: References<'_>,
        out_dir: &Path,
    ) -> anyhow::Result<FluxStats> {
        let backend = self.backend.unwrap_or(case.run.backend);
        let (summary, stats) = crate::passing::run_flux(
            case,
            case_file,
            backend,
            references,
            &sweep_run_options(out_dir),
        )?;
        outcome_of(summary, stats)
    }

    fn batch_key(&self, case: &Case) -> String {
        batch_key(case, self.backend)
    }

    fn run_batch(&self, runs: &[BatchRun<'_>]) -> Vec<anyhow::Result<FluxStats>> {
        let flux_runs: Vec<crate::passing::FluxRun<'_>> = runs
            .iter()
            .map(|r| crate::passing::FluxRun {
                case: r.case,
                case_file: r.case_file,
                backend: self.backend.unwrap_or(r.case.run.backend),
                references: r.references,
                opts: sweep_run_options(r.out_dir),
            })
            .collect();
        crate::passing::run_flux_batch(&flux_runs)
            .into_iter()
            .map(|r| r.and_then(|(summary, stats)| outcome_of(summary, stats)))
            .collect()
    }
}

/// A sweep's run in `out_dir`: no progress display; resumed when a checkpoint is there.
fn sweep_run_options(out_dir: &Path) -> crate::simulation::RunOptions {
    crate::simulation::RunOptions {
        out_dir: out_dir.to_path_buf(),
        progress: false,
        resume: crate::run::checkpoint::exists(out_dir),
        interrupt_at: None,
    }
}

/// The fluxes of a completed run; an unstable or interrupted one as its typed error.
fn outcome_of(summary: crate::simulation::Summary, stats: FluxStats) -> anyhow::Result<FluxStats> {
    use crate::simulation::Status;
    match summary.status {
        Status::Completed => Ok(stats),
        Status::Unstable => Err(UnstableRun {
            message: summary.message,
        }
        .into()),
        Status::Error => anyhow::bail!("{}", summary.message),
        Status::Interrupted => Err(InterruptedRun {
            message: summary.message,
        }
        .into()),
    }
}

/// How to run a sweep.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// Runs in flight at once (≥ 1). Each gets a rayon pool of max(1, cores / jobs) threads.
    pub jobs: usize,
    /// Run only this shard's cases (and the references they need).
    pub shard: Option<Shard>,
    /// Show a progress bar (terminal) or periodic lines (otherwise) on stderr.
    pub progress: bool,
    /// Make the plots at the end (never for a shard: its data is partial).
    pub plots: bool,
    /// Runs stepped together as one batch (`--batch K`); `None`: the sweep file's `batch`.
    pub batch: Option<usize>,
}

impl Default for SweepOptions {
    fn default() -> Self {
        Self {
            jobs: 1,
            shard: None,
            progress: false,
            plots: true,
            batch: None,
        }
    }
}

/// What a sweep did.
#[derive(Clone, Debug, Default)]
pub struct SweepReport {
    /// Cases of this shard (all cases without a shard).
    pub cases: usize,
    pub cases_run: usize,
    /// Cases whose result.json was already there.
    pub cases_reused: usize,
    /// References needed by this shard's cases.
    pub references: usize,
    pub references_run: usize,
    pub references_reused: usize,
    /// Hydraulic references (the rocks, no moving discs) needed by this shard's cases.
    pub hydraulic: usize,
    pub hydraulic_run: usize,
    pub hydraulic_reused: usize,
    /// Open-channel references (no rocks, no moving discs) needed by this shard's cases.
    pub open: usize,
    pub open_run: usize,
    pub open_reused: usize,
    /// Cases whose result.json was there but whose passing factors were recomputed, from
    /// their own fluxes and the references (a result written before the open-channel
    /// reference existed). Counted in `cases_reused` too.
    pub cases_repassed: usize,
    /// Rows of the failed cases (status "error" or "unstable", with the message).
    pub failed: Vec<ResultRow>,
    /// (id, message) of failed references (hydraulic ones as `hydraulic <id>`, open-channel
    /// ones as `open <id>`).
    pub failed_references: Vec<(String, String)>,
    pub results_csv: PathBuf,
    pub plots: PlotReport,
}

impl SweepReport {
    /// Whether any run failed (the exit code is then nonzero).
    pub fn any_failed(&self) -> bool {
        !self.failed.is_empty() || !self.failed_references.is_empty()
    }
}

/// The folder of a case.
pub fn case_dir(out: &Path, case: &PlannedCase) -> PathBuf {
    out.join("cases").join(&case.name)
}

/// The folder of a no-rock reference.
pub fn reference_dir(out: &Path, r: &PlannedReference) -> PathBuf {
    out.join(RefKind::NoRock.folder()).join(&r.id)
}

/// The folder of a hydraulic reference.
pub fn hydraulic_dir(out: &Path, r: &PlannedReference) -> PathBuf {
    out.join(RefKind::Hydraulic.folder()).join(&r.id)
}

/// The folder of an open-channel reference.
pub fn open_dir(out: &Path, r: &PlannedReference) -> PathBuf {
    out.join(RefKind::Open.folder()).join(&r.id)
}

/// The three kinds of reference run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum RefKind {
    /// The rocks removed (Eq 14).
    NoRock,
    /// The rocks kept, no moving discs.
    Hydraulic,
    /// Neither rocks nor moving discs.
    Open,
}

impl RefKind {
    /// The folder under the sweep's output folder.
    fn folder(self) -> &'static str {
        match self {
            RefKind::NoRock => "references",
            RefKind::Hydraulic => "hydraulic",
            RefKind::Open => "open",
        }
    }

    /// The name in progress lines and failure messages.
    fn label(self, r: &PlannedReference) -> String {
        match self {
            RefKind::NoRock => format!("reference {}", r.id),
            RefKind::Hydraulic => format!("hydraulic {}", r.id),
            RefKind::Open => format!("open {}", r.id),
        }
    }
}

/// A usable reference result in `dir`: parses and is of this reference text.
fn done_reference(dir: &Path, r: &PlannedReference) -> Option<ReferenceResult> {
    read_json::<ReferenceResult>(&dir.join(RESULT_FILE)).filter(|x| x.case_hash == r.hash)
}

/// A usable case result in `dir`: parses and is of this case text.
fn done_case(dir: &Path, c: &PlannedCase) -> Option<CaseResult> {
    read_json::<CaseResult>(&dir.join(RESULT_FILE)).filter(|x| x.case_hash == c.hash)
}

/// Loads the sweep file, runs what is not done yet and writes results.csv (and, without a
/// shard, the plots). Bad input ([`SweepError`]) is reported before anything runs. Failed runs
/// do not stop the sweep: they are in the report (and results.csv) instead.
pub fn run_sweep(
    spec_path: &Path,
    out: &Path,
    opts: &SweepOptions,
    runner: &dyn CaseRunner,
) -> anyhow::Result<SweepReport> {
    if opts.jobs == 0 {
        return Err(SweepError::Options("--jobs must be at least 1".into()).into());
    }
    let plan = SweepSpec::load(spec_path)?.plan()?;
    run_plan(&plan, out, opts, runner)
}

/// [`run_sweep`] of an already expanded plan.
pub fn run_plan(
    plan: &SweepPlan,
    out: &Path,
    opts: &SweepOptions,
    runner: &dyn CaseRunner,
) -> anyhow::Result<SweepReport> {
    let selected: Vec<&PlannedCase> = plan
        .cases
        .iter()
        .filter(|c| opts.shard.is_none_or(|s| s.contains(c.index)))
        .collect();
    let needed = needed_references(&selected);
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    // Before anything in the folder is touched: a live sweep there keeps it.
    let _lock = super::lock::acquire(out, opts.shard)?;
    let record = PlanRecord {
        cases: plan.cases.iter().map(|c| c.name.clone()).collect(),
    };
    write_json_atomic(&out.join(PLAN_FILE), &record)?;

    let count = |k: RefKind| needed.iter().filter(|n| n.0 == k).count();
    let mut report = SweepReport {
        cases: selected.len(),
        references: count(RefKind::NoRock),
        hydraulic: count(RefKind::Hydraulic),
        open: count(RefKind::Open),
        results_csv: csv_path(out, opts.shard),
        ..Default::default()
    };
    let (mut ref_flux, ref_todo) = done_references(out, plan, &needed, &mut report);
    let done = done_cases(out, plan, &selected, &mut report);
    let progress = Progress::new(
        (needed.len() + selected.len()) as u64,
        (report.references_reused
            + report.hydraulic_reused
            + report.open_reused
            + report.cases_reused) as u64,
        opts.progress,
    );
    let sweep = SweepRun {
        plan,
        out,
        runner,
        jobs: opts.jobs.max(1),
        // Without --batch, each run alone in plan order.
        batch: opts.batch.unwrap_or(plan.spec.batch).max(1),
        progress: &progress,
        rows: Mutex::new(done.rows),
        axis_keys: plan.spec.column_keys(),
        csv_file: report.results_csv.clone(),
    };
    sweep.run_references(&ref_todo, &mut ref_flux, &mut report)?;
    let mut case_todo = done.todo;
    case_todo.extend(sweep.repass_cases(done.repass, &ref_flux, &mut report));
    let outcomes = sweep.run_cases(&case_todo, &ref_flux)?;
    progress.done();
    report.cases_run = outcomes.len();
    report.failed = outcomes.into_iter().filter(|r| !r.ok()).collect();
    report.failed.sort_by_key(|r| r.index);
    sweep.write_rows()?;

    if opts.plots && opts.shard.is_none() {
        let table = ResultsTable {
            axis_keys: sweep.axis_keys,
            rows: sweep.rows.into_inner().unwrap().into_values().collect(),
        };
        report.plots = make_plots(&table, &out.join("plots"))?;
        super::summary::write(&table, out)?;
        super::write_findings(&table, out)?;
    }
    Ok(report)
}

/// The reference runs that `selected` cases need, each once as (kind, index into the plan's
/// list of that kind): the no-rock ones, then the hydraulic, then the open-channel ones.
fn needed_references(selected: &[&PlannedCase]) -> Vec<(RefKind, usize)> {
    let of_kind = |kind: RefKind, index: fn(&PlannedCase) -> usize| {
        let mut v: Vec<usize> = selected.iter().map(|c| index(c)).collect();
        v.sort_unstable();
        v.dedup();
        v.into_iter().map(move |r| (kind, r))
    };
    of_kind(RefKind::NoRock, |c| c.reference)
        .chain(of_kind(RefKind::Hydraulic, |c| c.hydraulic))
        .chain(of_kind(RefKind::Open, |c| c.open))
        .collect()
}

/// The planned reference of a (kind, index).
fn planned_reference(plan: &SweepPlan, (kind, r): (RefKind, usize)) -> &PlannedReference {
    match kind {
        RefKind::NoRock => &plan.references[r],
        RefKind::Hydraulic => &plan.hydraulic[r],
        RefKind::Open => &plan.open[r],
    }
}

impl SweepReport {
    /// Counts a reference of `kind` as reused (its result was there) or as run.
    fn tally_reference(&mut self, kind: RefKind, reused: bool) {
        let n = match (kind, reused) {
            (RefKind::NoRock, true) => &mut self.references_reused,
            (RefKind::Hydraulic, true) => &mut self.hydraulic_reused,
            (RefKind::Open, true) => &mut self.open_reused,
            (RefKind::NoRock, false) => &mut self.references_run,
            (RefKind::Hydraulic, false) => &mut self.hydraulic_run,
            (RefKind::Open, false) => &mut self.open_run,
        };
        *n += 1;
    }
}

/// The references already done in `out` (their fluxes, counted as reused) and those to run.
fn done_references(
    out: &Path,
    plan: &SweepPlan,
    needed: &[(RefKind, usize)],
    report: &mut SweepReport,
) -> (RefFluxes, Vec<(RefKind, usize)>) {
    let mut ref_flux = RefFluxes::new();
    let mut todo = Vec::new();
    for &n in needed {
        let pr = planned_reference(plan, n);
        match done_reference(&out.join(n.0.folder()).join(&pr.id), pr) {
            Some(res) => {
                ref_flux.insert(n, Ok(res.flux));
                report.tally_reference(n.0, true);
            }
            None => todo.push(n),
        }
    }
    (ref_flux, todo)
}

/// What a sweep finds of its cases in `out`.
struct DoneCases<'a> {
    /// Rows of the done cases, by index.
    rows: BTreeMap<usize, ResultRow>,
    /// Cases to run.
    todo: Vec<&'a PlannedCase>,
    /// Done cases whose passing factors predate their open-channel reference.
    repass: Vec<(&'a PlannedCase, CaseResult)>,
}

/// Sorts `selected` into done cases (counted as reused), cases to run and done cases whose
/// passing factors are to be recomputed.
fn done_cases<'a>(
    out: &Path,
    plan: &SweepPlan,
    selected: &[&'a PlannedCase],
    report: &mut SweepReport,
) -> DoneCases<'a> {
    let mut done = DoneCases {
        rows: BTreeMap::new(),
        todo: Vec::new(),
        repass: Vec::new(),
    };
    for &c in selected {
        let dir = case_dir(out, c);
        match done_case(&dir, c).map(|res| placed(&dir, c, res)) {
            Some(res) if res.open != plan.open[c.open].id => done.repass.push((c, res)),
            Some(res) => {
                done.rows.insert(c.index, ResultRow::from(&res));
            }
            None => {
                done.todo.push(c);
                continue;
            }
        }
        report.cases_reused += 1;
    }
    done
}

/// A sweep in progress: what its reference and case batches share.
struct SweepRun<'a> {
    plan: &'a SweepPlan,
    out: &'a Path,
    runner: &'a dyn CaseRunner,
    jobs: usize,
    /// Runs of one batch key stepped together (1: each alone).
    batch: usize,
    progress: &'a Progress,
    /// The rows of results.csv so far, by index.
    rows: Mutex<BTreeMap<usize, ResultRow>>,
    axis_keys: Vec<String>,
    csv_file: PathBuf,
}

impl SweepRun<'_> {
    /// Rewrites results.csv with the rows so far.
    fn write_rows(&self) -> anyhow::Result<()> {
        let rows: Vec<ResultRow> = self.rows.lock().unwrap().values().cloned().collect();
        write_csv(&self.csv_file, &self.axis_keys, &rows)
    }

    /// Task indices `0..n` in batches of at most `batch` of one key.
    fn batches(&self, n: usize, key: &dyn Fn(usize) -> String) -> Vec<Vec<usize>> {
        let tasks: Vec<usize> = (0..n).collect();
        if self.batch == 1 {
            tasks.iter().map(|&t| vec![t]).collect()
        } else {
            make_batches(&tasks, self.batch, |&t| key(t))
        }
    }

    /// Runs the references `todo` and records each one's flux (or failure message) in
    /// `ref_flux` and the report.
    fn run_references(
        &self,
        todo: &[(RefKind, usize)],
        ref_flux: &mut RefFluxes,
        report: &mut SweepReport,
    ) -> anyhow::Result<()> {
        let tasks: Vec<(RefKind, &PlannedReference)> = todo
            .iter()
            .map(|&n| (n.0, planned_reference(self.plan, n)))
            .collect();
        let batches = self.batches(tasks.len(), &|t| self.runner.batch_key(&tasks[t].1.case));
        let base_file = self.plan.spec.base.as_path();
        let batch_outcomes = run_pool(self.jobs, &batches, &|b: &Vec<usize>| {
            let refs: Vec<(RefKind, &PlannedReference)> = b.iter().map(|&t| tasks[t]).collect();
            let labels: Vec<String> = refs.iter().map(|(kind, r)| kind.label(r)).collect();
            labels.iter().for_each(|l| self.progress.start(l));
            let res = run_reference_batch(self.out, &refs, base_file, self.runner);
            for (l, r) in labels.iter().zip(&res) {
                self.progress.finish(l, r.is_ok());
            }
            res
        })?;
        let mut outcomes: Vec<Option<Result<FluxStats, String>>> =
            tasks.iter().map(|_| None).collect();
        for (b, res) in batches.iter().zip(batch_outcomes) {
            for (&t, r) in b.iter().zip(res) {
                outcomes[t] = Some(r);
            }
        }
        for kind in [RefKind::NoRock, RefKind::Hydraulic, RefKind::Open] {
            // Empty unless a killed run left a folder there.
            let _ = std::fs::remove_dir(self.out.join(kind.folder()).join(".partial"));
        }
        for ((&n, (kind, planned)), outcome) in todo.iter().zip(&tasks).zip(outcomes) {
            report.tally_reference(*kind, false);
            let outcome = outcome.expect("every reference ran");
            if let Err(msg) = &outcome {
                report
                    .failed_references
                    .push((kind.label(planned), msg.clone()));
            }
            ref_flux.insert(n, outcome);
        }
        Ok(())
    }

    /// Recomputes the passing factors of done cases against the references; returns those
    /// whose references failed, to run again (and fail with them).
    fn repass_cases<'c>(
        &self,
        repass: Vec<(&'c PlannedCase, CaseResult)>,
        ref_flux: &RefFluxes,
        report: &mut SweepReport,
    ) -> Vec<&'c PlannedCase> {
        let mut again = Vec::new();
        for (c, res) in repass {
            let refs = case_references(self.plan, ref_flux, c);
            match repassed(&case_dir(self.out, c), c, res, refs) {
                Some(res) => {
                    self.rows
                        .lock()
                        .unwrap()
                        .insert(c.index, ResultRow::from(&res));
                    report.cases_repassed += 1;
                }
                None => again.push(c),
            }
        }
        again
    }

    /// Runs the cases `todo`, rewriting results.csv after each batch; returns their rows.
    fn run_cases(
        &self,
        todo: &[&PlannedCase],
        ref_flux: &RefFluxes,
    ) -> anyhow::Result<Vec<ResultRow>> {
        let csv_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
        let batches = self.batches(todo.len(), &|t| self.runner.batch_key(&todo[t].case));
        let batch_rows = run_pool(self.jobs, &batches, &|b: &Vec<usize>| {
            let cases: Vec<&PlannedCase> = b.iter().map(|&t| todo[t]).collect();
            let rows_out = self.case_batch(&cases, ref_flux);
            {
                let mut all = self.rows.lock().unwrap();
                for row in &rows_out {
                    all.insert(row.index, row.clone());
                }
            }
            if let Err(e) = self.write_rows() {
                csv_error.lock().unwrap().get_or_insert(e);
            }
            rows_out
        })?;
        if let Some(e) = csv_error.into_inner().unwrap() {
            return Err(e);
        }
        Ok(batch_rows.into_iter().flatten().collect())
    }

    /// One batch of cases: those whose references failed are recorded as failed without
    /// running, the rest run together.
    fn case_batch(&self, cases: &[&PlannedCase], ref_flux: &RefFluxes) -> Vec<ResultRow> {
        let mut rows_out: Vec<ResultRow> = Vec::new();
        let mut runnable: Vec<CaseTask<'_>> = Vec::new();
        for &c in cases {
            match case_references(self.plan, ref_flux, c) {
                Ok((refs, fluxes)) => runnable.push(CaseTask {
                    case: c,
                    refs,
                    fluxes,
                }),
                Err((refs, msg)) => {
                    let row = record_failure(&case_dir(self.out, c), c, refs, "error", msg, 0.0);
                    self.progress.finish(&c.name, false);
                    rows_out.push(row);
                }
            }
        }
        runnable
            .iter()
            .for_each(|t| self.progress.start(&t.case.name));
        let base_file = self.plan.spec.base.as_path();
        let ran = run_case_batch(self.out, &runnable, base_file, self.runner);
        for (t, row) in runnable.iter().zip(&ran) {
            self.progress.finish(&t.case.name, row.ok());
        }
        rows_out.extend(ran);
        rows_out
    }
}

/// Runs `f` on every task with `jobs` worker threads pulling from a shared queue; each worker
/// runs its tasks inside its own rayon pool of max(1, cores / jobs) threads, so a CPU solver's
/// `par_chunks_mut` uses that pool. Results are in task order.
fn run_pool<T: Sync, R: Send>(
    jobs: usize,
    tasks: &[T],
    f: &(dyn Fn(&T) -> R + Sync),
) -> anyhow::Result<Vec<R>> {
    if tasks.is_empty() {
        return Ok(Vec::new());
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / jobs).max(1);
    let workers = jobs.min(tasks.len());
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<R>>> = Mutex::new((0..tasks.len()).map(|_| None).collect());
    let errors: Mutex<Vec<String>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for w in 0..workers {
            let (next, results, errors) = (&next, &results, &errors);
            s.spawn(move || {
                let pool = match rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .thread_name(move |i| format!("sweep-{w}-{i}"))
                    .build()
                {
                    Ok(p) => p,
                    Err(e) => {
                        errors.lock().unwrap().push(e.to_string());
                        return;
                    }
                };
                // After SIGINT/SIGTERM no new run starts.
                while crate::run::signals::pending().is_none() {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    if i >= tasks.len() {
                        break;
                    }
                    let r = pool.install(|| f(&tasks[i]));
                    results.lock().unwrap()[i] = Some(r);
                }
            });
        }
    });
    if let Some(signal) = crate::run::signals::pending() {
        return Err(SweepInterrupted { signal }.into());
    }
    let results = results.into_inner().unwrap();
    if results.iter().any(Option::is_none) {
        anyhow::bail!(
            "cannot start the sweep workers: {}",
            errors.into_inner().unwrap().join("; ")
        );
    }
    Ok(results.into_iter().map(Option::unwrap).collect())
}

/// Runs a batch of `n` runs and turns each error into (status, message); a panic fails every
/// run of the batch with its message.
#[allow(clippy::type_complexity)]
fn guarded_batch(
    n: usize,
    run: impl FnOnce() -> Vec<anyhow::Result<FluxStats>>,
) -> Vec<Result<FluxStats, (String, String)>> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)) {
        Ok(results) => results
            .into_iter()
            .map(|r| {
                r.map_err(|e| {
                    let status = if e.downcast_ref::<UnstableRun>().is_some() {
                        "unstable"
                    } else if e.downcast_ref::<InterruptedRun>().is_some() {
                        "interrupted"
                    } else {
                        "error"
                    };
                    (status.into(), format!("{e:#}"))
                })
            })
            .collect(),
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            (0..n)
                .map(|_| Err(("error".into(), format!("panicked: {msg}"))))
                .collect()
        }
    }
}

/// Whether every number of `flux` is finite (JSON has no NaN: a non-finite result would be
/// written as null and never read back).
fn flux_finite(flux: &FluxStats) -> bool {
    [flux.q_f, flux.q_s, flux.phi_s_reached]
        .iter()
        .chain(&flux.q_f_windows)
        .chain(&flux.q_s_windows)
        .all(|v| v.is_finite())
}

fn passing_finite(p: &PassingResult) -> bool {
    [
        p.pf,
        p.pf_s,
        p.pf_f,
        p.phi_s_passed,
        p.pf_window_std,
        p.pf_s_window_std,
        p.pf_f_window_std,
    ]
    .iter()
    .chain(p.pf_hyd.iter())
    .chain(p.pf_rel.iter())
    .all(|v| v.is_finite())
}

/// Clears (or creates) a run folder and writes its `case.toml`; a folder with a checkpoint
/// of this very case text is kept, for the runner to resume. Only rockflow's own files go:
/// the run's outputs ([`crate::output::out_dir::remove_stale`]) and the sweep's `case.toml`,
/// result.json and error.json; anything a user put there (notes, a sub-folder) stays.
fn fresh_dir(dir: &Path, text: &str) -> anyhow::Result<()> {
    let same_case = std::fs::read_to_string(dir.join("case.toml")).is_ok_and(|t| t == text);
    if same_case && crate::run::checkpoint::exists(dir) {
        let _ = std::fs::remove_file(dir.join(ERROR_FILE));
        return Ok(());
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    crate::output::out_dir::remove_stale(dir)
        .with_context(|| format!("cannot clear {}", dir.display()))?;
    for own in ["case.toml", RESULT_FILE, ERROR_FILE] {
        match std::fs::remove_file(dir.join(own)) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e).with_context(|| format!("cannot clear {}", dir.display()))
            }
            _ => {}
        }
    }
    write_atomic(&dir.join("case.toml"), text.as_bytes())?;
    Ok(())
}

/// Runs a batch of references, each in a private folder `<root>/.partial/<id>-<pid>-<n>`
/// (root: `references/` or `hydraulic/`) moved to `<root>/<id>` when it is done, so that two
/// shards running the same reference at once never write into one folder (the second to
/// finish keeps the first's result). Returns each one's flux or failure message, in order. A
/// batch of one is run with [`CaseRunner::run`], as without `--batch`.
fn run_reference_batch(
    out: &Path,
    refs: &[(RefKind, &PlannedReference)],
    base_file: &Path,
    runner: &dyn CaseRunner,
) -> Vec<Result<FluxStats, String>> {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let t0 = Instant::now();
    let prepared: Vec<anyhow::Result<PathBuf>> = refs
        .iter()
        .map(|(kind, r)| {
            let partial = out.join(kind.folder()).join(".partial").join(format!(
                "{}-{}-{}",
                r.id,
                std::process::id(),
                COUNTER.fetch_add(1, Ordering::SeqCst)
            ));
            fresh_dir(&partial, &r.text)?;
            Ok(partial)
        })
        .collect();
    let ready: Vec<usize> = (0..refs.len()).filter(|&k| prepared[k].is_ok()).collect();
    let runs: Vec<BatchRun<'_>> = ready
        .iter()
        .map(|&k| BatchRun {
            case: &refs[k].1.case,
            case_file: base_file,
            references: References::default(),
            out_dir: prepared[k].as_ref().expect("ready"),
        })
        .collect();
    let mut outcomes = guarded_batch(runs.len(), || run_batch_or_one(runner, &runs)).into_iter();
    let seconds = t0.elapsed().as_secs_f64();
    refs.iter()
        .zip(prepared)
        .map(|(&(kind, r), partial)| {
            let attempt = partial.and_then(|partial| {
                let outcome = outcomes.next().expect("one outcome per ready run");
                finish_reference(&out.join(kind.folder()), r, &partial, outcome, seconds)
            });
            match attempt {
                Ok(Ok(flux)) => Ok(flux),
                Ok(Err((status, message))) if status == "error" => Err(message),
                Ok(Err((status, message))) => Err(format!("{status}: {message}")),
                Err(e) => Err(format!("{e:#}")),
            }
        })
        .collect()
}

/// A batch of one with [`CaseRunner::run`], a larger one with [`CaseRunner::run_batch`].
fn run_batch_or_one(
    runner: &dyn CaseRunner,
    runs: &[BatchRun<'_>],
) -> Vec<anyhow::Result<FluxStats>> {
    match runs {
        [] => Vec::new(),
        [r] => vec![runner.run(r.case, r.case_file, r.references, r.out_dir)],
        _ => runner.run_batch(runs),
    }
}

/// Checks a finished reference's fluxes, writes its result.json or error.json and moves its
/// private folder into place (or keeps another process's result that got there first).
fn finish_reference(
    root: &Path,
    r: &PlannedReference,
    partial: &Path,
    outcome: Result<FluxStats, (String, String)>,
    seconds: f64,
) -> anyhow::Result<Result<FluxStats, (String, String)>> {
    let final_dir = root.join(&r.id);
    let outcome = outcome.and_then(|flux| {
        if !flux_finite(&flux) {
            Err((
                "error".into(),
                "the reference's fluxes are not finite".into(),
            ))
        } else if flux.q_s + flux.q_f <= 0.0 {
            Err((
                "error".into(),
                format!(
                    "no flow in the reference (Q_s + Q_f = {:e}): the passing factor is undefined",
                    flux.q_s + flux.q_f
                ),
            ))
        } else {
            Ok(flux)
        }
    });
    match &outcome {
        Ok(flux) => write_json_atomic(
            &partial.join(RESULT_FILE),
            &ReferenceResult {
                id: r.id.clone(),
                case_hash: r.hash.clone(),
                flux: flux.clone(),
                seconds,
            },
        )?,
        Err((status, message)) => write_json_atomic(
            &partial.join(ERROR_FILE),
            &FailedRun {
                index: None,
                name: format!("reference {}", r.id),
                axes: Vec::new(),
                reference: r.id.clone(),
                hydraulic: String::new(),
                open: String::new(),
                status: status.clone(),
                message: message.clone(),
                seconds,
            },
        )?,
    }
    // Another process may have finished this reference meanwhile: keep its result.
    if let Some(done) = done_reference(&final_dir, r) {
        let _ = std::fs::remove_dir_all(partial);
        return Ok(Ok(done.flux));
    }
    if final_dir.exists() {
        std::fs::remove_dir_all(&final_dir)
            .with_context(|| format!("cannot clear {}", final_dir.display()))?;
    }
    std::fs::rename(partial, &final_dir).with_context(|| {
        format!(
            "cannot move {} to {}",
            partial.display(),
            final_dir.display()
        )
    })?;
    Ok(outcome)
}

/// A case's three references (or their fluxes): the rocks removed, the rocks without moving
/// discs, and the open channel.
struct Refs<'a, T> {
    no_rock: &'a T,
    hydraulic: &'a T,
    open: &'a T,
}

// By hand: the derive would ask for `T: Copy`.
impl<T> Clone for Refs<'_, T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Refs<'_, T> {}

/// Fluxes of the reference runs, by kind and index into the plan's list of that kind.
type RefFluxes = BTreeMap<(RefKind, usize), Result<FluxStats, String>>;

/// A case's references and, when all three ran, their fluxes; else the first failure's message.
#[allow(clippy::type_complexity)]
fn case_references<'a>(
    plan: &'a SweepPlan,
    ref_flux: &'a RefFluxes,
    c: &PlannedCase,
) -> Result<(Refs<'a, PlannedReference>, Refs<'a, FluxStats>), (Refs<'a, PlannedReference>, String)>
{
    let refs = Refs {
        no_rock: &plan.references[c.reference],
        hydraulic: &plan.hydraulic[c.hydraulic],
        open: &plan.open[c.open],
    };
    let flux = |kind: RefKind, r: usize, planned: &PlannedReference| match &ref_flux[&(kind, r)] {
        Ok(f) => Ok(f),
        Err(msg) => Err(format!("{} failed: {msg}", kind.label(planned))),
    };
    let all = (|| {
        Ok(Refs {
            no_rock: flux(RefKind::NoRock, c.reference, refs.no_rock)?,
            hydraulic: flux(RefKind::Hydraulic, c.hydraulic, refs.hydraulic)?,
            open: flux(RefKind::Open, c.open, refs.open)?,
        })
    })();
    match all {
        Ok(fluxes) => Ok((refs, fluxes)),
        Err(msg) => Err((refs, msg)),
    }
}

/// The passing factors of a case's fluxes against its references' fluxes.
fn passing_of(flux: &FluxStats, refs: Refs<'_, FluxStats>) -> PassingResult {
    passing_factor(
        flux,
        refs.no_rock,
        Some(Hydraulic {
            rocks: refs.hydraulic,
            open: refs.open,
        }),
    )
}

/// A done case's result placed where this plan has it: the plan's index, name and axis values
/// (the result.json of the same case text may come from a sweep with other axes), written
/// back when they changed.
fn placed(dir: &Path, c: &PlannedCase, mut res: CaseResult) -> CaseResult {
    if (res.index, &res.name, &res.axes) != (c.index, &c.name, &c.values) {
        (res.index, res.name, res.axes) = (c.index, c.name.clone(), c.values.clone());
        // Best effort: the row below is right either way.
        let _ = write_json_atomic(&dir.join(RESULT_FILE), &res);
    }
    res
}

/// A done case's result with its passing factors recomputed from its own fluxes and the
/// references', written back to its result.json and summary.json; `None` (run it again) when a
/// reference failed or a file cannot be written.
#[allow(clippy::type_complexity)]
fn repassed(
    dir: &Path,
    c: &PlannedCase,
    mut res: CaseResult,
    refs: Result<
        (Refs<'_, PlannedReference>, Refs<'_, FluxStats>),
        (Refs<'_, PlannedReference>, String),
    >,
) -> Option<CaseResult> {
    let (refs, fluxes) = refs.ok()?;
    let passing = passing_of(&res.flux, fluxes);
    if !passing_finite(&passing) {
        return None;
    }
    res.passing = passing;
    res.reference = refs.no_rock.id.clone();
    res.hydraulic = refs.hydraulic.id.clone();
    res.open = refs.open.id.clone();
    let summary = dir.join("summary.json");
    if let Some(mut v) = read_json::<serde_json::Value>(&summary) {
        v["passing"] = serde_json::to_value(&res.passing).ok()?;
        write_json_atomic(&summary, &v).ok()?;
    }
    write_json_atomic(&dir.join(RESULT_FILE), &res).ok()?;
    debug_assert_eq!(res.case_hash, c.hash);
    Some(res)
}

/// A case to run with its references and their fluxes.
#[derive(Clone, Copy)]
struct CaseTask<'a> {
    case: &'a PlannedCase,
    refs: Refs<'a, PlannedReference>,
    fluxes: Refs<'a, FluxStats>,
}

/// Runs a batch of cases, each in `cases/<name>/` (cleared first, unless it holds a
/// checkpoint of the same case), and returns their rows in order. A batch of one is run with
/// [`CaseRunner::run`], as without `--batch`; in a larger one each row's `seconds` is the
/// batch's.
fn run_case_batch(
    out: &Path,
    tasks: &[CaseTask<'_>],
    base_file: &Path,
    runner: &dyn CaseRunner,
) -> Vec<ResultRow> {
    let t0 = Instant::now();
    let dirs: Vec<PathBuf> = tasks.iter().map(|t| case_dir(out, t.case)).collect();
    let prepared: Vec<anyhow::Result<()>> = tasks
        .iter()
        .zip(&dirs)
        .map(|(t, dir)| fresh_dir(dir, &t.case.text))
        .collect();
    let runs: Vec<BatchRun<'_>> = (0..tasks.len())
        .filter(|&k| prepared[k].is_ok())
        .map(|k| BatchRun {
            case: &tasks[k].case.case,
            case_file: base_file,
            references: References {
                no_rock: Some(tasks[k].fluxes.no_rock),
                hydraulic: Some(tasks[k].fluxes.hydraulic),
                open: Some(tasks[k].fluxes.open),
            },
            out_dir: &dirs[k],
        })
        .collect();
    let mut outcomes = guarded_batch(runs.len(), || run_batch_or_one(runner, &runs)).into_iter();
    let seconds = t0.elapsed().as_secs_f64();
    tasks
        .iter()
        .zip(prepared)
        .zip(&dirs)
        .map(|((t, prepared), dir)| {
            if let Err(e) = prepared {
                return record_failure(dir, t.case, t.refs, "error", format!("{e:#}"), 0.0);
            }
            let outcome = outcomes.next().expect("one outcome per prepared run");
            finish_case(dir, t, outcome, seconds)
        })
        .collect()
}

/// The row of a finished case: its result.json, or error.json when it failed.
fn finish_case(
    dir: &Path,
    t: &CaseTask<'_>,
    outcome: Result<FluxStats, (String, String)>,
    seconds: f64,
) -> ResultRow {
    let (c, refs, fluxes) = (t.case, t.refs, t.fluxes);
    let flux = match outcome {
        Ok(flux) => flux,
        Err((status, message)) => return record_failure(dir, c, refs, &status, message, seconds),
    };
    let passing = passing_of(&flux, fluxes);
    if !flux_finite(&flux) || !passing_finite(&passing) {
        return record_failure(
            dir,
            c,
            refs,
            "error",
            "the fluxes or passing factors are not finite".into(),
            seconds,
        );
    }
    let result = CaseResult {
        index: c.index,
        name: c.name.clone(),
        case_hash: c.hash.clone(),
        reference: refs.no_rock.id.clone(),
        hydraulic: refs.hydraulic.id.clone(),
        open: refs.open.id.clone(),
        axes: c.values.clone(),
        flux,
        passing,
        seconds,
    };
    if let Err(e) = write_json_atomic(&dir.join(RESULT_FILE), &result) {
        return record_failure(dir, c, refs, "error", format!("{e:#}"), seconds);
    }
    ResultRow::from(&result)
}

/// Writes `error.json` into a case folder (best effort) and returns the failed row.
fn record_failure(
    dir: &Path,
    c: &PlannedCase,
    refs: Refs<'_, PlannedReference>,
    status: &str,
    message: String,
    seconds: f64,
) -> ResultRow {
    let failed = FailedRun {
        index: Some(c.index),
        name: c.name.clone(),
        axes: c.values.clone(),
        reference: refs.no_rock.id.clone(),
        hydraulic: refs.hydraulic.id.clone(),
        open: refs.open.id.clone(),
        status: status.into(),
        message,
        seconds,
    };
    let _ = std::fs::remove_file(dir.join(RESULT_FILE));
    let _ = write_json_atomic(&dir.join(ERROR_FILE), &failed);
    ResultRow::from(&failed)
}

/// The sweep's progress: one indicatif bar on a terminal, else a line at most every 30 s and
/// at the end.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    enabled: bool,
    total: u64,
    done: AtomicUsize,
    failed: AtomicUsize,
    start_done: u64,
    running: Mutex<Vec<String>>,
    last_line: Mutex<Instant>,
    started: Instant,
}

impl Progress {
    fn new(total: u64, already: u64, enabled: bool) -> Self {
        let bar = (enabled && std::io::stderr().is_terminal()).then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:40.cyan/blue} {pos}/{len} runs  ETA {eta}  {wide_msg}",
                )
                .expect("valid template"),
            );
            b.set_position(already);
            b
        });
        if enabled && bar.is_none() {
            crate::errln!("sweep: {already}/{total} runs already done");
        }
        Progress {
            bar,
            enabled,
            total,
            done: AtomicUsize::new(already as usize),
            failed: AtomicUsize::new(0),
            start_done: already,
            running: Mutex::new(Vec::new()),
            last_line: Mutex::new(Instant::now()),
            started: Instant::now(),
        }
    }

    fn message(&self) -> String {
        self.running.lock().unwrap().join(", ")
    }

    fn start(&self, name: &str) {
        self.running.lock().unwrap().push(name.to_string());
        if let Some(b) = &self.bar {
            b.set_message(self.message());
        }
    }

    fn finish(&self, name: &str, ok: bool) {
        {
            let mut running = self.running.lock().unwrap();
            if let Some(k) = running.iter().position(|n| n == name) {
                running.remove(k);
            }
        }
        let done = self.done.fetch_add(1, Ordering::SeqCst) as u64 + 1;
        if !ok {
            self.failed.fetch_add(1, Ordering::SeqCst);
            if let Some(b) = &self.bar {
                b.println(format!("failed: {name}"));
            } else if self.enabled {
                crate::errln!("sweep: failed: {name}");
            }
        }
        if let Some(b) = &self.bar {
            b.set_position(done);
            b.set_message(self.message());
        } else if self.enabled {
            let mut last = self.last_line.lock().unwrap();
            if last.elapsed() >= Duration::from_secs(30) || done == self.total {
                *last = Instant::now();
                let fresh = done.saturating_sub(self.start_done).max(1);
                let eta = self.started.elapsed().as_secs_f64() / fresh as f64
                    * (self.total - done) as f64;
                let running = self.message();
                crate::errln!(
                    "sweep: {done}/{} runs done ({} failed), ETA {:.0} s{}{}",
                    self.total,
                    self.failed.load(Ordering::SeqCst),
                    eta,
                    if running.is_empty() {
                        ""
                    } else {
                        ", running: "
                    },
                    running
                );
            }
        }
    }

    fn done(&self) {
        if let Some(b) = &self.bar {
            b.finish_with_message(format!("{} failed", self.failed.load(Ordering::SeqCst)));
        }
    }
}
