//! Sweep tests with a fake runner: synthetic fluxes that depend on the case's scene, and a log
//! of every call, so that counts (references shared, resumed runs, shards) can be asserted.

use super::results::{read_csv, CaseResult, ResultRow, ERROR_FILE, RESULT_FILE};
use super::*;
use crate::case::Case;
use crate::passing::{FluxStats, References};
use std::path::Path;
use std::sync::Mutex;

/// What a call of the fake runner ran.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    Case,
    /// The rocks removed.
    NoRock,
    /// The rocks kept, no moving discs (φ_s = 0).
    Hydraulic,
    /// Neither rocks nor moving discs.
    Open,
}

/// One call of the fake runner.
#[derive(Clone, Debug)]
struct Call {
    kind: Kind,
    rocks: bool,
    ar: f64,
    phi_s: f64,
    gn: f64,
    reference: Option<FluxStats>,
    hydraulic: Option<FluxStats>,
    open: Option<FluxStats>,
}

/// How the fake runner misbehaves for a case.
#[derive(Clone, Copy, PartialEq)]
enum Fault {
    None,
    Error,
    Unstable,
    Panic,
}

struct FakeRunner {
    calls: Mutex<Vec<Call>>,
    fault: fn(&Case) -> Fault,
    /// The batch key of every run of each `run_batch` call.
    batches: Mutex<Vec<Vec<String>>>,
}

impl FakeRunner {
    fn new() -> Self {
        Self::failing(|_| Fault::None)
    }
    fn failing(fault: fn(&Case) -> Fault) -> Self {
        FakeRunner {
            calls: Mutex::new(Vec::new()),
            fault,
            batches: Mutex::new(Vec::new()),
        }
    }
    fn calls(&self) -> Vec<Call> {
        self.calls.lock().unwrap().clone()
    }
    fn of_kind(&self, kind: Kind) -> Vec<Call> {
        self.calls()
            .into_iter()
            .filter(|c| c.kind == kind)
            .collect()
    }
    fn case_calls(&self) -> Vec<Call> {
        self.of_kind(Kind::Case)
    }
    fn reference_calls(&self) -> Vec<Call> {
        self.of_kind(Kind::NoRock)
    }
    fn hydraulic_calls(&self) -> Vec<Call> {
        self.of_kind(Kind::Hydraulic)
    }
    fn open_calls(&self) -> Vec<Call> {
        self.of_kind(Kind::Open)
    }
}

/// Synthetic fluxes: references depend on (φ_s, Gn); cases scale them by a factor that grows
/// with Ar (particles more strongly than fluid).
fn fake_flux(case: &Case) -> FluxStats {
    let s = &case.scene;
    let (q_f0, q_s0) = (1.0 + s.gn / 1000.0, s.phi_s);
    let (q_f, q_s) = if s.rocks {
        let k = (s.ar / 10.0).min(1.0);
        (q_f0 * k, q_s0 * k * k)
    } else {
        (q_f0, q_s0)
    };
    FluxStats {
        q_f_windows: vec![q_f * 0.99, q_f * 1.01],
        q_s_windows: vec![q_s * 0.98, q_s * 1.02],
        q_f,
        q_s,
        jammed: (s.phi_s > 0.0).then_some(false),
        phi_s_reached: s.phi_s,
        window: 100,
        ..Default::default()
    }
}

impl CaseRunner for FakeRunner {
    fn run_batch(&self, runs: &[runner::BatchRun<'_>]) -> Vec<anyhow::Result<FluxStats>> {
        let keys = runs.iter().map(|r| self.batch_key(r.case)).collect();
        self.batches.lock().unwrap().push(keys);
        runs.iter()
            .map(|r| self.run(r.case, r.case_file, r.references, r.out_dir))
            .collect()
    }

    fn run(
        &self,
        case: &Case,
        _case_file: &Path,
        references: References<'_>,
        out_dir: &Path,
    ) -> anyhow::Result<FluxStats> {
        let kind = match (case.scene.rocks, case.scene.phi_s) {
            (false, 0.0) => Kind::Open,
            (false, _) => Kind::NoRock,
            (true, 0.0) => Kind::Hydraulic,
            _ => Kind::Case,
        };
        self.calls.lock().unwrap().push(Call {
            kind,
            rocks: case.scene.rocks,
            ar: case.scene.ar,
            phi_s: case.scene.phi_s,
            gn: case.scene.gn,
            reference: references.no_rock.cloned(),
            hydraulic: references.hydraulic.cloned(),
            open: references.open.cloned(),
        });
        assert!(
            out_dir.join("case.toml").is_file(),
            "the run folder has case.toml"
        );
        std::fs::write(out_dir.join("summary.json"), "{}")?;
        match (self.fault)(case) {
            Fault::None => Ok(fake_flux(case)),
            Fault::Error => anyhow::bail!("synthetic failure at Ar = {}", case.scene.ar),
            Fault::Unstable => Err(UnstableRun {
                message: "NaN at step 7".into(),
            }
            .into()),
            Fault::Panic => panic!("synthetic panic"),
        }
    }
}

const BASE: &str = "[scene]\nkind = \"single_channel\"\n\n[flux]\nwindows = 2\n";

/// A temp folder with `base.toml` and `sweep.toml` (with `[axes]` = `axes`).
fn setup(axes: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("base.toml"), BASE).unwrap();
    let spec = dir.path().join("sweep.toml");
    std::fs::write(
        &spec,
        format!("base = \"base.toml\"\nset = [\"flux.window=100\"]\n\n[axes]\n{axes}"),
    )
    .unwrap();
    (dir, spec)
}

const MATRIX_3X2X2: &str = "ar = [1.5, 4.0, 10.0]\nphi_s = [0.25, 0.46]\ngn = [67, 266]\n";

fn opts() -> SweepOptions {
    SweepOptions {
        jobs: 2,
        ..Default::default()
    }
}

fn expected_pf(ar: f64, phi_s: f64, gn: f64) -> f64 {
    let mut c = Case::default();
    c.scene.phi_s = phi_s;
    c.scene.gn = gn;
    c.scene.rocks = false;
    let r = fake_flux(&c);
    c.scene.ar = ar;
    c.scene.rocks = true;
    let f = fake_flux(&c);
    (f.q_s + f.q_f) / (r.q_s + r.q_f)
}

/// The same results up to the last bit: serde_json's default float parsing is best-effort, not
/// exactly round-trip, so a value read back from result.json may differ in the last place.
/// Measured ≤ 1.8e-16 (one ulp); bound 2ε = 4.4e-16 (2.4×).
fn assert_same_pf(a: &ResultRow, b: &ResultRow) {
    let (p, q) = (a.passing.as_ref().unwrap(), b.passing.as_ref().unwrap());
    for (x, y) in [
        (p.pf, q.pf),
        (p.pf_s, q.pf_s),
        (p.pf_f, q.pf_f),
        (p.phi_s_passed, q.phi_s_passed),
        (p.pf_window_std, q.pf_window_std),
        (p.pf_s_window_std, q.pf_s_window_std),
        (p.pf_f_window_std, q.pf_f_window_std),
        (p.pf_hyd.unwrap(), q.pf_hyd.unwrap()),
        (p.pf_rel.unwrap(), q.pf_rel.unwrap()),
    ] {
        approx::assert_relative_eq!(x, y, max_relative = 2.0 * f64::EPSILON);
    }
    assert_eq!((p.windows, p.jammed), (q.windows, q.jammed));
}

fn row_map(rows: &[ResultRow]) -> Vec<(usize, String, String)> {
    rows.iter()
        .map(|r| (r.index, r.name.clone(), r.status.clone()))
        .collect()
}

#[test]
fn product_is_in_file_order_with_the_last_axis_fastest() {
    let (_dir, spec) = setup(
        "gn = [67, 133]\nar = [1.3, 2.0, 10.0]\n\"run.frames_every\" = [10, 20]\nfluid.yield_stress = [0.0]\n",
    );
    let plan = SweepSpec::load(&spec).unwrap().plan().unwrap();
    let keys: Vec<&str> = plan.spec.axes.iter().map(|a| a.key.as_str()).collect();
    assert_eq!(keys, ["gn", "ar", "run.frames_every", "fluid.yield_stress"]);
    let paths: Vec<&str> = plan.spec.axes.iter().map(|a| a.path.as_str()).collect();
    assert_eq!(
        paths,
        [
            "scene.gn",
            "scene.ar",
            "run.frames_every",
            "fluid.yield_stress"
        ]
    );
    assert_eq!(plan.cases.len(), 12);
    let names: Vec<&str> = plan.cases.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(
        names[0],
        "gn=67_ar=1.3_run.frames_every=10_fluid.yield_stress=0.0"
    );
    assert_eq!(
        names[1],
        "gn=67_ar=1.3_run.frames_every=20_fluid.yield_stress=0.0"
    );
    assert_eq!(
        names[2],
        "gn=67_ar=2.0_run.frames_every=10_fluid.yield_stress=0.0"
    );
    assert_eq!(
        names[11],
        "gn=133_ar=10.0_run.frames_every=20_fluid.yield_stress=0.0"
    );
    for (i, c) in plan.cases.iter().enumerate() {
        assert_eq!(c.index, i);
    }
    let c7 = &plan.cases[7].case; // gn=133 (7 / 6 = 1), ar=1.3 (7 / 2 % 3 = 0), frames every 20
    assert_eq!(
        (c7.scene.gn, c7.scene.ar, c7.run.frames_every),
        (133.0, 1.3, 20)
    );
    assert_eq!(c7.flux.window, 100, "`set` applies to every case");
    assert_eq!(c7.flux.windows, 2, "the base case is kept");
    // Names are unique and stable under a re-plan.
    let again = SweepSpec::load(&spec).unwrap().plan().unwrap();
    assert!(again
        .cases
        .iter()
        .zip(&plan.cases)
        .all(|(a, b)| a.name == b.name && a.hash == b.hash));
}

#[test]
fn names_are_sanitised_and_unique() {
    let (_dir, spec) = setup("\"run.backend\" = [\"cpu\", \"gpu\"]\n");
    let plan = SweepSpec::load(&spec).unwrap().plan().unwrap();
    assert_eq!(plan.cases[0].name, "run.backend=cpu");
    assert_eq!(
        plan.cases[1].values[0],
        ("run.backend".into(), "gpu".into())
    );
    assert_eq!(
        spec::case_name(&[("a b".into(), "x/y".into())]),
        "a-b=x-y",
        "spaces and slashes become -"
    );
    let long = spec::case_name(&[("k".into(), "v".repeat(400))]);
    assert_eq!(long.len(), 133 + 1 + 10);
    let (_dir, spec) = setup("");
    let plan = SweepSpec::load(&spec).unwrap().plan().unwrap();
    assert_eq!(plan.cases.len(), 1);
    assert_eq!(plan.cases[0].name, "base");
}

#[test]
fn bad_axis_key_or_value_is_reported_before_anything_runs() {
    for (axes, key, value, needle) in [
        (
            "ar = [2.0]\nscene.bogus = [1]\n",
            "scene.bogus",
            "1",
            "bogus",
        ),
        ("ar = [2.0, \"wide\"]\n", "ar", "\"wide\"", "wide"),
        (
            "gn = [67]\n\"run.steps\" = [-5]\n",
            "run.steps",
            "-5",
            "steps",
        ),
    ] {
        let (dir, spec) = setup(axes);
        let runner = FakeRunner::new();
        let out = dir.path().join("out");
        let err = run_sweep(&spec, &out, &opts(), &runner).unwrap_err();
        match err.downcast_ref::<SweepError>() {
            Some(SweepError::Axis {
                file,
                key: k,
                value: v,
                ..
            }) => {
                assert_eq!(file, &spec);
                assert_eq!((k.as_str(), v.as_str()), (key, value));
            }
            other => panic!("{axes}: expected an axis error, got {other:?} ({err:#})"),
        }
        let msg = format!("{err:#}");
        assert!(
            msg.contains("sweep.toml") && msg.contains(key) && msg.contains(needle),
            "{msg}"
        );
        assert_eq!(runner.calls().len(), 0, "nothing ran");
        assert!(!out.join("cases").exists());
    }
    // Structural errors.
    for axes in [
        "ar = 2.0\n",
        "ar = []\n",
        "ar = [2.0, 2.0]\n",
        "ar = [2.0]\n\"scene.ar\" = [3.0]\n",
    ] {
        let (_dir, spec) = setup(axes);
        let e = SweepSpec::load(&spec)
            .err()
            .unwrap_or_else(|| panic!("{axes}: accepted"));
        assert!(matches!(e, SweepError::Parse { .. }), "{axes}: {e}");
    }
}

#[test]
fn the_paper_matrix_needs_nine_references() {
    let (_dir, spec) = setup(
        "ar = [1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 2.0, 2.5, 3.0, 4.0, 5.0, 6.5, 8.0, 9.0, 10.0]\nphi_s = [0.25, 0.35, 0.46]\ngn = [67, 133, 266]\n",
    );
    let plan = SweepSpec::load(&spec).unwrap().plan().unwrap();
    assert_eq!(plan.cases.len(), 135, "15 Ar × 3 φ_s × 3 Gn");
    assert_eq!(plan.references.len(), 9);
    for r in &plan.references {
        assert_eq!(r.cases.len(), 15, "one reference per (φ_s, Gn), all 15 Ar");
        assert!(!r.case.scene.rocks);
        let c0 = &plan.cases[r.cases[0]].case.scene;
        for &i in &r.cases {
            let s = &plan.cases[i].case.scene;
            assert_eq!((s.phi_s, s.gn), (c0.phi_s, c0.gn));
            assert_eq!(
                plan.cases[i].reference,
                plan.references.iter().position(|x| x.id == r.id).unwrap()
            );
        }
    }
    let mut ids: Vec<&str> = plan.references.iter().map(|r| r.id.as_str()).collect();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 9, "distinct reference folders");
}

#[test]
fn shared_references_run_once_and_feed_their_cases() {
    let (dir, spec) = setup(MATRIX_3X2X2);
    let out = dir.path().join("out");
    let runner = FakeRunner::new();
    let report = run_sweep(&spec, &out, &opts(), &runner).unwrap();
    assert_eq!(
        (report.cases, report.cases_run, report.cases_reused),
        (12, 12, 0)
    );
    assert_eq!((report.references, report.references_run), (4, 4));
    // Hydraulic references depend on the geometry and Gn, not on φ_s: 3 Ar × 2 Gn.
    assert_eq!((report.hydraulic, report.hydraulic_run), (6, 6));
    assert!(!report.any_failed());
    let hyd = runner.hydraulic_calls();
    assert_eq!(hyd.len(), 6);
    let mut groups: Vec<(f64, f64)> = hyd.iter().map(|c| (c.ar, c.gn)).collect();
    groups.sort_by(|a, b| a.partial_cmp(b).unwrap());
    groups.dedup();
    assert_eq!(
        groups.len(),
        6,
        "each (Ar, Gn) hydraulic reference ran once"
    );
    assert!(hyd.iter().all(|c| c.rocks && c.phi_s == 0.0));
    // Open channels depend on Gn alone here (the single channel's Ar is its rocks).
    assert_eq!((report.open, report.open_run), (2, 2));
    let open = runner.open_calls();
    let mut gns: Vec<f64> = open.iter().map(|c| c.gn).collect();
    gns.sort_by(|a, b| a.partial_cmp(b).unwrap());
    assert_eq!(gns, [67.0, 266.0], "each Gn's open channel ran once");
    let refs = runner.reference_calls();
    assert_eq!(refs.len(), 4);
    let mut groups: Vec<(f64, f64)> = refs.iter().map(|c| (c.phi_s, c.gn)).collect();
    groups.sort_by(|a, b| a.partial_cmp(b).unwrap());
    groups.dedup();
    assert_eq!(groups.len(), 4, "each (φ_s, Gn) reference ran exactly once");
    let cases = runner.case_calls();
    assert_eq!(cases.len(), 12);
    for c in &cases {
        let mut rc = Case::default();
        rc.scene.phi_s = c.phi_s;
        rc.scene.gn = c.gn;
        rc.scene.rocks = false;
        assert_eq!(
            c.reference.as_ref(),
            Some(&fake_flux(&rc)),
            "the case got its own reference"
        );
        let mut hc = Case::default();
        (hc.scene.ar, hc.scene.gn, hc.scene.phi_s) = (c.ar, c.gn, 0.0);
        assert_eq!(
            c.hydraulic.as_ref(),
            Some(&fake_flux(&hc)),
            "the case got its own hydraulic reference"
        );
        let mut oc = Case::default();
        (oc.scene.rocks, oc.scene.gn, oc.scene.phi_s) = (false, c.gn, 0.0);
        assert_eq!(
            c.open.as_ref(),
            Some(&fake_flux(&oc)),
            "the case got its own open channel"
        );
    }
    assert_eq!(
        std::fs::read_dir(out.join("references"))
            .unwrap()
            .filter(|e| {
                let e = e.as_ref().unwrap();
                e.path().join(RESULT_FILE).is_file()
            })
            .count(),
        4
    );
    let table = read_csv(&out.join("results.csv")).unwrap();
    assert_eq!(table.axis_keys, ["ar", "phi_s", "gn"]);
    assert_eq!(table.rows.len(), 12);
    for (i, r) in table.rows.iter().enumerate() {
        assert_eq!(r.index, i);
        assert_eq!(r.status, "ok");
        let (ar, phi, gn) = (
            r.axis_f64("ar").unwrap(),
            r.axis_f64("scene.phi_s").unwrap(),
            r.axis_f64("gn").unwrap(),
        );
        let p = r.passing.as_ref().unwrap();
        // (q_s + q_f)/q0 against itself (measured: bit-equal) and against q_s/q0 + q_f/q0
        // (measured 1.5e-16): positive terms, each side within 2 roundings (u = ε/2) of the
        // exact value, so within 4u = 2ε of each other.
        approx::assert_relative_eq!(
            p.pf,
            expected_pf(ar, phi, gn),
            max_relative = 2.0 * f64::EPSILON
        );
        approx::assert_relative_eq!(p.pf, p.pf_s + p.pf_f, max_relative = 2.0 * f64::EPSILON);
        assert_eq!(p.windows, 2);
        assert!(p.pf_window_std > 0.0);
        // PF_rel = PF/PF_hyd: the same two roundings' bound.
        let (h, rel) = (p.pf_hyd.unwrap(), p.pf_rel.unwrap());
        approx::assert_relative_eq!(rel * h, p.pf, max_relative = 4.0 * f64::EPSILON);
    }
    // findings.md: the §4.1 findings of exactly this table.
    assert_eq!(
        std::fs::read_to_string(out.join("findings.md")).unwrap(),
        findings::evaluation_markdown(&findings::evaluate(&table))
    );
    // Row 4 is ar=4.0, phi_s=0.25, gn=67.
    assert_eq!(table.rows[4].name, "ar=4.0_phi_s=0.25_gn=67");
    let result: CaseResult =
        results::read_json(&out.join("cases/ar=4.0_phi_s=0.25_gn=67").join(RESULT_FILE)).unwrap();
    assert_eq!(result.axes[0], ("ar".into(), "4.0".into()));
    assert_eq!(result.flux.q_f, fake_flux(&plan_case(&spec, 4)).q_f);
}

fn plan_case(spec: &Path, index: usize) -> Case {
    SweepSpec::load(spec).unwrap().plan().unwrap().cases[index]
        .case
        .clone()
}

/// A result.json written before the open-channel reference existed (no `open` id) is not run
/// again: its passing factors are recomputed from its own fluxes against the references, and
/// written back, equal to those of a fresh sweep.
#[test]
fn a_result_without_its_open_channel_gets_its_passing_factors_recomputed() {
    let (dir, spec) = setup(MATRIX_3X2X2);
    let out = dir.path().join("out");
    run_sweep(&spec, &out, &opts(), &FakeRunner::new()).unwrap();
    let fresh = read_csv(&out.join("results.csv")).unwrap();
    // Make one result old: no open id, and another PF_hyd/PF_rel.
    let old = out.join("cases/ar=4.0_phi_s=0.25_gn=67").join(RESULT_FILE);
    let mut r: CaseResult = results::read_json(&old).unwrap();
    r.open = String::new();
    (r.passing.pf_hyd, r.passing.pf_rel) = (Some(0.5), Some(0.25));
    std::fs::write(&old, serde_json::to_string(&r).unwrap()).unwrap();
    let runner = FakeRunner::new();
    let report = run_sweep(&spec, &out, &opts(), &runner).unwrap();
    assert_eq!(runner.calls().len(), 0, "nothing ran again");
    assert_eq!((report.cases_reused, report.cases_repassed), (12, 1));
    let again = read_csv(&out.join("results.csv")).unwrap();
    for (a, b) in fresh.rows.iter().zip(&again.rows) {
        assert_same_pf(a, b);
    }
    let r: CaseResult = results::read_json(&old).unwrap();
    assert!(!r.open.is_empty(), "the open id is written back");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(old.with_file_name("summary.json")).unwrap())
            .unwrap();
    assert_eq!(
        summary["passing"]["pf_rel"].as_f64(),
        r.passing.pf_rel,
        "summary.json too"
    );
}

/// A result.json of the same case text from a sweep with other axes (its folder copied under
/// this plan's name) is reused with this plan's index, name and axis values.
#[test]
fn a_reused_result_takes_this_plans_place() {
    let (dir, spec) = setup(MATRIX_3X2X2);
    let out = dir.path().join("out");
    run_sweep(&spec, &out, &opts(), &FakeRunner::new()).unwrap();
    let fresh = read_csv(&out.join("results.csv")).unwrap();
    let file = out.join("cases/ar=4.0_phi_s=0.25_gn=67").join(RESULT_FILE);
    let mut r: CaseResult = results::read_json(&file).unwrap();
    (r.index, r.name) = (99, "ar=4.0".into());
    r.axes.retain(|(k, _)| k == "ar");
    std::fs::write(&file, serde_json::to_string(&r).unwrap()).unwrap();
    let runner = FakeRunner::new();
    run_sweep(&spec, &out, &opts(), &runner).unwrap();
    assert_eq!(runner.calls().len(), 0, "nothing ran again");
    let again = read_csv(&out.join("results.csv")).unwrap();
    assert_eq!(row_map(&fresh.rows), row_map(&again.rows));
    assert_eq!(
        fresh.rows.iter().map(|r| &r.axes).collect::<Vec<_>>(),
        again.rows.iter().map(|r| &r.axes).collect::<Vec<_>>()
    );
    let r: CaseResult = results::read_json(&file).unwrap();
    assert_eq!((r.index, r.axes.len()), (4, 3), "written back");
}

#[test]
fn a_resumed_sweep_reruns_only_what_is_missing() {
    let (dir, spec) = setup(MATRIX_3X2X2);
    let out = dir.path().join("out");
    run_sweep(&spec, &out, &opts(), &FakeRunner::new()).unwrap();
    let first = read_csv(&out.join("results.csv")).unwrap();

    // Nothing to do.
    let runner = FakeRunner::new();
    let report = run_sweep(&spec, &out, &opts(), &runner).unwrap();
    assert_eq!(runner.calls().len(), 0);
    assert_eq!(
        (
            report.cases_reused,
            report.references_reused,
            report.open_reused,
            report.cases_repassed
        ),
        (12, 4, 2, 0)
    );

    // One case lost its result (killed mid-run: a half-written folder), and its folder holds
    // a user's notes.
    let victim = out.join("cases/ar=10.0_phi_s=0.46_gn=67");
    std::fs::remove_file(victim.join(RESULT_FILE)).unwrap();
    std::fs::create_dir_all(victim.join("fields")).unwrap();
    let half_written = victim.join("fields/step_00000100.vti");
    std::fs::write(&half_written, "junk").unwrap();
    std::fs::write(victim.join(".rockflow-Ab12cd.tmp"), "junk").unwrap();
    std::fs::write(victim.join("notes.txt"), "Ar = 10 looked odd").unwrap();
    let runner = FakeRunner::new();
    let report = run_sweep(&spec, &out, &opts(), &runner).unwrap();
    let calls = runner.calls();
    assert_eq!(calls.len(), 1, "only the case without result.json ran");
    assert!(calls[0].rocks && calls[0].ar == 10.0 && calls[0].phi_s == 0.46 && calls[0].gn == 67.0);
    assert_eq!(
        (report.cases_run, report.cases_reused, report.references_run),
        (1, 11, 0)
    );
    assert!(
        !half_written.exists() && !victim.join(".rockflow-Ab12cd.tmp").exists(),
        "rerun from a folder cleared of the killed run's outputs"
    );
    assert_eq!(
        std::fs::read_to_string(victim.join("notes.txt")).unwrap(),
        "Ar = 10 looked odd",
        "only rockflow's own files are removed"
    );
    assert!(victim.join(RESULT_FILE).is_file());
    let second = read_csv(&out.join("results.csv")).unwrap();
    assert_eq!(second.rows.len(), 12);
    for (a, b) in first.rows.iter().zip(&second.rows) {
        assert_same_pf(a, b);
    }

    // A lost reference is rerun, its cases are not (their results stand).
    let rid = &SweepSpec::load(&spec).unwrap().plan().unwrap().references[0].id;
    std::fs::remove_dir_all(out.join("references").join(rid)).unwrap();
    let runner = FakeRunner::new();
    run_sweep(&spec, &out, &opts(), &runner).unwrap();
    assert_eq!(
        (runner.reference_calls().len(), runner.case_calls().len()),
        (1, 0)
    );

    // A changed case (another `set`) is not taken from a stale result.json.
    let text = std::fs::read_to_string(&spec)
        .unwrap()
        .replace("flux.window=100", "flux.window=200");
    std::fs::write(&spec, text).unwrap();
    let runner = FakeRunner::new();
    run_sweep(&spec, &out, &opts(), &runner).unwrap();
    assert_eq!(
        (runner.reference_calls().len(), runner.case_calls().len()),
        (4, 12)
    );
}

#[test]
fn shards_partition_the_cases_and_merge_gives_the_full_table() {
    let (dir, spec) = setup(MATRIX_3X2X2);
    let out = dir.path().join("out");
    let mut seen: Vec<usize> = Vec::new();
    let mut ref_runs = 0;
    for i in 1..=3 {
        let shard: Shard = format!("{i}/3").parse().unwrap();
        let runner = FakeRunner::new();
        let o = SweepOptions {
            shard: Some(shard),
            jobs: 1,
            ..Default::default()
        };
        let report = run_sweep(&spec, &out, &o, &runner).unwrap();
        assert_eq!(report.cases, 4);
        assert_eq!(runner.case_calls().len(), 4);
        ref_runs += runner.reference_calls().len();
        let file = out.join(format!("results-shard-{i}-of-3.csv"));
        assert_eq!(report.results_csv, file);
        let table = read_csv(&file).unwrap();
        assert_eq!(table.rows.len(), 4);
        for r in &table.rows {
            assert_eq!(r.index % 3, i - 1);
            seen.push(r.index);
        }
        assert!(
            report.plots.written.is_empty(),
            "no plots of a partial shard"
        );
    }
    seen.sort_unstable();
    assert_eq!(seen, (0..12).collect::<Vec<_>>(), "every case exactly once");
    assert_eq!(
        ref_runs, 4,
        "later shards reuse the references already in DIR"
    );
    assert!(!out.join("results.csv").exists());

    // Merge: the union, once per case, although both the shard CSVs and the case result.json
    // files list every case.
    let merged = merge(&out).unwrap();
    assert_eq!(merged.rows.len(), 12);
    assert!(merged.missing.is_empty());
    assert_eq!(merged.sources.len(), 3);
    let table = read_csv(&out.join("results.csv")).unwrap();
    assert_eq!(table.rows.len(), 12);
    assert_eq!(
        table.rows.iter().map(|r| r.index).collect::<Vec<_>>(),
        (0..12).collect::<Vec<_>>()
    );

    // The same as one unsharded sweep.
    let (dir2, spec2) = setup(MATRIX_3X2X2);
    let out2 = dir2.path().join("out");
    run_sweep(&spec2, &out2, &opts(), &FakeRunner::new()).unwrap();
    let whole = read_csv(&out2.join("results.csv")).unwrap();
    assert_eq!(row_map(&table.rows), row_map(&whole.rows));
    for (a, b) in table.rows.iter().zip(&whole.rows) {
        assert_same_pf(a, b);
    }
    assert_eq!(merged.plots.written.len(), PLOT_FILES.len());

    // A merge of only the shard CSVs (case folders gone) gives the same table.
    std::fs::remove_dir_all(out.join("cases")).unwrap();
    let again = merge(&out).unwrap();
    assert_eq!(row_map(&again.rows), row_map(&merged.rows));
    // With one shard missing, its indices are reported.
    std::fs::remove_file(out.join("results-shard-2-of-3.csv")).unwrap();
    let partial = merge(&out).unwrap();
    assert_eq!(partial.rows.len(), 8);
    assert_eq!(partial.missing, [1, 4, 7, 10]);
}

#[test]
fn merge_names_every_missing_case_also_trailing_ones() {
    let (dir, spec) = setup(MATRIX_3X2X2);
    let out = dir.path().join("out");
    // Shards 1 and 2 of 3: shard 3 (indices 2, 5, 8, 11, the last case among them) never ran.
    for i in 1..=2 {
        let o = SweepOptions {
            shard: Some(format!("{i}/3").parse().unwrap()),
            jobs: 1,
            ..Default::default()
        };
        run_sweep(&spec, &out, &o, &FakeRunner::new()).unwrap();
    }
    let m = merge(&out).unwrap();
    assert_eq!(m.rows.len(), 8);
    assert_eq!(m.planned.len(), 12, "the sweep's size comes from its plan");
    assert_eq!(m.missing, [2, 5, 8, 11]);
    let named = m.missing_cases();
    assert_eq!(named[3], "11 ar=10.0_phi_s=0.46_gn=266", "{named:?}");

    // A whole sweep whose last case lost its folder: the last index alone is missing.
    let (dir, spec) = setup(MATRIX_3X2X2);
    let out = dir.path().join("out");
    run_sweep(&spec, &out, &opts(), &FakeRunner::new()).unwrap();
    std::fs::remove_file(out.join("results.csv")).unwrap();
    std::fs::remove_dir_all(out.join("cases/ar=10.0_phi_s=0.46_gn=266")).unwrap();
    let m = merge(&out).unwrap();
    assert_eq!((m.rows.len(), m.missing.clone()), (11, vec![11]));

    // A row that is not the plan's case at its index is another sweep's.
    let plan_file = out.join(results::PLAN_FILE);
    let text = std::fs::read_to_string(&plan_file).unwrap();
    std::fs::write(&plan_file, text.replace("ar=1.5_phi_s=0.25_gn=67", "other")).unwrap();
    let e = format!("{:#}", merge(&out).unwrap_err());
    assert!(e.contains("not one sweep") && e.contains("`other`"), "{e}");
}

#[test]
fn run_steps_on_a_flux_base_is_refused_as_run_refuses_it() {
    // BASE has [flux] windows = 2: its length is warm-up + windows × window, never run.steps.
    for (set, axes, field) in [
        ("\"run.steps=50\"", "ar = [2.0]\n", "set run.steps"),
        ("\"flux.window=100\"", "\"run.steps\" = [50]\n", "run.steps"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("base.toml"), BASE).unwrap();
        let spec = dir.path().join("sweep.toml");
        std::fs::write(
            &spec,
            format!("base = \"base.toml\"\nset = [{set}]\n\n[axes]\n{axes}"),
        )
        .unwrap();
        let runner = FakeRunner::new();
        let err = run_sweep(&spec, &dir.path().join("out"), &opts(), &runner).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            err.downcast_ref::<SweepError>().is_some(),
            "bad input: {msg}"
        );
        assert!(
            msg.contains(&format!("`{field}` = 50")) && msg.contains("flux.windows"),
            "{msg}"
        );
        assert_eq!(runner.calls().len(), 0, "nothing ran");
    }
}

#[test]
fn a_failing_case_is_recorded_and_the_others_complete() {
    let (dir, spec) = setup(MATRIX_3X2X2);
    let out = dir.path().join("out");
    let runner = FakeRunner::failing(|c| {
        let s = &c.scene;
        match (s.ar, s.phi_s, s.gn) {
            (x, y, z) if x == 4.0 && y == 0.46 && z == 266.0 => Fault::Error,
            (x, y, z) if x == 1.5 && y == 0.25 && z == 67.0 => Fault::Unstable,
            (x, y, z) if x == 10.0 && y == 0.25 && z == 266.0 => Fault::Panic,
            _ => Fault::None,
        }
    });
    let report = run_sweep(&spec, &out, &opts(), &runner).unwrap();
    assert_eq!(runner.case_calls().len(), 12, "the sweep went on");
    assert!(report.any_failed());
    let failed: Vec<(&str, &str)> = report
        .failed
        .iter()
        .map(|r| (r.name.as_str(), r.status.as_str()))
        .collect();
    assert_eq!(
        failed,
        [
            ("ar=1.5_phi_s=0.25_gn=67", "unstable"),
            ("ar=4.0_phi_s=0.46_gn=266", "error"),
            ("ar=10.0_phi_s=0.25_gn=266", "error"),
        ]
    );
    let table = read_csv(&out.join("results.csv")).unwrap();
    assert_eq!(table.rows.len(), 12);
    let by_name = |n: &str| table.rows.iter().find(|r| r.name == n).unwrap();
    let e = by_name("ar=4.0_phi_s=0.46_gn=266");
    assert_eq!(e.status, "error");
    assert!(e.passing.is_none());
    assert!(
        e.message.contains("synthetic failure at Ar = 4"),
        "{}",
        e.message
    );
    assert!(by_name("ar=10.0_phi_s=0.25_gn=266")
        .message
        .contains("panicked: synthetic panic"));
    assert!(by_name("ar=1.5_phi_s=0.25_gn=67")
        .message
        .contains("NaN at step 7"));
    assert_eq!(table.rows.iter().filter(|r| r.status == "ok").count(), 9);
    let fdir = out.join("cases/ar=4.0_phi_s=0.46_gn=266");
    assert!(fdir.join(ERROR_FILE).is_file() && !fdir.join(RESULT_FILE).exists());

    // A rerun with a healthy runner retries just the failed cases.
    let runner = FakeRunner::new();
    let report = run_sweep(&spec, &out, &opts(), &runner).unwrap();
    assert_eq!(runner.case_calls().len(), 3);
    assert!(!report.any_failed());
    assert!(!fdir.join(ERROR_FILE).exists());
    let table = read_csv(&out.join("results.csv")).unwrap();
    assert!(table.rows.iter().all(|r| r.status == "ok"));
}

#[test]
fn a_failing_reference_fails_its_cases_without_running_them() {
    let (dir, spec) = setup(MATRIX_3X2X2);
    let out = dir.path().join("out");
    let runner = FakeRunner::failing(|c| {
        if !c.scene.rocks && c.scene.phi_s == 0.46 && c.scene.gn == 67.0 {
            Fault::Error
        } else {
            Fault::None
        }
    });
    let report = run_sweep(&spec, &out, &opts(), &runner).unwrap();
    assert_eq!(report.failed_references.len(), 1);
    assert_eq!(
        runner.case_calls().len(),
        9,
        "the 3 cases of that reference did not run"
    );
    assert_eq!(report.failed.len(), 3);
    assert!(report.failed.iter().all(|r| r.status == "error"
        && r.message.contains("reference")
        && r.name.contains("phi_s=0.46_gn=67")));
}

#[test]
fn plots_are_valid_pngs() {
    let (dir, spec) =
        setup("ar = [1.3, 2.0, 4.0, 8.0]\nphi_s = [0.25, 0.35, 0.46]\ngn = [67, 133, 266]\n");
    let out = dir.path().join("out");
    let report = run_sweep(&spec, &out, &opts(), &FakeRunner::new()).unwrap();
    assert_eq!(
        report.plots.written.len(),
        PLOT_FILES.len(),
        "{:?}",
        report.plots.notes
    );
    for name in PLOT_FILES {
        let path = out.join("plots").join(name);
        assert!(report.plots.written.contains(&path));
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (plots::WIDTH, plots::HEIGHT));
        // The first series' colour appears (points and lines were drawn).
        let [r, g, b] = crate::plot::series_color(0);
        let hits = img.pixels().filter(|p| p.0 == [r, g, b]).count();
        assert!(hits > 100, "{name}: {hits} pixels of series 0");
    }
    // by_gn and by_phi draw 3 series: the third colour is there too.
    let img = image::open(out.join("plots/pf_vs_ar_by_gn.png"))
        .unwrap()
        .to_rgb8();
    let [r, g, b] = crate::plot::series_color(2);
    assert!(img.pixels().filter(|p| p.0 == [r, g, b]).count() > 100);
}

#[test]
fn plots_degrade_when_axes_are_missing_or_single() {
    // Only Ar: every plot is one series "all cases".
    let (dir, spec) = setup("\"scene.ar\" = [1.5, 3.0, 6.0]\n");
    let out = dir.path().join("out");
    let report = run_sweep(&spec, &out, &opts(), &FakeRunner::new()).unwrap();
    assert_eq!(report.plots.written.len(), PLOT_FILES.len());
    assert!(report
        .plots
        .notes
        .iter()
        .any(|n| n.contains("no `phi_s` axis")));
    assert!(report
        .plots
        .notes
        .iter()
        .any(|n| n.contains("no `gn` axis")));
    assert!(
        !out.join("findings.md").exists(),
        "the findings need the phi_s and gn axes"
    );
    // A single Ar: no plots, a note, no panic.
    let (dir, spec) = setup("ar = [2.0]\nphi_s = [0.25, 0.46]\n");
    let out = dir.path().join("out");
    let report = run_sweep(&spec, &out, &opts(), &FakeRunner::new()).unwrap();
    assert!(report.plots.written.is_empty());
    assert!(
        report.plots.notes[0].contains("single value Ar = 2"),
        "{:?}",
        report.plots.notes
    );
    assert!(!out.join("plots").exists());
    // No successful case at all.
    let (dir, spec) = setup("ar = [2.0, 3.0]\n");
    let out = dir.path().join("out");
    let report = run_sweep(&spec, &out, &opts(), &FakeRunner::failing(|_| Fault::Error)).unwrap();
    assert!(report.plots.written.is_empty());
    // One no-rock reference, one hydraulic reference per Ar, one open channel.
    assert!(report.failed_references.len() == 4 && report.failed.len() == 2);
}

#[test]
fn csv_round_trips_with_quotes_and_failures() {
    let ok = ResultRow {
        index: 3,
        name: "ar=1.3".into(),
        axes: vec![("ar".into(), "1.3".into())],
        passing: Some(crate::passing::PassingResult {
            pf: 0.123456789012345,
            pf_s: 0.1,
            pf_f: 0.023456789012345,
            windows: 30,
            jammed: Some(true),
            q_s0: 1e-9,
            pf_hyd: Some(0.25),
            pf_rel: Some(0.493827156049380),
            ..Default::default()
        }),
        status: "ok".into(),
        seconds: 1.5,
        reference: "abc".into(),
        hydraulic: "def".into(),
        message: String::new(),
    };
    let bad = ResultRow {
        index: 4,
        name: "ar=2".into(),
        axes: vec![("ar".into(), "2".into())],
        passing: None,
        status: "error".into(),
        seconds: 0.25,
        reference: "abc".into(),
        hydraulic: String::new(),
        message: "bad \"thing\", then\na second line".into(),
    };
    let text = results::to_csv(&["ar".into()], &[ok.clone(), bad.clone()]);
    let table = results::parse_csv(&text).unwrap();
    assert_eq!(table.axis_keys, ["ar"]);
    assert_eq!(table.rows, [ok, bad]);
    assert!(results::parse_csv("index,name\n").is_err());
}

#[test]
fn shard_syntax() {
    assert_eq!(
        "2/4".parse::<Shard>().unwrap(),
        Shard { index: 2, count: 4 }
    );
    for bad in ["0/4", "5/4", "2", "a/b", "1/0"] {
        assert!(bad.parse::<Shard>().is_err(), "{bad}");
    }
    let s = Shard { index: 2, count: 4 };
    assert_eq!(
        (0..10).filter(|&i| s.contains(i)).collect::<Vec<_>>(),
        [1, 5, 9]
    );
}

#[test]
fn references_of_generated_scenes_ignore_the_rock_geometry() {
    let mut a = Case::default();
    a.scene.kind = crate::case::SceneKind::SingleChannel;
    a.scene.ar = 1.3;
    let mut b = a.clone();
    b.scene.ar = 8.0;
    let f = std::path::Path::new("<test>");
    let (ra, rb) = (
        crate::passing::reference_case(&a, f).unwrap(),
        crate::passing::reference_case(&b, f).unwrap(),
    );
    assert_eq!(ra, rb);
    assert!(!ra.scene.rocks);
    assert!(
        ra.particles.iter().all(|p| !p.fixed),
        "the reference has no rocks"
    );
    // Cases that list their own geometry keep everything.
    let mut c = Case::default();
    c.scene.ar = 1.3;
    assert_eq!(crate::passing::reference_case(&c, f).unwrap().scene.ar, 1.3);
}

#[test]
fn replicas_plan_distinct_reproducible_seeds() {
    let (dir, _) = setup("");
    let spec = dir.path().join("rep.toml");
    std::fs::write(
        &spec,
        "base = \"base.toml\"\nreplicas = 3\n[axes]\nar = [1.5, 4.0]\n",
    )
    .unwrap();
    let plan = SweepSpec::load(&spec).unwrap().plan().unwrap();
    assert_eq!(plan.spec.replicas, 3);
    assert_eq!(plan.cases.len(), 6, "2 points × 3 replicas");
    assert_eq!(plan.spec.column_keys(), ["ar", "replica"]);
    let base_seed = Case::default().scene.seed;
    for (i, c) in plan.cases.iter().enumerate() {
        let (point, r) = (i / 3, i % 3);
        assert_eq!(c.index, i);
        assert_eq!(c.case.scene.ar, [1.5, 4.0][point]);
        assert_eq!(c.values.last().unwrap(), &("replica".into(), r.to_string()));
        assert_eq!(c.case.scene.seed, spec::replica_seed(base_seed, r));
        assert!(c.name.ends_with(&format!("_replica={r}")), "{}", c.name);
    }
    // Replica 0 keeps the case's seed; the three seeds of a point are distinct.
    assert_eq!(plan.cases[0].case.scene.seed, base_seed);
    let mut seeds: Vec<u64> = plan.cases[..3].iter().map(|c| c.case.scene.seed).collect();
    seeds.dedup();
    assert_eq!(seeds.len(), 3, "{seeds:?}");
    assert!(seeds.iter().all(|&s| s <= i64::MAX as u64), "TOML integers");
    // Reproducible: a second plan gives the same seeds and case texts.
    let again = SweepSpec::load(&spec).unwrap().plan().unwrap();
    assert!(again
        .cases
        .iter()
        .zip(&plan.cases)
        .all(|(a, b)| a.hash == b.hash && a.case.scene.seed == b.case.scene.seed));
    // One no-rock reference (replica 0's, shared); one hydraulic reference per Ar (the
    // single channel's rocks do not depend on the seed).
    assert_eq!((plan.references.len(), plan.hydraulic.len()), (1, 2));
    // Bad values.
    for (text, needle) in [
        ("replicas = 0\n", "replicas = 0"),
        ("replicas = -2\n", "replicas = -2"),
        ("replicas = 10001\n", "[1, 10000]"),
        ("replicas = 2\n[axes]\nreplica = [1]\n", "replica"),
    ] {
        std::fs::write(&spec, format!("base = \"base.toml\"\n{text}")).unwrap();
        let e = SweepSpec::load(&spec).unwrap_err().to_string();
        assert!(e.contains("rep.toml") && e.contains(needle), "{text}: {e}");
    }
    std::fs::write(dir.path().join("plain.toml"), "[flux]\nwindows = 2\n").unwrap();
    std::fs::write(&spec, "base = \"plain.toml\"\nreplicas = 2\n").unwrap();
    let e = SweepSpec::load(&spec)
        .unwrap()
        .plan()
        .unwrap_err()
        .to_string();
    assert!(e.contains("scene.seed"), "{e}");
}

#[test]
fn replicated_sweep_writes_one_summary_row_per_point() {
    let (dir, _) = setup("");
    let spec = dir.path().join("rep.toml");
    std::fs::write(
        &spec,
        "base = \"base.toml\"\nset = [\"flux.window=100\"]\nreplicas = 3\n[axes]\nar = [1.5, 4.0]\nphi_s = [0.25, 0.46]\ngn = [67]\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let runner = FakeRunner::new();
    let report = run_sweep(&spec, &out, &opts(), &runner).unwrap();
    assert_eq!(
        (report.cases, report.references, report.hydraulic),
        (12, 2, 2)
    );
    let table = read_csv(&out.join("results.csv")).unwrap();
    assert_eq!(table.rows.len(), 12, "one row per run");
    assert_eq!(table.axis_keys, ["ar", "phi_s", "gn", "replica"]);
    let text = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let (keys, rows) = summary::parse_csv(&text).unwrap();
    assert_eq!(keys, ["ar", "phi_s", "gn"]);
    assert_eq!(rows.len(), 4, "one row per point");
    for (k, r) in rows.iter().enumerate() {
        assert_eq!((r.point, r.runs, r.failed), (k, 3, 0));
        assert!(!r.name.contains("replica"), "{}", r.name);
        let (ar, phi) = (r.axes[0].1.parse().unwrap(), r.axes[1].1.parse().unwrap());
        // The fake fluxes do not depend on the seed: zero spread, a zero-width interval.
        approx::assert_relative_eq!(
            r.pf_mean.unwrap(),
            expected_pf(ar, phi, 67.0),
            max_relative = 4.0 * f64::EPSILON
        );
        // (Round-off of the mean of three equal values: measured 4e-17; bound 1e-15.)
        assert!(r.pf_ci95.unwrap().abs() < 1e-15, "{:?}", r.pf_ci95);
        // No jam in 3 runs: Wilson (0, 0, z²/(3 + z²) = 0.5615).
        assert_eq!((r.jam_probability, r.jam_ci_low), (Some(0.0), Some(0.0)));
        assert!((r.jam_ci_high.unwrap() - 0.5615).abs() < 5e-5);
    }
    assert!(std::fs::read_to_string(out.join("findings.md"))
        .unwrap()
        .contains("Runs per point: 3."));
}

#[test]
fn summary_csv_round_trips() {
    let rows = vec![
        summary::SummaryRow {
            point: 0,
            name: "ar=1.3_phi_s=0.46".into(),
            axes: vec![("ar".into(), "1.3".into()), ("phi_s".into(), "0.46".into())],
            runs: 4,
            failed: 1,
            pf_mean: Some(0.012345678901234567),
            pf_ci95: Some(3.3e-3),
            pf_rel_mean: Some(0.5),
            pf_rel_ci95: Some(0.25),
            phi_s_passed_mean: Some(0.31),
            phi_s_passed_ci95: Some(0.07),
            jam_probability: Some(0.75),
            jam_ci_low: Some(0.30058),
            jam_ci_high: Some(0.95441),
        },
        summary::SummaryRow {
            point: 1,
            name: "ar=2, \"quoted\"".into(),
            axes: vec![("ar".into(), "2".into()), ("phi_s".into(), "0.46".into())],
            runs: 1,
            pf_mean: Some(0.2),
            ..Default::default()
        },
    ];
    let keys = vec!["ar".to_string(), "phi_s".into(), "replica".into()];
    let text = summary::to_csv(&keys, &rows);
    assert!(text.starts_with("point,name,ar,phi_s,runs,failed,pf_mean,pf_ci95,"));
    let (k, back) = summary::parse_csv(&text).unwrap();
    assert_eq!(k, ["ar", "phi_s"]);
    assert_eq!(back, rows);
    assert!(summary::parse_csv("point,name\n").is_err());
}

/// `--batch 4` over a sweep that mixes grid sizes (width), collision operator (MRT / BGK) and
/// precision: every batch holds only runs of one batch key and at most 4 of them; each key's
/// 3 cases go in one batch, its 4 references (1 no-rock, 3 hydraulic) in another; the results
/// equal the unbatched sweep's.
#[test]
fn batches_group_runs_by_grid_and_variant() {
    let axes = "width = [48, 64]\nrun.collision = [\"mrt\", \"bgk\"]\nrun.precision = [\"f32\", \"f64\"]\nar = [1.5, 3.0, 6.0]\n";
    let (_d, spec) = setup(axes);
    let unbatched = FakeRunner::new();
    let out1 = spec.parent().unwrap().join("out1");
    run_sweep(&spec, &out1, &SweepOptions::default(), &unbatched).unwrap();
    assert!(
        unbatched.batches.lock().unwrap().is_empty(),
        "--batch 1 runs alone"
    );
    let runner = FakeRunner::new();
    let out4 = spec.parent().unwrap().join("out4");
    let o = SweepOptions {
        batch: Some(4),
        ..Default::default()
    };
    let report = run_sweep(&spec, &out4, &o, &runner).unwrap();
    assert!(!report.any_failed());
    let batches = runner.batches.lock().unwrap().clone();
    // 2 widths × 2 collision operators × 2 precisions = 8 keys, two batches each.
    assert_eq!(batches.len(), 16, "{batches:?}");
    let mut keys: Vec<&String> = batches.iter().map(|b| &b[0]).collect();
    keys.sort();
    keys.dedup();
    assert_eq!(keys.len(), 8, "{keys:?}");
    for b in &batches {
        assert!(b.iter().all(|k| *k == b[0]), "mixed batch {b:?}");
    }
    let mut sizes: Vec<usize> = batches.iter().map(Vec::len).collect();
    sizes.sort();
    assert_eq!(sizes, [vec![3; 8], vec![4; 8]].concat());
    assert_eq!(runner.calls().len(), unbatched.calls().len());
    let a = std::fs::read_to_string(out1.join("results.csv")).unwrap();
    let b = std::fs::read_to_string(out4.join("results.csv")).unwrap();
    // The seconds column differs; everything else is the same.
    let strip = |t: &str| -> Vec<String> {
        let col = t
            .lines()
            .next()
            .unwrap()
            .split(',')
            .position(|h| h == "seconds")
            .unwrap();
        t.lines()
            .map(|l| {
                let mut f: Vec<&str> = l.split(',').collect();
                f.remove(col);
                f.join(",")
            })
            .collect()
    };
    assert_eq!(strip(&a), strip(&b));
}
