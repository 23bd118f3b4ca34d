//! The coupled step resident on the GPU (lavapipe in CI): the device's rasterisation of the
//! discs equals the CPU's (`fluid::imb::rasterize`): the same covered cells, the same two slots
//! per cell and the same ε to round-off; the flux probes reduced on the device equal the host
//! evaluation; and the host–device traffic is exactly what the design says: per coupled step one
//! submission, one wait, 12 bytes read back per disc and 28 bytes uploaded per moving disc.
//! Runs under its own harness (`harness = false`): without an adapter every test FAILS where
//! `CI` or `ROCKFLOW_REQUIRE_GPU=1` is set, and is reported as skipped in the summary elsewhere.

mod common;
use common::*;
use rockflow::case::{BackendChoice, Precision};
use rockflow::coupling::{CoupledSolver, FluxProbe, Solver, Transfer};
use rockflow::fluid::imb::{rasterize, Coverage};
use rockflow::gpu::batch::GpuBatch;
use rockflow::gpu::context::GpuContext;
use rockflow::scene::Scene;
use std::path::Path;

/// A box with a wall in x and a period in y, a solid block, two overlapping rocks with a third
/// over both (cells under three discs: the two of largest ε are kept), a junction of a rock and
/// two moving discs 0.1 apart (cells shared by a rock and a moving disc, and by two moving
/// discs), a moving disc
/// across the periodic edge, one 0.2 from the wall, and one over the block's edge (its cells
/// inside the block are not covered).
const CASE: &str = r#"
[domain]
nx = 61
ny = 47
[boundary]
x = "wall"
y = "periodic"
[fluid]
viscosity = 0.1
[[obstacles]]
shape = "rectangle"
x0 = 48.0
y0 = 30.0
x1 = 55.0
y1 = 36.0
[[particles]]
x = 14.3
y = 12.2
radius = 6.1
fixed = true
[[particles]]
x = 20.5
y = 13.7
radius = 4.4
fixed = true
[[particles]]
x = 17.9
y = 17.1
radius = 3.7
fixed = true
[[particles]]
x = 40.5
y = 24.022
radius = 3.0
fixed = true
[[particles]]
x = 37.4499
y = 18.739
radius = 3.0
density = 2.0
[[particles]]
x = 43.5501
y = 18.739
radius = 3.0
density = 2.0
[[particles]]
x = 30.37
y = 1.3
radius = 3.2
density = 1.5
[[particles]]
x = 3.2
y = 33.6
radius = 3.0
density = 1.5
[[particles]]
x = 51.1
y = 37.5
radius = 2.6
density = 1.5
[dem]
gravity = [0.0, -2e-5]
stiffness_normal = 1.0
"#;

fn main() -> std::process::ExitCode {
    gpu_test_main(&[
        (
            "gpu_rasterisation_equals_cpu_rasterisation",
            gpu_rasterisation_equals_cpu_rasterisation,
        ),
        (
            "f32_rasterisation_differs_at_most_by_flipped_samples",
            f32_rasterisation_differs_at_most_by_flipped_samples,
        ),
        (
            "gpu_flux_probes_equal_the_host_evaluation",
            gpu_flux_probes_equal_the_host_evaluation,
        ),
        (
            "transfer_counters_match_the_design",
            transfer_counters_match_the_design,
        ),
        (
            "summary_reports_the_transfer_per_step",
            summary_reports_the_transfer_per_step,
        ),
        (
            "gpu_rasterises_the_hydraulic_radius",
            gpu_rasterises_the_hydraulic_radius,
        ),
        (
            "device_memory_estimate_matches_the_allocator",
            device_memory_estimate_matches_the_allocator,
        ),
    ])
}

/// Compares two coverages cell by cell: the same cells with the same discs in the same
/// slots. Returns the largest ε difference, the cells under three or more discs and the
/// cells on the edge rows y = 0 and y = ny − 1 (the periodic seam).
fn compare(cpu: &Coverage, gpu: &Coverage) -> (f32, usize, usize) {
    assert_eq!(cpu.rows.len(), gpu.rows.len());
    let mut worst: f32 = 0.0;
    let mut seam = 0;
    let ny = cpu.rows.len();
    for (y, (a, b)) in cpu.rows.iter().zip(&gpu.rows).enumerate() {
        let xs =
            |r: &Vec<rockflow::fluid::imb::CoveredCell>| r.iter().map(|c| c.x).collect::<Vec<_>>();
        assert_eq!(xs(a), xs(b), "row {y}: covered cells differ");
        for (c, d) in a.iter().zip(b) {
            assert_eq!(c.ids, d.ids, "cell ({}, {y}): slots differ", c.x);
            for s in 0..2 {
                worst = worst.max((c.eps[s] - d.eps[s]).abs());
            }
        }
        if y == 0 || y == ny - 1 {
            seam += a.len();
        }
    }
    assert_eq!(cpu.overfull_cells, gpu.overfull_cells);
    (worst, cpu.overfull_cells, seam)
}

fn gpu_rasterisation_equals_cpu_rasterisation() {
    for method in ["sampled", "linear"] {
        let c = case(CASE, &[&format!("coupling.solid_fraction=\"{method}\"")]);
        let scene = Scene::build(&c, Path::new("<test>")).unwrap();
        let mut gpu = coupled_gpu_solver(&scene, true);
        for step in [0u64, 40] {
            gpu.advance(step).unwrap();
            let here = disc_states(&gpu.particle_rows(), &scene);
            let cpu = rasterize(
                &here,
                &scene.geometry,
                c.coupling.solid_fraction,
                c.coupling.samples,
            );
            let dev = gpu
                .fluid(|b, c| b.coverage(c))
                .unwrap()
                .unwrap()
                .expect("discs");
            let (worst, overfull, seam) = compare(&cpu, &dev);
            let covered: usize = cpu.rows.iter().map(Vec::len).sum();
            eprintln!(
                "{method}, after {step} steps: {covered} covered cells, {overfull} under three discs, {seam} on the seam rows, max |Δε| = {worst:e}"
            );
            // The scene exercises the three-disc rule, the periodic seam and the solid block.
            assert!(
                overfull >= 2 && seam > 0,
                "{overfull} overfull, {seam} seam cells"
            );
            let geo = &scene.geometry;
            let d = &here[8];
            let mut shadowed = 0;
            for y in 30..36 {
                for x in 48..55 {
                    let (dx, dy) = (x as f64 + 0.5 - d.pos[0], y as f64 + 0.5 - d.pos[1]);
                    let eps = rockflow::fluid::imb::solid_fraction(
                        dx,
                        dy,
                        d.radius,
                        c.coupling.solid_fraction,
                        c.coupling.samples,
                    );
                    if geo.is_solid(x, y) && eps > 0.0 {
                        shadowed += 1;
                        assert!(dev.rows[y].iter().all(|cell| cell.x as usize != x));
                    }
                }
            }
            assert!(shadowed > 0, "disc 8 must reach into the block");
            // f64 positions and ε on the device: ε equal to the last bit (measured 0).
            assert!(worst <= 1e-7, "{method}: max |Δε| = {worst:e}");
        }
        // The discs moved between the two comparisons (the moving pass re-rasterised them).
        let rows = gpu.particle_rows();
        let moved = (rows[4].pos[1] - scene.particles[4].pos[1]).abs();
        assert!(moved > 1e-6, "disc 4 moved {moved:e}");
        // A rasterisation no step used (the download above), then a restore of the disc
        // states (to the start): the unused counts are cleared before the next rasterisation.
        gpu.restore_snapshot().unwrap();
        let here = disc_states(&gpu.particle_rows(), &scene);
        let cpu = rasterize(
            &here,
            &scene.geometry,
            c.coupling.solid_fraction,
            c.coupling.samples,
        );
        let dev = gpu
            .fluid(|b, c| b.coverage(c))
            .unwrap()
            .unwrap()
            .expect("discs");
        let (worst, _, _) = compare(&cpu, &dev);
        assert!(
            worst <= 1e-7,
            "{method} after a restore: max |Δε| = {worst:e}"
        );
    }
}

/// `coupling.hydraulic_radius = 0.8`: the device covers the moving discs with 0.8 R (the rocks
/// with R), the same cells and ε as the CPU's rasterisation of those radii, and fewer covered
/// cells than at r_h = 1; the discs' own radii (contacts, outputs) stay R.
fn gpu_rasterises_the_hydraulic_radius() {
    let full = Scene::build(&case(CASE, &[]), Path::new("<test>")).unwrap();
    let c = case(CASE, &["coupling.hydraulic_radius=0.8"]);
    let scene = Scene::build(&c, Path::new("<test>")).unwrap();
    let mut gpu = coupled_gpu_solver(&scene, true);
    gpu.advance(20).unwrap();
    let here = disc_states(&gpu.particle_rows(), &scene);
    for (d, p) in here.iter().zip(&scene.particles) {
        let want = if p.fixed { p.radius } else { 0.8 * p.radius };
        assert_eq!(d.radius, want);
    }
    let cpu = rasterize(
        &here,
        &scene.geometry,
        c.coupling.solid_fraction,
        c.coupling.samples,
    );
    let dev = gpu
        .fluid(|b, c| b.coverage(c))
        .unwrap()
        .unwrap()
        .expect("discs");
    let (worst, _, _) = compare(&cpu, &dev);
    // f64 positions and ε on the device: equal to the last bit (measured 0).
    assert!(worst <= 1e-7, "max |Δε| = {worst:e}");
    let at_full = rasterize(
        &disc_states(&gpu.particle_rows(), &full),
        &full.geometry,
        c.coupling.solid_fraction,
        c.coupling.samples,
    );
    let count = |cov: &Coverage| cov.rows.iter().map(Vec::len).sum::<usize>();
    assert!(
        count(&dev) < count(&at_full),
        "{} vs {}",
        count(&dev),
        count(&at_full)
    );
    let radii = gpu.particle_radii();
    assert!(radii
        .iter()
        .zip(&scene.particles)
        .all(|(r, p)| *r == p.radius));
}

/// Without SHADER_F64 the device rasterises in f32 with the positions split into hi + lo
/// parts: a sub-sample lying within f32 round-off of a disc's edge may flip, a 1/16 change of
/// that cell's ε; everything else agrees.
fn f32_rasterisation_differs_at_most_by_flipped_samples() {
    let c = case(CASE, &[]);
    let scene = Scene::build(&c, Path::new("<test>")).unwrap();
    let gpu = coupled_gpu_solver(&scene, false);
    let here = disc_states(&gpu.particle_rows(), &scene);
    let cpu = rasterize(
        &here,
        &scene.geometry,
        c.coupling.solid_fraction,
        c.coupling.samples,
    );
    let dev = gpu
        .fluid(|b, c| b.coverage(c))
        .unwrap()
        .unwrap()
        .expect("discs");
    let (worst, _, _) = compare(&cpu, &dev);
    eprintln!("f32 positions: max |Δε| = {worst:e}");
    assert!(worst <= 1.0 / 16.0 + 1e-6, "max |Δε| = {worst:e}");
}

/// Per-cell probes in a uniform flow u0 (no force, no walls in the probed rows' reach are
/// needed: the probes read the streamed state) give (1 − ε)·|u0|: the device's ε per cell,
/// through the slot choice of `covered_main`, against the CPU's; and a section probe and a
/// throat-like probe after 30 coupled steps agree with the CPU backend's.
fn gpu_flux_probes_equal_the_host_evaluation() {
    let c = case(
        CASE,
        &["initial.velocity=[0.0, -0.02]", "boundary.x=\"periodic\""],
    );
    let scene = Scene::build(&c, Path::new("<test>")).unwrap();
    let (_, mut cpu) = solver(&c, BackendChoice::Cpu);
    let mut gpu = coupled_gpu_solver(&scene, true);
    let nx = scene.geometry.nx;
    let n = [0.0, -1.0];
    // Rows through the rocks' triple overlap, the junction, the seam and the block.
    let rows = [12usize, 16, 20, 21, 0, 46, 33];
    for s in [cpu.as_mut(), &mut gpu as &mut dyn Solver] {
        for &y in &rows {
            for x in 0..nx {
                s.add_probe(FluxProbe::Cells {
                    cells: vec![(x + nx * y, 1.0)],
                    normal: n,
                })
                .unwrap();
            }
            s.add_probe(FluxProbe::Row { y, normal: n }).unwrap();
        }
    }
    let (a, b) = (cpu.probe_fluxes().unwrap(), gpu.probe_fluxes().unwrap());
    assert_eq!(a.len(), b.len());
    // Each row gave nx single-cell probes, then its row probe.
    let (mut cell_worst, mut row_worst): (f64, f64) = (0.0, 0.0);
    for (k, (p, q)) in a.iter().zip(&b).enumerate() {
        if k % (nx + 1) == nx {
            row_worst = row_worst.max((p - q).abs() / p.abs());
        } else {
            cell_worst = cell_worst.max((p - q).abs());
        }
    }
    eprintln!(
        "step 0: single cells max |Δq| = {cell_worst:e} (|u0| = 0.02), rows max |Δq|/|q| = {row_worst:e}"
    );
    // A cell's q = (1 − ε)·|u0|: |Δε| ≤ 2.5e-7 (measured: |Δq| 1e-9 or less, the f32
    // velocity); a row sums 61 f32 terms (measured 1.1e-7 relative).
    assert!(cell_worst < 5e-9, "single cells: max |Δq| = {cell_worst:e}");
    assert!(row_worst < 1e-6, "rows: max |Δq|/|q| = {row_worst:e}");
    cpu.advance(30).unwrap();
    gpu.advance(30).unwrap();
    let (a, b) = (cpu.probe_fluxes().unwrap(), gpu.probe_fluxes().unwrap());
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut worst: f64 = 0.0;
    for (p, q) in a.iter().zip(&b) {
        worst = worst.max((p - q).abs() / scale);
    }
    eprintln!("after 30 coupled steps: max |Δq|/max|q| = {worst:e}");
    assert!(worst < 1e-5, "max |Δq|/max|q| = {worst:e}");
}

fn delta(a: Transfer, b: Transfer) -> Transfer {
    a - b
}

/// The traffic of each operation on the gpu_particles scene of 2 discs (1 moving), exactly.
fn transfer_counters_match_the_design() {
    let c = case(
        r#"
[domain]
nx = 41
ny = 67
[boundary]
x = "wall"
y = "wall"
[fluid]
viscosity = 0.1
[[particles]]
x = 18.3
y = 44.6
radius = 5.2
density = 2.0
[[particles]]
x = 26.0
y = 20.0
radius = 6.0
fixed = true
[dem]
gravity = [0.0, -2e-5]
stiffness_normal = 1.0
"#,
        &[],
    );
    let scene = Scene::build(&c, Path::new("<test>")).unwrap();
    let mut s = coupled_gpu_solver(&scene, true);
    let t0 = s.transfer().run;
    assert_eq!(t0, Transfer::default(), "set-up is counted apart");
    let mut last = t0;
    let mut step = |s: &mut CoupledSolver<GpuBatch<f32>>,
                    f: &dyn Fn(&mut CoupledSolver<GpuBatch<f32>>)| {
        f(s);
        let now = s.transfer().run;
        let d = delta(now, last);
        last = now;
        d
    };
    let t = |upload_bytes, readback_bytes, submits, syncs, state_bytes| Transfer {
        upload_bytes,
        readback_bytes,
        submits,
        syncs,
        state_bytes,
    };
    // A coupled step: one submission (rasterise, step, covered cells, forces, copy), one wait
    // for 2 × 12 bytes of forces, and the moving disc's 28 bytes.
    assert_eq!(
        step(&mut s, &|s| s.advance(10).unwrap()),
        t(280, 240, 10, 10, 0)
    );
    // The guard: one dispatch and one wait for its 4-byte flag per case; the limit (16 B) is
    // written once, and so are the control rows the guard reads (16 B per case).
    assert_eq!(
        step(&mut s, &|s| assert!(s.check(0.5).unwrap().is_none())),
        t(32, 4, 1, 1, 0)
    );
    // The same state and limit again: the flags of the last guard, nothing moves.
    assert_eq!(
        step(&mut s, &|s| assert!(s.check(0.5).unwrap().is_none())),
        t(0, 0, 0, 0, 0)
    );
    // A snapshot is a device-side copy, recorded into the next submission.
    assert_eq!(step(&mut s, &|s| s.snapshot().unwrap()), t(0, 0, 0, 0, 0));
    // A row probe: registered on the host; its tables go up at the first sample.
    assert_eq!(
        step(&mut s, &|s| {
            s.add_probe(FluxProbe::Row {
                y: 10,
                normal: [0.0, -1.0],
            })
            .unwrap();
        }),
        t(0, 0, 0, 0, 0)
    );
    // The first sample: 41 cells and weights, two offsets and the probe's case, the normal
    // and the parameters, once, and the control rows that rasterise the disc that moved
    // (16 B); one submission (the snapshot's copy, the rasterisation, the probe) and one
    // wait reading back one f32.
    assert_eq!(
        step(&mut s, &|s| assert_eq!(s.probe_fluxes().unwrap().len(), 1)),
        t(41 * 4 + 41 * 4 + 12 + 8 + 16 + 16, 4, 1, 1, 0)
    );
    // A restore copies on the device and uploads every disc's state.
    assert_eq!(
        step(&mut s, &|s| s.restore_snapshot().unwrap()),
        t(56, 0, 1, 0, 0)
    );
    // Field outputs download the state (three buffers of three f32 populations per cell).
    let cells = 41 * 67;
    assert_eq!(
        step(&mut s, &|s| drop(s.macroscopic().unwrap())),
        t(0, 0, 0, 0, 3 * 3 * 4 * cells)
    );
    // The CPU backend moves nothing.
    let (_, mut cpu) = solver(&c, BackendChoice::Cpu);
    cpu.advance(5).unwrap();
    cpu.check(0.5).unwrap();
    let tc = cpu.transfer();
    assert_eq!(
        (tc.setup, tc.run),
        (Transfer::default(), Transfer::default())
    );
}

/// summary.json's per-step figures of a 100-step run (guard and snapshot at steps 50 and
/// 100, no flux) against the counts above: readback 12 B per disc + 2 × 4/100 (the guards'
/// flags), upload 28 B per moving disc + 64/100 (the limit once, the control rows of each
/// guard and of the steps after the first), submits and syncs 1 + 2/100 per step (the
/// snapshots' copies go into the next step's submission); within the targets 16 B/disc + 64,
/// 32 B/moving disc + 64 and 2 submits.
fn summary_reports_the_transfer_per_step() {
    let c = case(
        &CASE.replace(
            "[dem]",
            "[run]\nsteps = 100\ncheck_every = 50\nparticles_every = 0\nframes_every = 0\n[dem]",
        ),
        &[],
    );
    let scene = Scene::build(&c, Path::new("<test>")).unwrap();
    let mut s = coupled_gpu_solver(&scene, true);
    let dir = tempfile::tempdir().unwrap();
    let opts = rockflow::simulation::RunOptions {
        out_dir: dir.path().to_path_buf(),
        progress: false,
        ..Default::default()
    };
    let summary = rockflow::simulation::run(&c, &scene, &mut s, &opts).unwrap();
    let (discs, moving) = (9.0, 5.0);
    let t = summary.transfer;
    eprintln!("{t:?}");
    let near = |a: f64, b: f64| (a - b).abs() < 1e-9;
    assert!(near(t.readback_bytes_per_step, 12.0 * discs + 8.0 / 100.0));
    assert!(near(t.upload_bytes_per_step, 28.0 * moving + 64.0 / 100.0));
    assert!(near(t.submits_per_step, 1.02));
    assert!(near(t.syncs_per_step, 1.02));
    assert!(t.readback_bytes_per_step <= 16.0 * discs + 64.0);
    assert!(t.upload_bytes_per_step <= 32.0 * moving + 64.0);
    assert!(t.submits_per_step <= 2.0);
    // The final fields and the two mass sums downloaded the state: 3 × 3 × 4 bytes a cell.
    assert_eq!(t.state_readback_bytes, 3 * 36 * 61 * 47);
}

/// `rockflow check`'s device-memory estimate (`gpu::device::device_bytes_estimate`) against
/// what the allocator reports once the solver is built (all its buffers, before any output
/// download, so without the estimate's one state-sized staging buffer), for the discs and
/// rocks of CASE and for a fluid-only grid; and a device-local memory below the estimate is
/// refused as `OutOfDeviceMemory`, naming the bytes.
fn device_memory_estimate_matches_the_allocator() {
    use rockflow::gpu::device::{device_bytes_estimate, fits_device};
    let no_discs = CASE.split("[[particles]]").next().unwrap().to_string();
    for (label, text) in [("discs", CASE.to_string()), ("fluid only", no_discs)] {
        let case = common::case(&text, &[]);
        let scene = Scene::build(&case, Path::new("case.toml")).expect("scene");
        let estimate = device_bytes_estimate(&scene, 4);
        let staging = 9 * 4 * scene.geometry.cells() as u64;
        let ctx = GpuContext::new(true, Precision::F32).expect("adapter");
        assert!(
            ctx.device_local_bytes.is_some_and(|b| b > 0),
            "a Vulkan adapter reports its device-local heap"
        );
        let backend = ctx.info.backend;
        let dev = ctx.device.clone();
        let _gpu = rockflow::gpu::batch::batch::<f32>(ctx, &[&scene]).expect("gpu batch");
        // wgpu's Vulkan and DX12 devices sub-allocate through gpu-allocator and always report
        // (wgpu-hal `generate_allocator_report`); the comparison is this test's point, so an
        // adapter without a report fails it rather than passing it unchecked.
        let report = dev.generate_allocator_report().unwrap_or_else(|| {
            panic!(
                "{label}: the {backend:?} allocator gives no report, so the estimate \
                 ({estimate} B) cannot be checked; run on Vulkan (lavapipe) or DX12"
            )
        });
        // The solver's own buffers; wgpu's internal ones are its zero-initialisation buffer
        // (in the estimate as WGPU_INTERNAL_BYTES) and the set-up uploads' staging (freed).
        let allocated: u64 = report
            .allocations
            .iter()
            .filter(|a| !a.name.starts_with("(wgpu internal)"))
            .map(|a| a.size)
            .sum();
        let built = estimate - staging - rockflow::gpu::device::WGPU_INTERNAL_BYTES;
        let rel = (allocated as f64 - built as f64).abs() / built as f64;
        eprintln!(
            "{label}: allocated {allocated} B, estimate without staging {built} B ({rel:.3e})"
        );
        // The buffers the estimate leaves out (parameters, guard, the rasteriser's uniforms:
        // ≤ 116 B each) and the allocator's alignment of each buffer (to 4 B here).
        assert!(
            allocated.abs_diff(built) <= 2048,
            "{label}: allocated {allocated} B vs estimated {built} B"
        );
        let mut small = GpuContext::new(true, Precision::F32).expect("adapter");
        small.device_local_bytes = Some(estimate - 1);
        match fits_device(&small, &scene, 4) {
            Err(rockflow::gpu::GpuError::OutOfDeviceMemory { needed, .. }) => {
                assert_eq!(needed, estimate)
            }
            other => panic!("{label}: expected OutOfDeviceMemory, got {other:?}"),
        }
        small.device_local_bytes = Some(estimate);
        assert_eq!(fits_device(&small, &scene, 4).unwrap(), estimate);
    }
}
