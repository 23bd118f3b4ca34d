//! GPU batches: K cases of one compiled variant in one set of buffers, stepped by one dispatch
//! per kernel and step (`gpu::batch`); a single run is a batch of one. Each case of a batch
//! must give the numbers of the same case run alone, "within f32 round-off"; the kernels are
//! the same generated arithmetic indexed through the case's block, and lavapipe measured them
//! identical (max |Δρ|/ρ = 0, max |Δu|/|u|max = 0), so the bounds below, 1e-6 and 1e-5, are
//! those of f32 round-off grown over a few hundred steps, and far below what cross-talk
//! between the cases gives (the three cases differ in viscosity, body force and obstacle
//! position: swapping any two of their parameter rows or solid grids moves u by O(1) of
//! |u|max). Cases are stepped by different step counts (odd and even) so that the masking of
//! cases out of a dispatch and the halves of the ping-pong pair are exercised.
//! A batch in which one case goes unstable stops that case alone, at the step its single run
//! stops, and the others complete with their single-run numbers.
//! The transfer counters of an ensemble count the whole batch: for 3 cases, 300 steps and one
//! guard they are exactly 2 step submissions (256 + 44 steps) and the guard's, one sync reading
//! back 3 flags (12 bytes), and 96 bytes up (the 3 cases' control rows and guard limits).
//! A flux probe of a fluid-only case reads the same flux from an ensemble case (all cases'
//! probes reduced in one dispatch) as from its own solver, to f32 round-off of the sum
//! (relative 1e-5; measured 0 on lavapipe: the same summation order); the single solver's
//! fluid-only probes once failed to bind.
//! Through the binary, a GPU sweep of fluid-only single channels (no rocks, no discs) with
//! `--batch 3` writes the references' fluxes.csv, particles.csv and .vti files byte for byte
//! as with `--batch 1`, and the same results.csv apart from its seconds; the Gn = 4000 run
//! goes unstable at the same step in both (measured: step 261) while the others complete.
//! Runs under its own harness (`harness = false`): skipped without an adapter, failing in CI.

mod common;
use common::*;
use rockflow::backend::{create_batch_solvers, create_solver, Solver};
use rockflow::case::{BackendChoice, Case};
use rockflow::scene::Scene;
use rockflow::simulation::{self, BatchCase, RunOptions, Status};
use std::path::Path;

const CASE: &str = r#"
[domain]
nx = 37
ny = 23
[boundary]
x = "periodic"
y = "wall"
[fluid]
viscosity = 0.08
body_force = [2e-5, 3e-6]
[[obstacles]]
shape = "circle"
x = 12.3
y = 10.7
radius = 4.2
[run]
steps = 300
check_every = 50
frames_every = 0
fields_every = 0
"#;

/// Three cases of one variant (Newtonian MRT f32, periodic x, walls y, one obstacle) that
/// differ in everything a batch lets differ.
const CASES: [&[&str]; 3] = [
    &[],
    &[
        "fluid.viscosity=0.05",
        "fluid.body_force=[-1e-5,4e-6]",
        "obstacles.0.x=25.0",
    ],
    &[
        "fluid.viscosity=0.12",
        "fluid.body_force=[3e-5,-2e-6]",
        "obstacles.0.y=8.0",
        "obstacles.0.radius=3.1",
    ],
];

fn main() -> std::process::ExitCode {
    gpu_test_main(&[
        (
            "batched_cases_equal_their_single_runs",
            batched_cases_equal_their_single_runs,
        ),
        ("an_unstable_case_stops_alone", an_unstable_case_stops_alone),
        ("ensemble_transfer_counters", ensemble_transfer_counters),
        ("fluid_only_flux_probes", fluid_only_flux_probes),
        (
            "gpu_sweep_batch_equals_unbatched",
            gpu_sweep_batch_equals_unbatched,
        ),
        (
            "coupled_batch_equals_single_runs",
            coupled_batch_equals_single_runs,
        ),
        (
            "an_unstable_coupled_case_stops_alone",
            an_unstable_coupled_case_stops_alone,
        ),
        (
            "coupled_ensemble_transfer_counters",
            coupled_ensemble_transfer_counters,
        ),
        (
            "gpu_coupled_sweep_batch_equals_unbatched",
            gpu_coupled_sweep_batch_equals_unbatched,
        ),
        ("coupled_batch_layout", coupled_batch_layout),
        (
            "batched_coupled_snapshot_and_dispatches",
            batched_coupled_snapshot_and_dispatches,
        ),
    ])
}

fn scene(c: &Case) -> Scene {
    Scene::build(c, Path::new("<test>")).expect("scene")
}

/// max |Δρ|/ρ and max |Δu|/|u|max between two solvers' current fields.
fn deviation(a: &mut dyn Solver, b: &mut dyn Solver) -> (f64, f64, f64) {
    let (ma, mb) = (a.macroscopic().unwrap(), b.macroscopic().unwrap());
    let umax = ma.max_speed();
    let (mut drho, mut du) = (0.0f64, 0.0f64);
    for k in 0..ma.density.len() {
        drho = drho.max((ma.density[k] - mb.density[k]).abs() / ma.density[k]);
        let d = [0, 1].map(|c| ma.velocity[k][c] - mb.velocity[k][c]);
        du = du.max(d[0].hypot(d[1]) / umax);
    }
    (drho, du, umax)
}

fn batched_cases_equal_their_single_runs() {
    let cases: Vec<Case> = CASES.iter().map(|o| case(CASE, o)).collect();
    let scenes: Vec<Scene> = cases.iter().map(scene).collect();
    let refs: Vec<&Scene> = scenes.iter().collect();
    let prec = cases[0].run.precision;
    let mut batch = gpu_batch(&refs, prec);
    for s in &batch {
        assert_eq!(
            s.transfer().batch_cases,
            Some(3),
            "the cases share one ensemble"
        );
    }
    // Different step counts, booked before any is run: masks and odd/even halves.
    let steps = [301u64, 200, 257];
    for (s, &n) in batch.iter_mut().zip(&steps) {
        s.advance(n).unwrap();
    }
    let mut fields = Vec::new();
    for (k, s) in batch.iter_mut().enumerate() {
        let mut single = create_solver(&scenes[k], BackendChoice::Gpu, prec).unwrap();
        single.advance(steps[k]).unwrap();
        let (drho, du, umax) = deviation(single.as_mut(), s.as_mut());
        println!("case {k}: |u|max {umax:.3e}, Δρ/ρ {drho:.2e}, Δu/|u|max {du:.2e}");
        assert!(umax > 1e-3, "case {k}: the test flow must move: {umax}");
        assert!(drho <= 1e-6, "case {k}: Δρ/ρ = {drho:e}");
        assert!(du <= 1e-5, "case {k}: Δu/|u|max = {du:e}");
        assert!(single.check(0.5).unwrap().is_none() && s.check(0.5).unwrap().is_none());
        fields.push(s.macroscopic().unwrap());
    }
    // The cases differ by far more than the bound: a mixed-up table would be caught.
    let u = |k: usize| fields[k].velocity.iter().map(|v| v[0]).collect::<Vec<_>>();
    for (a, b) in [(0, 1), (1, 2), (0, 2)] {
        assert!(rel_l2(&u(a), &u(b)) > 0.1, "cases {a} and {b} differ");
    }
    // A snapshot restores one case alone.
    batch[1].snapshot().unwrap();
    let before = batch[1].state().unwrap();
    batch[0].advance(10).unwrap();
    batch[1].advance(7).unwrap();
    batch[1].restore_snapshot().unwrap();
    assert_eq!(
        batch[1].state().unwrap(),
        before,
        "restore brings case 1 back"
    );
}

/// Body force 60× the first case's with a quarter of its viscosity: measured on its own to
/// exceed the default Mach limit at step 176 of 300 (the guard every 50 steps finds it at 200
/// and replays from the snapshot of step 150).
const UNSTABLE: &[&str] = &["fluid.viscosity=0.02", "fluid.body_force=[1.2e-3,0.0]"];

fn an_unstable_case_stops_alone() {
    let over: Vec<Vec<&str>> = vec![CASES[0].to_vec(), UNSTABLE.to_vec(), CASES[2].to_vec()];
    let cases: Vec<Case> = over.iter().map(|o| case(CASE, o)).collect();
    let scenes: Vec<Scene> = cases.iter().map(scene).collect();
    let refs: Vec<&Scene> = scenes.iter().collect();
    let prec = cases[0].run.precision;
    let dir = tempfile::tempdir().unwrap();
    let opts = |tag: &str, k: usize| out_in(dir.path(), tag, k);
    let (mut batch, batched) = run_as_batch(&cases, &scenes, &refs, prec, dir.path());
    assert_eq!(batched[0].transfer.batch_cases, Some(3));
    for k in 0..3 {
        let mut single = create_solver(&scenes[k], BackendChoice::Gpu, prec).unwrap();
        let alone =
            simulation::run(&cases[k], &scenes[k], single.as_mut(), &opts("one", k)).unwrap();
        let b = &batched[k];
        println!(
            "case {k}: {:?} at {} ({:?}), alone {:?} at {}",
            b.status, b.steps_done, b.unstable_step, alone.status, alone.steps_done
        );
        let want = if k == 1 {
            Status::Unstable
        } else {
            Status::Completed
        };
        assert_eq!(alone.status, want, "case {k} alone");
        assert_eq!(b.status, want, "case {k} batched");
        assert_eq!(b.steps_done, alone.steps_done, "case {k}");
        assert_eq!(b.unstable_step, alone.unstable_step, "case {k}");
        assert_eq!(b.message, alone.message, "case {k}");
        let (drho, du, _) = deviation(single.as_mut(), batch[k].as_mut());
        println!("case {k}: final Δρ/ρ {drho:.2e}, Δu/|u|max {du:.2e}");
        assert!(
            drho <= 1e-6 && du <= 1e-5,
            "case {k}: Δρ/ρ {drho:e}, Δu {du:e}"
        );
    }
}

fn ensemble_transfer_counters() {
    let cases: Vec<Case> = CASES.iter().map(|o| case(CASE, o)).collect();
    let scenes: Vec<Scene> = cases.iter().map(scene).collect();
    let refs: Vec<&Scene> = scenes.iter().collect();
    let mut batch: Vec<Box<dyn Solver>> =
        create_batch_solvers(&refs, BackendChoice::Gpu, cases[0].run.precision)
            .into_iter()
            .map(|s| s.unwrap())
            .collect();
    let setup = batch[0].transfer().setup;
    // Three cases' initial states (3 buffers × 3 populations × 851 cells × 4 B each), their
    // solid grids (851 × 4 B), parameter rows (16 × 4 B) and control rows (16 B).
    assert_eq!(setup.upload_bytes, 3 * (9 * 851 * 4 + 851 * 4 + 64 + 16));
    for s in &mut batch {
        s.advance(300).unwrap();
    }
    for s in &mut batch {
        assert!(s.check(0.5).unwrap().is_none());
    }
    for s in &batch {
        let t = s.transfer();
        assert_eq!(t.batch_cases, Some(3));
        assert_eq!(t.steps, 300);
        assert_eq!(
            t.run.submits, 3,
            "two step submissions and the guard's: {t:?}"
        );
        assert_eq!(t.run.syncs, 1, "{t:?}");
        assert_eq!(t.run.readback_bytes, 12, "{t:?}");
        assert_eq!(t.run.upload_bytes, 3 * 16 + 3 * 16, "{t:?}");
        assert_eq!(t.run.state_bytes, 0, "{t:?}");
    }
}

fn fluid_only_flux_probes() {
    use rockflow::coupling::FluxProbe;
    let cases: Vec<Case> = CASES.iter().map(|o| case(CASE, o)).collect();
    let scenes: Vec<Scene> = cases.iter().map(scene).collect();
    let refs: Vec<&Scene> = scenes.iter().collect();
    let prec = cases[0].run.precision;
    let mut batch = gpu_batch(&refs, prec);
    let probes = [
        FluxProbe::Row {
            y: 11,
            normal: [1.0, 0.0],
        },
        FluxProbe::Cells {
            cells: (3..20).map(|y| (30 + 37 * y, 1.0)).collect(),
            normal: [1.0, 0.0],
        },
    ];
    for (k, s) in batch.iter_mut().enumerate() {
        let mut single = create_solver(&scenes[k], BackendChoice::Gpu, prec).unwrap();
        for p in &probes {
            s.add_probe(p.clone()).unwrap();
            single.add_probe(p.clone()).unwrap();
        }
        s.advance(200).unwrap();
        single.advance(200).unwrap();
        let (a, b) = (single.probe_fluxes().unwrap(), s.probe_fluxes().unwrap());
        for p in 0..probes.len() {
            let rel = (a[p] - b[p]).abs() / a[p].abs();
            println!(
                "case {k} probe {p}: {:.6e} vs {:.6e}, relative {rel:.1e}",
                a[p], b[p]
            );
            assert!(a[p].abs() > 1e-3, "the flux must be measurable: {}", a[p]);
            assert!(rel <= 1e-5, "case {k} probe {p}: {} vs {}", a[p], b[p]);
        }
    }
}

/// A fluid-only single channel (no rocks, no discs), 36 × 48, 900 steps on the GPU.
const FLUID_CHANNEL: &str = r#"
[scene]
kind = "single_channel"
ar = 3.0
phi_s = 0.0
rocks = false
gn = 266
particle_diameter = 6
width = 36
height = 48
seed = 3
[flux]
section = 12.0
warmup = 300
window = 300
windows = 2
jam_windows = 2
sample_every = 10
[run]
backend = "gpu"
check_every = 100
frames_every = 300
fields_every = 900
"#;

fn gpu_sweep_batch_equals_unbatched() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("fluid.toml"), FLUID_CHANNEL).unwrap();
    let spec = d.path().join("sweep.toml");
    std::fs::write(
        &spec,
        "base = \"fluid.toml\"\n[axes]\ngn = [133, 266, 4000]\n",
    )
    .unwrap();
    for (out, batch) in [("b1", "1"), ("b3", "3")] {
        let status = std::process::Command::new(env!("CARGO_BIN_EXE_rockflow"))
            .args([
                "sweep",
                spec.to_str().unwrap(),
                "--quiet",
                "--batch",
                batch,
                "--out",
            ])
            .arg(d.path().join(out))
            .status()
            .unwrap();
        // Exit 1: the Gn = 4000 case failed (its reference went unstable).
        assert_eq!(status.code(), Some(1), "--batch {batch}");
    }
    let (b1, b3) = (d.path().join("b1"), d.path().join("b3"));
    let outputs: Vec<_> = files(&b1)
        .into_iter()
        .filter(|f| f.extension().is_some_and(|e| e == "csv" || e == "vti"))
        .filter(|f| f.starts_with("references"))
        .collect();
    assert!(outputs.len() >= 9, "the references' outputs: {outputs:?}");
    assert_eq!(files(&b1), files(&b3), "the same files");
    for f in &outputs {
        let same = std::fs::read(b1.join(f)).unwrap() == std::fs::read(b3.join(f)).unwrap();
        assert!(
            same,
            "{} differs between --batch 1 and --batch 3",
            f.display()
        );
    }
    // results.csv without its seconds column.
    let rows = |dir: &Path| -> Vec<String> {
        let text = std::fs::read_to_string(dir.join("results.csv")).unwrap();
        let mut lines = text.lines();
        let head: Vec<&str> = lines.next().unwrap().split(',').collect();
        let at = head.iter().position(|&h| h == "seconds").unwrap();
        text.lines()
            .skip(1)
            .map(|l| {
                let mut c: Vec<&str> = l.split(',').collect();
                c.remove(at);
                c.join(",")
            })
            .collect()
    };
    // The batched references did share an ensemble (the unbatched ones did not).
    let batched = |dir: &Path| {
        files(dir)
            .iter()
            .filter(|f| f.starts_with("references") && f.ends_with("summary.json"))
            .filter(|f| {
                let text = std::fs::read_to_string(dir.join(f)).unwrap();
                text.contains("\"batch_cases\": 3")
            })
            .count()
    };
    assert_eq!((batched(&b1), batched(&b3)), (0, 3));
    let (r1, r3) = (rows(&b1), rows(&b3));
    assert_eq!(r1, r3);
    assert_eq!(
        r1.iter().filter(|r| r.contains(",ok,")).count(),
        2,
        "{r1:?}"
    );
    assert!(r1[2].contains("unstable at step 261"), "{}", r1[2]);
}

// ---- Coupled cases (discs: fixed rocks and moving discs) in one ensemble ----
//
// `gpu::batch` with discs: per batch step one submission records every case's coupled step,
// one wait reads back all cases' per-disc forces, the DEMs run on the CPU, one queue write
// uploads all moving-disc states. A case's device commands are those of its single run, so
// its numbers are expected to be the single run's exactly; the bounds asserted are those of
// f32 round-off over a few hundred coupled steps (Δρ/ρ 1e-6, Δu/|u|max 1e-5, disc positions
// 1e-5 cells, velocities 1e-6), far below what a mixed-up case gives (the three cases differ in
// φ_s, seed and Gn, hence in their disc counts and flows).

/// A 36 × 48 single channel with two rocks and moving discs (d = 6), 900 steps as a flux case.
const COUPLED_CHANNEL: &str = r#"
[scene]
kind = "single_channel"
ar = 3.0
phi_s = 0.25
gn = 266
particle_diameter = 6
width = 36
height = 48
seed = 3
[dem]
substeps = 2
stiffness_normal = 2.0
stiffness_tangential = 1.0
friction = 0.5
[flux]
section = 12.0
warmup = 300
window = 300
windows = 2
jam_windows = 2
sample_every = 10
[run]
backend = "gpu"
check_every = 100
particles_every = 200
frames_every = 300
fields_every = 900
"#;

/// Three coupled cases of one grid and variant that differ in φ_s, seed and Gn.
const COUPLED_CASES: [&[&str]; 3] = [
    &[],
    &["scene.phi_s=0.3", "scene.seed=5", "scene.gn=133"],
    &["scene.phi_s=0.2", "scene.seed=7", "scene.gn=400"],
];

fn coupled_batch(over: &[&[&str]]) -> (Vec<Case>, Vec<Scene>) {
    let cases: Vec<Case> = over.iter().map(|o| case(COUPLED_CHANNEL, o)).collect();
    let scenes: Vec<Scene> = cases.iter().map(scene).collect();
    (cases, scenes)
}

/// max |Δpos| (cells) and max |Δvel| over the discs of two solvers.
fn disc_deviation(a: &dyn Solver, b: &dyn Solver) -> (f64, f64) {
    let (ra, rb) = (a.particle_rows(), b.particle_rows());
    assert_eq!(ra.len(), rb.len(), "the same discs");
    let (mut dx, mut dv) = (0.0f64, 0.0f64);
    for (p, q) in ra.iter().zip(&rb) {
        dx = dx.max((p.pos[0] - q.pos[0]).hypot(p.pos[1] - q.pos[1]));
        dv = dv.max((p.vel[0] - q.vel[0]).hypot(p.vel[1] - q.vel[1]));
    }
    (dx, dv)
}

/// How far the moving discs went from their initial positions (the test must move them).
fn max_travel(s: &dyn Solver, scene: &Scene) -> f64 {
    s.particle_rows()
        .iter()
        .zip(&scene.particles)
        .filter(|(_, p)| !p.fixed)
        .map(|(r, p)| (r.pos[0] - p.pos[0]).hypot(r.pos[1] - p.pos[1]))
        .fold(0.0, f64::max)
}

fn coupled_batch_equals_single_runs() {
    let (cases, scenes) = coupled_batch(&COUPLED_CASES);
    let refs: Vec<&Scene> = scenes.iter().collect();
    let prec = cases[0].run.precision;
    let mut batch = gpu_batch(&refs, prec);
    for s in &batch {
        assert_eq!(s.transfer().batch_cases, Some(3), "one coupled ensemble");
    }
    let counts: Vec<usize> = scenes.iter().map(|s| s.particles.len()).collect();
    assert!(
        counts[1] != counts[2],
        "the cases differ in disc count: {counts:?}"
    );
    // Different step counts, booked before any is run: cases drop out of the batch steps.
    let steps = [301u64, 200, 257];
    for (s, &n) in batch.iter_mut().zip(&steps) {
        s.advance(n).unwrap();
    }
    for (k, s) in batch.iter_mut().enumerate() {
        let mut single = create_solver(&scenes[k], BackendChoice::Gpu, prec).unwrap();
        assert_eq!(single.transfer().batch_cases, None);
        single.advance(steps[k]).unwrap();
        let travel = max_travel(single.as_ref(), &scenes[k]);
        let (dx, dv) = disc_deviation(single.as_ref(), s.as_ref());
        let (drho, du, umax) = deviation(single.as_mut(), s.as_mut());
        let same = single.state().unwrap() == s.state().unwrap();
        println!(
            "case {k}: {} discs, travel {travel:.3}, |u|max {umax:.3e}: Δpos {dx:.1e}, \
             Δvel {dv:.1e}, Δρ/ρ {drho:.1e}, Δu/|u|max {du:.1e}, bitwise equal: {same}",
            counts[k]
        );
        assert!(travel > 1e-2, "case {k}: the discs must move: {travel}");
        assert!(umax > 1e-4, "case {k}: the flow must move: {umax}");
        assert!(
            dx <= 1e-5 && dv <= 1e-6,
            "case {k}: Δpos {dx:e}, Δvel {dv:e}"
        );
        assert!(
            drho <= 1e-6 && du <= 1e-5,
            "case {k}: Δρ {drho:e}, Δu {du:e}"
        );
        assert!(s.check(0.5).unwrap().is_none());
    }
    // A snapshot restores one case alone: its lattice and its discs.
    batch[1].snapshot().unwrap();
    let (state, rows) = (batch[1].state().unwrap(), batch[1].particle_rows());
    batch[0].advance(10).unwrap();
    batch[1].advance(7).unwrap();
    assert_ne!(batch[1].particle_rows(), rows, "the discs moved");
    batch[1].restore_snapshot().unwrap();
    assert_eq!(
        batch[1].state().unwrap(),
        state,
        "restore brings case 1 back"
    );
    assert_eq!(batch[1].particle_rows(), rows, "and its discs");
}

/// Gn = 4000 with an eighth of the plastic viscosity: measured on its own (lavapipe) to exceed
/// the default Mach limit at step 138 (the guard every 100 steps finds it at 200 and replays
/// from the snapshot of step 100: lattice and DEM restored inside the batch).
const COUPLED_UNSTABLE: &[&str] = &["scene.gn=4000", "scene.plastic_viscosity=0.05"];

fn an_unstable_coupled_case_stops_alone() {
    let over = [COUPLED_CASES[0], COUPLED_UNSTABLE, COUPLED_CASES[2]];
    let (cases, scenes) = coupled_batch(&over);
    let refs: Vec<&Scene> = scenes.iter().collect();
    let prec = cases[0].run.precision;
    let dir = tempfile::tempdir().unwrap();
    let opts = |tag: &str, k: usize| out_in(dir.path(), tag, k);
    let (mut batch, batched) = run_as_batch(&cases, &scenes, &refs, prec, dir.path());
    assert_eq!(batched[0].transfer.batch_cases, Some(3));
    for k in 0..3 {
        let mut single = create_solver(&scenes[k], BackendChoice::Gpu, prec).unwrap();
        let alone =
            simulation::run(&cases[k], &scenes[k], single.as_mut(), &opts("one", k)).unwrap();
        let b = &batched[k];
        println!(
            "case {k}: {:?} at {} ({:?}: {}), alone {:?} at {}",
            b.status, b.steps_done, b.unstable_step, b.message, alone.status, alone.steps_done
        );
        let want = if k == 1 {
            Status::Unstable
        } else {
            Status::Completed
        };
        assert_eq!(alone.status, want, "case {k} alone");
        assert_eq!(b.status, want, "case {k} batched");
        assert_eq!(b.steps_done, alone.steps_done, "case {k}");
        assert_eq!(b.unstable_step, alone.unstable_step, "case {k}");
        assert_eq!(b.message, alone.message, "case {k}");
        let (dx, dv) = disc_deviation(single.as_ref(), batch[k].as_ref());
        let (drho, du, _) = deviation(single.as_mut(), batch[k].as_mut());
        println!("case {k}: final Δpos {dx:.1e}, Δvel {dv:.1e}, Δρ/ρ {drho:.1e}, Δu {du:.1e}");
        assert!(
            dx <= 1e-5 && dv <= 1e-6,
            "case {k}: Δpos {dx:e}, Δvel {dv:e}"
        );
        if k != 1 {
            assert!(
                drho <= 1e-6 && du <= 1e-5,
                "case {k}: Δρ {drho:e}, Δu {du:e}"
            );
        }
        // The per-case outputs are the single run's, byte for byte.
        let (x, y) = (opts("batch", k).out_dir, opts("one", k).out_dir);
        let read = |d: &Path, f: &str| std::fs::read(d.join(f)).expect(f);
        assert!(
            read(&x, "particles.csv") == read(&y, "particles.csv"),
            "case {k}"
        );
        if k != 1 {
            // The fluxes sampled every 10 steps, all cases' probes in one submission.
            assert!(read(&x, "fluxes.csv") == read(&y, "fluxes.csv"), "case {k}");
        }
        assert_eq!(files(&x), files(&y), "case {k}: the same files");
    }
}

fn coupled_ensemble_transfer_counters() {
    let (cases, scenes) = coupled_batch(&COUPLED_CASES);
    let refs: Vec<&Scene> = scenes.iter().collect();
    let prec = cases[0].run.precision;
    let mut batch = gpu_batch(&refs, prec);
    let discs: u64 = scenes.iter().map(|s| s.particles.len() as u64).sum();
    let moving: u64 = scenes
        .iter()
        .map(|s| s.particles.iter().filter(|p| !p.fixed).count() as u64)
        .sum();
    // The set-up is the three single runs' set-up (initial states, parameters, control rows,
    // case tables, disc tables and their cases, list starts, obstacle entries, the first disc
    // states), less the three rasterisation passes' parameters (48 B), written once per batch
    // instead of once per case.
    let single: u64 = scenes
        .iter()
        .map(|s| {
            let solver = create_solver(s, BackendChoice::Gpu, prec).unwrap();
            solver.transfer().setup.upload_bytes
        })
        .sum();
    assert!(scenes.iter().all(|s| s.geometry.solid_fraction.is_empty()));
    assert_eq!(batch[0].transfer().setup.upload_bytes, single - 2 * 48);
    let n = 120u64;
    for s in &mut batch {
        s.advance(n).unwrap();
    }
    for s in &mut batch {
        assert!(s.check(0.5).unwrap().is_none());
    }
    for s in &batch {
        let t = s.transfer();
        println!("{discs} discs, {moving} moving: {t:?}");
        assert_eq!(t.batch_cases, Some(3));
        assert_eq!(t.steps, n);
        let r = t.run;
        // Per batch step: 12 B of force and torque per disc back (one copy of all cases'),
        // 28 B per moving disc up (one queue write), one submission and one wait; the control
        // rows as set up serve all 120 steps (the same cases step, so their phases against the
        // step parity stay) and are written once (16 B per case) for the guard; the three
        // guards go in one dispatch and one wait reading 4 B per case, each case's limit (16 B)
        // written once.
        assert_eq!(r.readback_bytes, n * 12 * discs + 3 * 4, "{t:?}");
        assert_eq!(r.upload_bytes, n * 28 * moving + 3 * 16 + 3 * 16, "{t:?}");
        assert_eq!(r.submits, n + 1, "{t:?}");
        assert_eq!(r.syncs, n + 1, "{t:?}");
        assert_eq!(r.state_bytes, 0, "no covered-cell or state traffic: {t:?}");
        // The issue's bounds per batch step: 16 B per disc + 64 per case back, 32 B per moving
        // disc + 64 up, at most 2 submissions.
        let per = |v: u64| v as f64 / n as f64;
        assert!(per(r.readback_bytes) <= (16 * discs + 64 * 3) as f64);
        assert!(per(r.upload_bytes) <= (32 * moving + 64) as f64);
        assert!(per(r.submits) <= 2.0);
    }
    // One dispatch per kernel per batch step, whatever K: the first step uses the set-up's
    // rasterisation (collide–stream, covered cells, force sums), every later one rasterises
    // the moving discs again (two more dispatches: the cover and its sizing).
    use rockflow::coupling::CoupledSolver;
    use rockflow::gpu::batch::{batch as gpu_batch_of, GpuBatch};
    use rockflow::gpu::step::DISPATCHES_PER_STEP;
    for k in [1usize, 3] {
        let ctx = rockflow::gpu::context::GpuContext::new(true, prec).expect("adapter");
        let batch = gpu_batch_of::<f32>(ctx, &refs[..k]).expect("batch");
        let mut solvers: Vec<CoupledSolver<GpuBatch<f32>>> =
            CoupledSolver::batch(&refs[..k], batch).expect("coupled");
        let mut run = |steps: u64| {
            for s in solvers.iter_mut() {
                s.advance(steps).unwrap();
            }
            assert!(solvers[0].check(0.5).unwrap().is_none());
            solvers[0].fluid(|b, _| b.dispatches()).unwrap()
        };
        let first = run(1);
        let later = run(4) - first;
        println!("K = {k}: first step {first} dispatches, 4 more steps {later}");
        assert_eq!(first, 3, "K = {k}");
        assert_eq!(later, 4 * DISPATCHES_PER_STEP, "K = {k}");
    }
}

fn gpu_coupled_sweep_batch_equals_unbatched() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("tiny.toml"), COUPLED_CHANNEL).unwrap();
    let spec = d.path().join("sweep.toml");
    std::fs::write(
        &spec,
        "base = \"tiny.toml\"\n[axes]\nar = [2.0, 3.0]\ngn = [133, 266]\n",
    )
    .unwrap();
    for (out, batch) in [("b1", "1"), ("b3", "3")] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_rockflow"))
            .args(["sweep", spec.to_str().unwrap(), "--quiet", "--batch", batch])
            .arg("--out")
            .arg(d.path().join(out))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(0), "--batch {batch}: {err}");
    }
    let (b1, b3) = (d.path().join("b1"), d.path().join("b3"));
    assert_eq!(files(&b1), files(&b3), "the same files");
    let outputs: Vec<_> = files(&b1)
        .into_iter()
        .filter(|f| f.extension().is_some_and(|e| e == "csv" || e == "vti"))
        .filter(|f| !f.ends_with("results.csv") && !f.ends_with("summary.csv"))
        .collect();
    let particles = outputs.iter().filter(|f| f.ends_with("particles.csv"));
    assert!(particles.count() >= 4, "the cases' particles: {outputs:?}");
    for f in &outputs {
        let same = std::fs::read(b1.join(f)).unwrap() == std::fs::read(b3.join(f)).unwrap();
        assert!(
            same,
            "{} differs between --batch 1 and --batch 3",
            f.display()
        );
    }
    // The batched cases did share coupled ensembles (the unbatched ones did not).
    let batched = |dir: &Path| {
        files(dir)
            .iter()
            .filter(|f| f.ends_with("summary.json"))
            .filter(|f| {
                let text = std::fs::read_to_string(dir.join(f)).unwrap();
                text.contains("\"batch_cases\": ")
            })
            .count()
    };
    let (n1, n3) = (batched(&b1), batched(&b3));
    println!("summaries of batched runs: {n1} with --batch 1, {n3} with --batch 3");
    assert_eq!(n1, 0);
    assert!(n3 >= 3, "{n3}");
}

/// The batched coupled layout (`gpu::layout`) of the three coupled
/// cases plus one with immersed obstacles: each case's disc rows are its own
/// (`gpu::layout::regions_of`) with the region offsets shifted, and the regions and obstacle
/// entries of all cases tile the entries exactly, rocks first, then obstacles, then moving
/// discs, each pass one contiguous range over all cases.
fn coupled_batch_layout() {
    use rockflow::gpu::layout::{region_side, regions_of, BatchLayout, CaseDiscs};
    let (_, mut scenes) = coupled_batch(&COUPLED_CASES);
    let with_obstacles = scenes[1].clone();
    scenes.push(with_obstacles);
    // The fourth case's obstacle entries (only their count matters to the layout).
    scenes[3].obstacle_cells = vec![(0, 0.5); 37];
    let radii: Vec<Vec<f64>> = scenes
        .iter()
        .map(|s| s.particles.iter().map(|p| p.radius + 0.25).collect())
        .collect();
    let fixed: Vec<Vec<bool>> = scenes
        .iter()
        .map(|s| s.particles.iter().map(|p| p.fixed).collect())
        .collect();
    let discs: Vec<CaseDiscs> = (0..scenes.len())
        .map(|c| CaseDiscs {
            radii: &radii[c],
            fixed: &fixed[c],
            n_static: scenes[c].obstacle_cells.len() as u64,
        })
        .collect();
    let cells = 1000;
    let l = BatchLayout::new(&discs, cells);
    // Every global entry range: (start, length, pass 0 rocks / 1 obstacles / 2 moving).
    let mut ranges = Vec::new();
    let (mut n_discs, mut records, mut list_len) = (0usize, 0u64, 0u64);
    for (c, d) in discs.iter().enumerate() {
        let (rows, at) = regions_of(d.radii, d.fixed, d.n_static);
        let row = l.cases[c];
        assert_eq!(row.disc_base as usize, n_discs, "case {c} disc base");
        assert_eq!(row.record_base as u64, records, "case {c} record base");
        assert_eq!(row.cell_base as u64, c as u64 * cells, "case {c} cell base");
        assert_eq!(row.list_base as u64, list_len, "case {c} list base");
        assert_eq!(
            row.moving_list as u64, at.statics,
            "case {c}: the single run's F"
        );
        for (k, r) in rows.iter().enumerate() {
            let g = &l.discs[n_discs + k];
            assert_eq!([g[0], g[1], g[3]], [r[0], r[1], r[3]], "case {c} disc {k}");
            assert_eq!(r[3], region_side(d.radii[k]), "case {c} disc {k} side");
            assert_eq!(g[2], row.global_entry(at, r[2]), "case {c} disc {k} offset");
            assert_eq!(l.disc_case[n_discs + k] as usize, c);
            ranges.push((
                g[2] as u64,
                (r[3] as u64).pow(2),
                if d.fixed[k] { 0 } else { 2 },
            ));
        }
        if d.n_static > 0 {
            ranges.push((row.statics_at as u64, d.n_static, 1));
        }
        n_discs += rows.len();
        records += d.radii.len() as u64 + u64::from(d.n_static > 0);
        list_len += at.total;
    }
    assert_eq!(
        (l.discs.len(), l.records, l.list_len),
        (n_discs, records, list_len)
    );
    ranges.sort();
    let mut next = 0;
    for &(start, len, pass) in &ranges {
        assert_eq!(start, next, "the entry ranges tile [0, total)");
        let (lo, hi) = [(0, l.rocks), (l.rocks, l.statics), (l.statics, l.total)][pass];
        assert!(
            start >= lo && start + len <= hi,
            "pass {pass} range in its block"
        );
        next = start + len;
    }
    assert_eq!(next, l.total);
    assert!(l.rocks > 0 && l.total > l.statics && l.statics - l.rocks == 37);
}

/// The batched coupled step's dispatch counter (5 per step with moving discs, for K = 1 and
/// K = 3), and a case's snapshot, restore and upload by block copies: a restored case gets its
/// snapshot's populations bitwise, the others keep theirs; the batched guard flags each case
/// alone (issue 9, item 3, step 5).
fn batched_coupled_snapshot_and_dispatches() {
    use rockflow::gpu::context::GpuContext;
    use rockflow::gpu::step::{BatchStep, DISPATCHES_PER_STEP};
    let (cases, scenes) = coupled_batch(&COUPLED_CASES);
    let ctx = GpuContext::new(true, cases[0].run.precision).expect("adapter");
    // One step of the cases marked in `stepping`, each its own submission (the first with the
    // first cover); flips the stepping cases' halves.
    let step = |batch: &BatchStep<f32>, half: &mut [u32], stepping: &[bool], first: bool| {
        let rows: Vec<[u32; 4]> = (0..half.len())
            .map(|c| [u32::from(stepping[c]), half[c], 0, 0])
            .collect();
        batch.set_control(&ctx, &rows);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            if first {
                batch.cover().expect("discs").record_first_cover(&mut pass);
            }
            batch.record_step(&mut pass, 0, !first, false);
        }
        ctx.queue.submit([enc.finish()]);
        for (h, _) in half.iter_mut().zip(stepping).filter(|(_, &s)| s) {
            *h ^= 1;
        }
    };
    for k in [1usize, 3] {
        let refs: Vec<&Scene> = scenes.iter().take(k).collect();
        let batch = BatchStep::<f32>::new(&ctx, &refs).expect("batch step");
        let mut half = vec![0u32; k];
        let all = vec![true; k];
        step(&batch, &mut half, &all, true);
        for n in 1..4 {
            let before = batch.dispatches();
            step(&batch, &mut half, &all, false);
            let per_step = batch.dispatches() - before;
            println!("K = {k}, step {n}: {per_step} dispatches");
            assert_eq!(per_step, DISPATCHES_PER_STEP, "K = {k}, step {n}");
        }
    }
    let refs: Vec<&Scene> = scenes.iter().collect();
    let batch = BatchStep::<f32>::new(&ctx, &refs).expect("batch step");
    let mut half = [0u32; 3];
    step(&batch, &mut half, &[true; 3], true);
    for _ in 0..3 {
        step(&batch, &mut half, &[true; 3], false);
    }
    let state = |c: usize, half: &[u32]| batch.download(&ctx, c, half[c]).expect("state");
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    batch.record_snapshot(&mut enc, 1, half[1]);
    ctx.queue.submit([enc.finish()]);
    let saved: Vec<Vec<f32>> = (0..3).map(|c| state(c, &half)).collect();
    // Cases 0 and 1 go on (an odd count: case 1 ends in the other half), case 2 sits out.
    for _ in 0..3 {
        step(&batch, &mut half, &[true, true, false], false);
    }
    let bits = |f: &[f32]| f.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_ne!(bits(&state(1, &half)), bits(&saved[1]), "case 1 moved on");
    assert_eq!(bits(&state(2, &half)), bits(&saved[2]), "case 2 sat out");
    let case0 = state(0, &half);
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    batch.record_restore(&mut enc, 1, half[1]);
    ctx.queue.submit([enc.finish()]);
    assert_eq!(
        bits(&state(1, &half)),
        bits(&saved[1]),
        "restore brings case 1 back"
    );
    assert_eq!(
        bits(&state(0, &half)),
        bits(&case0),
        "case 0 kept by the restore"
    );
    assert_eq!(
        bits(&state(2, &half)),
        bits(&saved[2]),
        "case 2 kept by the restore"
    );
    // An upload replaces one case's populations alone.
    let bytes = batch.upload(&ctx, 0, half[0], &saved[1]);
    assert_eq!(bytes as usize, 4 * saved[1].len(), "the whole state, f32");
    assert_eq!(bits(&state(0, &half)), bits(&saved[1]), "case 0 uploaded");
    assert_eq!(
        bits(&state(1, &half)),
        bits(&saved[1]),
        "case 1 kept by the upload"
    );
    assert_eq!(
        bits(&state(2, &half)),
        bits(&saved[2]),
        "case 2 kept by the upload"
    );
    // Every case's forces in one contiguous copy, case c's at 12 · disc_base.
    let all = batch.all_forces(&ctx).expect("forces");
    for c in 0..3 {
        let (at, len) = batch.force_range(c);
        let (at, len) = (at as usize / 12, len as usize / 12);
        assert!(len > 0, "case {c} has discs");
        assert_eq!(
            all[at..at + len],
            batch.forces(&ctx, c).expect("forces"),
            "case {c}"
        );
    }
    // Every case's guard in one dispatch, each over the half its control row names.
    let rows: Vec<[u32; 4]> = half.iter().map(|&h| [0, h, 0, 0]).collect();
    batch.set_control(&ctx, &rows);
    let guard = |mach: [f64; 3]| {
        assert_eq!(batch.set_guard_limits(&ctx, &mach), 48, "one row per case");
        batch.guard_flags(&ctx).expect("guard")
    };
    assert_eq!(guard([0.5; 3]), [false; 3], "every case stable");
    assert_eq!(
        guard([0.5, 0.5, 1e-9]),
        [false, false, true],
        "a tiny limit fails case 2 alone"
    );
    batch.upload(&ctx, 1, half[1], &vec![f32::NAN; saved[1].len()]);
    assert_eq!(
        guard([0.5; 3]),
        [false, true, false],
        "a non-finite state fails case 1 alone"
    );
}

/// The GPU batch solvers of `scenes` (one ensemble per grid and variant).
fn gpu_batch(scenes: &[&Scene], prec: rockflow::case::Precision) -> Vec<Box<dyn Solver>> {
    create_batch_solvers(scenes, BackendChoice::Gpu, prec)
        .into_iter()
        .map(|s| s.expect("batch solver"))
        .collect()
}

/// Run options writing into `dir/{tag}{k}`.
fn out_in(dir: &std::path::Path, tag: &str, k: usize) -> RunOptions {
    RunOptions {
        out_dir: dir.join(format!("{tag}{k}")),
        ..Default::default()
    }
}

/// Runs the cases as one GPU batch (`simulation::run_batch`), outputs in `dir/batch{k}`;
/// returns the batch's solvers (holding the final states) and the summaries.
fn run_as_batch(
    cases: &[Case],
    scenes: &[Scene],
    refs: &[&Scene],
    prec: rockflow::case::Precision,
    dir: &std::path::Path,
) -> (Vec<Box<dyn Solver>>, Vec<simulation::Summary>) {
    let mut batch = gpu_batch(refs, prec);
    let jobs = batch
        .iter_mut()
        .enumerate()
        .map(|(k, s)| BatchCase {
            case: &cases[k],
            scene: &scenes[k],
            solver: s.as_mut(),
            opts: out_in(dir, "batch", k),
        })
        .collect();
    let summaries = simulation::run_batch(jobs)
        .into_iter()
        .map(|r| r.unwrap())
        .collect();
    (batch, summaries)
}
