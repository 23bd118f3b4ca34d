//! `rockflow bench`: MLUPS of every backend × precision × collision × rheology at several grid
//! sizes, beside a plain copy measured in the same run, so each figure also reads as a
//! fraction of this machine's memory bandwidth.

use crate::backend::create_solver;
use crate::case::{BackendChoice, Case, Precision};
use crate::fluid::{BoundaryKind, CollisionKind};
use crate::scene::Scene;
use rayon::prelude::*;
use std::fmt::Write;
use std::time::Instant;

/// A channel (walls in y, force along x): Newtonian, or Bingham with a plug in the middle.
pub fn bench_case(n: usize, precision: Precision, collision: CollisionKind, bingham: bool) -> Case {
    let mut c = Case::default();
    c.domain.nx = n;
    c.domain.ny = n;
    c.boundary.y = BoundaryKind::Wall;
    c.fluid.viscosity = Some(0.1);
    c.fluid.body_force = [1e-6 * (256.0 / n as f64).powi(2), 0.0];
    if bingham {
        // Plug half-width a quarter of the half-channel: τ0 = G·H/8.
        c.fluid.yield_stress = c.fluid.body_force[0] * n as f64 / 8.0;
        c.fluid.regularization = Some(1e5);
    }
    c.run.precision = precision;
    c.run.collision = collision;
    c
}

/// CPU copy bandwidth (bytes read + written per second) over `bytes` of f32: the best of
/// repeated parallel copies, after touching both buffers so page faults are not timed.
pub fn cpu_copy_bandwidth(bytes: usize, seconds: f64) -> f64 {
    let n = bytes / 4;
    let src = vec![1.0f32; n];
    let mut dst = vec![2.0f32; n];
    let chunk = 1 << 16;
    let mut best = f64::INFINITY;
    let t = Instant::now();
    let mut reps = 0;
    while t.elapsed().as_secs_f64() < seconds || reps < 5 {
        let r = Instant::now();
        dst.par_chunks_mut(chunk)
            .zip(src.par_chunks(chunk))
            .for_each(|(d, s)| d.copy_from_slice(s));
        best = best.min(r.elapsed().as_secs_f64());
        reps += 1;
    }
    std::hint::black_box(&dst);
    2.0 * (n * 4) as f64 / best
}

/// GPU copy bandwidth with the copy kernel, or None without an adapter.
pub fn gpu_copy_bandwidth(seconds: f64) -> Option<(f64, String)> {
    let ctx = crate::gpu::context::GpuContext::new(true, Precision::F32).ok()?;
    Some((
        crate::gpu::device::copy_bandwidth(&ctx, seconds),
        ctx.describe(),
    ))
}

/// Steps a case for at least `seconds` (after a warm-up) and returns MLUPS and the adapter.
pub fn measure(case: &Case, backend: BackendChoice, seconds: f64) -> anyhow::Result<(f64, String)> {
    let scene = Scene::build(case, std::path::Path::new("<bench>"))?;
    let mut solver = create_solver(&scene, backend, case.run.precision)?;
    solver.advance(3)?;
    solver.check(10.0)?;
    let cells = scene.geometry.cells() as f64;
    let mut batch = ((2e7 / cells) as u64).clamp(1, 200);
    let mut steps = 0u64;
    let t = Instant::now();
    while t.elapsed().as_secs_f64() < seconds || steps < 2 {
        solver.advance(batch)?;
        solver.check(10.0)?; // forces completion on the GPU
        steps += batch;
        batch = (batch * 2).min(1000);
    }
    let mlups = cells * steps as f64 / t.elapsed().as_secs_f64() / 1e6;
    Ok((mlups, solver.adapter()))
}

/// Runs the whole matrix and returns a Markdown table.
pub fn run_bench(sizes: &[usize], backends: &[String], seconds: f64) -> anyhow::Result<String> {
    let mut out = String::new();
    let cpu_bw = cpu_copy_bandwidth(256 << 20, seconds.min(1.0));
    let gpu = if backends.iter().any(|b| b == "gpu") {
        gpu_copy_bandwidth(seconds.min(1.0))
    } else {
        None
    };
    let _ = writeln!(
        out,
        "CPU: {} rayon threads, copy bandwidth {:.1} GB/s (read + write)",
        rayon::current_num_threads(),
        cpu_bw / 1e9
    );
    if let Some((bw, name)) = &gpu {
        let _ = writeln!(
            out,
            "GPU: {name}, copy bandwidth {:.1} GB/s (read + write)",
            bw / 1e9
        );
    }
    let _ = writeln!(out);
    let _ = writeln!(out, "| backend | grid | precision | collision | fluid | MLUPS | B/cell/step | GB/s | % of copy |");
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|");
    for b in backends {
        let (choice, bw) = match b.as_str() {
            "cpu" => (BackendChoice::Cpu, cpu_bw),
            "gpu" => match &gpu {
                Some((bw, _)) => (BackendChoice::Gpu, *bw),
                None => {
                    crate::errln!("bench: no GPU adapter, skipping gpu");
                    continue;
                }
            },
            other => anyhow::bail!("unknown backend `{other}` (use cpu or gpu)"),
        };
        for &n in sizes {
            for precision in [Precision::F32, Precision::F64] {
                for collision in [CollisionKind::Mrt, CollisionKind::Bgk] {
                    for bingham in [false, true] {
                        let case = bench_case(n, precision, collision, bingham);
                        let (mlups, _) = match measure(&case, choice, seconds) {
                            Ok(r) => r,
                            Err(e) => {
                                crate::errln!("bench: {b} {n}² {precision:?}: {e:#}");
                                continue;
                            }
                        };
                        let bytes = 2.0
                            * 9.0
                            * if precision == Precision::F32 {
                                4.0
                            } else {
                                8.0
                            };
                        let gbs = mlups * 1e6 * bytes / 1e9;
                        let line = format!(
                            "| {b} | {n}² | {} | {} | {} | {mlups:.1} | {bytes:.0} | {gbs:.1} | {:.0}% |",
                            format!("{precision:?}").to_lowercase(),
                            format!("{collision:?}").to_lowercase(),
                            if bingham { "bingham" } else { "newtonian" },
                            100.0 * gbs * 1e9 / bw
                        );
                        crate::errln!("{line}");
                        let _ = writeln!(out, "{line}");
                    }
                }
            }
        }
    }
    Ok(out)
}

/// A periodic 512²-style box with `count` moving discs of radius `radius` on a jittered grid
/// (no overlaps), Newtonian MRT f32, gravity on the discs.
pub fn coupled_case(n: usize, count: usize, radius: f64) -> Case {
    let mut c = Case::default();
    c.domain.nx = n;
    c.domain.ny = n;
    c.fluid.viscosity = Some(0.1);
    c.dem.gravity = [0.0, -1e-5];
    c.dem.stiffness_normal = 10.0;
    c.dem.stiffness_tangential = 5.0;
    let per_row = (count as f64).sqrt().ceil() as usize;
    let pitch = n as f64 / per_row.max(1) as f64;
    assert!(
        pitch > 2.0 * radius + 0.5,
        "{count} discs of radius {radius} do not fit in {n}²"
    );
    c.particles = (0..count)
        .map(|k| {
            let (i, j) = (k % per_row, k / per_row);
            crate::case::ParticleCase {
                x: (i as f64 + 0.5) * pitch,
                y: (j as f64 + 0.5) * pitch,
                radius,
                density: 2.0,
                vx: 0.0,
                vy: 0.0,
                omega: 0.0,
                fixed: false,
            }
        })
        .collect();
    c
}

/// Coupled step cost against the fluid-only step, with the time split and the host–device
/// traffic per step, as a Markdown table. Each row is the best of three runs of `steps` steps
/// (the machine may be shared).
pub fn run_coupled_bench(
    n: usize,
    counts: &[usize],
    radius: f64,
    steps: u64,
    backend: BackendChoice,
) -> anyhow::Result<String> {
    let mut out = String::new();
    let _ = writeln!(out, "| backend | particles | MLUPS | ms/step | fluid (gpu: + rasterise + forces read-back) ms | covered cells (cpu: rasterise; gpu: upload) ms | DEM ms | × fluid-only | upload B/step | read-back B/step | submits/step | syncs/step |");
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut base = None;
    for &count in std::iter::once(&0).chain(counts) {
        let case = coupled_case(n, count, radius);
        let scene = Scene::build(&case, std::path::Path::new("<bench>"))?;
        let mut solver = create_solver(&scene, backend, Precision::F32)?;
        solver.advance(5)?;
        solver.check(10.0)?;
        let mut best: Option<(f64, [f64; 3], crate::coupling::Transfer)> = None;
        for _ in 0..3 {
            let (split0, t0) = (solver.time_split(), solver.transfer().run);
            let t = Instant::now();
            solver.advance(steps)?;
            let traffic = solver.transfer().run - t0;
            solver.check(10.0)?; // completes queued GPU work
            let ms = t.elapsed().as_secs_f64() * 1e3 / steps as f64;
            let split = solver.time_split();
            let per = |a: std::time::Duration, b: std::time::Duration| {
                (a - b).as_secs_f64() * 1e3 / steps as f64
            };
            let parts = if count == 0 {
                [ms, 0.0, 0.0]
            } else {
                [
                    per(split.fluid, split0.fluid),
                    per(split.coverage, split0.coverage),
                    per(split.dem, split0.dem),
                ]
            };
            if best.as_ref().is_none_or(|b| ms < b.0) {
                best = Some((ms, parts, traffic));
            }
        }
        let (ms, [fl, cov, dem], tr) = best.expect("three runs");
        let base_ms = *base.get_or_insert(ms);
        let per_step = |v: u64| v as f64 / steps as f64;
        let line = format!(
            "| {} | {count} | {:.1} | {ms:.2} | {fl:.2} | {cov:.2} | {dem:.2} | {:.2} | {:.0} | {:.0} | {:.2} | {:.2} |",
            solver.backend(),
            scene.geometry.cells() as f64 / ms / 1e3,
            ms / base_ms,
            per_step(tr.upload_bytes),
            per_step(tr.readback_bytes),
            per_step(tr.submits),
            per_step(tr.syncs),
        );
        crate::errln!("{line}");
        let _ = writeln!(out, "{line}");
    }
    Ok(out)
}

/// Newtonian, Bingham with the SIMD-lane yield solve and Bingham with the scalar solve (CPU,
/// MRT f32), stepped in interleaved rounds of about 0.2 s each for `seconds` per size; each
/// figure is the best round. Interleaving and best-of keep the ratios meaningful when other
/// work loads the machine. Returns a Markdown table.
pub fn run_rheology_bench(sizes: &[usize], seconds: f64) -> anyhow::Result<String> {
    use crate::fluid::rheology::bingham::{LANES_ENV, SCALAR_ENV};
    let mut out = String::new();
    let _ = writeln!(out, "| grid | newtonian MLUPS | bingham (lanes) MLUPS | bingham (scalar) MLUPS | lanes / newtonian | scalar / newtonian | lanes / scalar |");
    let _ = writeln!(out, "|---|---|---|---|---|---|---|");
    for &n in sizes {
        let build = |bingham: bool, scalar: bool| -> anyhow::Result<_> {
            let case = bench_case(n, Precision::F32, CollisionKind::Mrt, bingham);
            let scene = Scene::build(&case, std::path::Path::new("<bench>"))?;
            std::env::set_var(if scalar { SCALAR_ENV } else { LANES_ENV }, "1");
            let solver = create_solver(&scene, BackendChoice::Cpu, Precision::F32);
            std::env::remove_var(SCALAR_ENV);
            std::env::remove_var(LANES_ENV);
            let mut solver = solver?;
            solver.advance(3)?;
            Ok(solver)
        };
        let mut solvers = [
            build(false, false)?,
            build(true, false)?,
            build(true, true)?,
        ];
        let cells = (n * n) as f64;
        let batch = ((4e6 / cells) as u64).max(1);
        let mut best = [0.0f64; 3];
        let t = Instant::now();
        while t.elapsed().as_secs_f64() < seconds || best.contains(&0.0) {
            for (k, s) in solvers.iter_mut().enumerate() {
                let r = Instant::now();
                s.advance(batch)?;
                let mlups = cells * batch as f64 / r.elapsed().as_secs_f64() / 1e6;
                best[k] = best[k].max(mlups);
            }
        }
        let line = format!(
            "| {n}² | {:.1} | {:.1} | {:.1} | {:.0}% | {:.0}% | {:.2}× |",
            best[0],
            best[1],
            best[2],
            100.0 * best[1] / best[0],
            100.0 * best[2] / best[0],
            best[1] / best[2]
        );
        eprintln!("{line}");
        let _ = writeln!(out, "{line}");
    }
    Ok(out)
}

/// One row of [`run_sweep_bench`]: K runs of a case and how long they took.
struct SweepRow {
    label: String,
    runs: usize,
    wall: f64,
    cells_steps: f64,
    transfer: crate::simulation::TransferSummary,
}

/// The case of the sweep benchmark: `case_file` shortened to `steps` (flux warm-up then 3
/// windows), on `backend`, with scene seed `seed`; nothing but particles.csv written on the
/// way (frames and fields only at the end, as a sweep's case).
fn sweep_bench_case(
    case_file: &std::path::Path,
    steps: u64,
    backend: BackendChoice,
    seed: u64,
) -> anyhow::Result<Case> {
    let window = (steps / 5).max(1);
    let backend = match backend {
        BackendChoice::Cpu => "cpu",
        BackendChoice::Gpu => "gpu",
        BackendChoice::Auto => "auto",
    };
    let set = [
        format!("flux.warmup={}", steps.saturating_sub(3 * window)),
        format!("flux.window={window}"),
        "flux.windows=3".into(),
        "flux.jam_windows=3".into(),
        format!("run.backend=\"{backend}\""),
        format!("scene.seed={seed}"),
    ];
    Ok(crate::scene::load_case(case_file, &set)?)
}

/// Runs `k` copies of the case (seeds 1..=k) into `dir`, as `--batch k` (`jobs` = None) or
/// one at a time on `jobs` worker threads with a rayon pool of cores / jobs threads each (the
/// sweep's `--jobs`). Set-up (scene, solver) is timed with the runs.
fn sweep_bench_row(
    case_file: &std::path::Path,
    steps: u64,
    backend: BackendChoice,
    k: usize,
    jobs: Option<usize>,
    dir: &std::path::Path,
) -> anyhow::Result<SweepRow> {
    use crate::simulation;
    let cases: Vec<Case> = (0..k)
        .map(|i| sweep_bench_case(case_file, steps, backend, 1 + i as u64))
        .collect::<anyhow::Result<_>>()?;
    let t = Instant::now();
    let summaries = match jobs {
        None => run_as_batch(&cases, case_file, backend, dir)?,
        Some(jobs) => run_on_jobs(&cases, case_file, backend, jobs, dir)?,
    };
    let wall = t.elapsed().as_secs_f64();
    if let Some(s) = summaries
        .iter()
        .find(|s| s.status != simulation::Status::Completed)
    {
        anyhow::bail!("a benchmark run did not complete: {}", s.message);
    }
    let cells_steps = summaries
        .iter()
        .map(|s| s.cells as f64 * s.steps_done as f64)
        .sum();
    Ok(SweepRow {
        label: jobs.map_or(format!("batch {k}"), |j| format!("{k} runs, --jobs {j}")),
        runs: k,
        wall,
        cells_steps,
        transfer: summaries[0].transfer,
    })
}

/// Run `i` of a benchmark row writes into `dir/run<i>`.
fn bench_run_options(dir: &std::path::Path, i: usize) -> crate::simulation::RunOptions {
    crate::simulation::RunOptions {
        out_dir: dir.join(format!("run{i}")),
        ..Default::default()
    }
}

/// `cases` stepped as one batch (`--batch k`): as `run_flux_batch`, built in parallel on the
/// CPU, one after another on a GPU, where the fluid-only runs share an ensemble.
fn run_as_batch(
    cases: &[Case],
    case_file: &std::path::Path,
    backend: BackendChoice,
    dir: &std::path::Path,
) -> anyhow::Result<Vec<crate::simulation::Summary>> {
    use crate::simulation;
    let build = |c: &Case| -> anyhow::Result<(Scene, Box<dyn crate::backend::Solver>)> {
        let scene = Scene::build(c, case_file)?;
        let solver = create_solver(&scene, backend, c.run.precision)?;
        Ok((scene, solver))
    };
    let (scenes, mut solvers): (Vec<Scene>, Vec<_>) = if backend == BackendChoice::Cpu {
        let built: Vec<_> = cases.par_iter().map(build).collect::<anyhow::Result<_>>()?;
        built.into_iter().unzip()
    } else {
        let scenes: Vec<Scene> = cases
            .iter()
            .map(|c| Scene::build(c, case_file))
            .collect::<Result<_, _>>()?;
        let refs: Vec<&Scene> = scenes.iter().collect();
        let precision = cases[0].run.precision;
        let solvers = crate::backend::create_batch_solvers(&refs, backend, precision)
            .into_iter()
            .collect::<anyhow::Result<Vec<_>>>()?;
        (scenes, solvers)
    };
    let batch = cases
        .iter()
        .zip(&scenes)
        .zip(solvers.iter_mut())
        .enumerate()
        .map(|(i, ((case, scene), solver))| simulation::BatchCase {
            case,
            scene,
            solver: solver.as_mut(),
            opts: bench_run_options(dir, i),
        })
        .collect();
    simulation::run_batch(batch).into_iter().collect()
}

/// `cases` one at a time on `jobs` worker threads, each with a rayon pool of cores / jobs
/// threads (the sweep's `--jobs`).
fn run_on_jobs(
    cases: &[Case],
    case_file: &std::path::Path,
    backend: BackendChoice,
    jobs: usize,
    dir: &std::path::Path,
) -> anyhow::Result<Vec<crate::simulation::Summary>> {
    use crate::simulation;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build()?;
    let threads = (cores / jobs).max(1);
    let one = |i: usize| -> anyhow::Result<simulation::Summary> {
        let inner = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?;
        inner.install(|| {
            let scene = Scene::build(&cases[i], case_file)?;
            let mut solver = create_solver(&scene, backend, cases[i].run.precision)?;
            simulation::run(
                &cases[i],
                &scene,
                solver.as_mut(),
                &bench_run_options(dir, i),
            )
        })
    };
    pool.install(|| {
        (0..cases.len())
            .into_par_iter()
            .with_max_len(1)
            .map(one)
            .collect::<anyhow::Result<_>>()
    })
}

/// `rockflow bench --sweep`: runs/hour and total MLUPS of the case in `case_file` (the
/// shipped single channel), shortened to `steps`, at each batch size, per backend, with the
/// transfer counters of one of its runs; on the CPU also `jobs_runs` runs with `--jobs 2`
/// beside the batch of the same size. Every row runs in this one process, one after another
/// (the ratios hold on a shared machine only as far as its load stays put). Markdown table.
pub fn run_sweep_bench(
    case_file: &std::path::Path,
    backends: &[BackendChoice],
    batches: &[usize],
    steps: u64,
    jobs_runs: usize,
) -> anyhow::Result<String> {
    let tmp = tempfile::tempdir()?;
    let mut out = String::new();
    let _ = writeln!(out, "| backend | runs | wall s | runs/hour | total MLUPS | upload B/step | read-back B/step | submits/step | syncs/step |");
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|");
    let mut n = 0;
    for &backend in backends {
        let mut rows: Vec<(BackendChoice, Option<usize>, usize)> =
            batches.iter().map(|&k| (backend, None, k)).collect();
        if backend == BackendChoice::Cpu && jobs_runs > 0 {
            rows.push((backend, None, jobs_runs));
            rows.push((backend, Some(2), jobs_runs));
        }
        for (b, jobs, k) in rows {
            n += 1;
            let dir = tmp.path().join(format!("row{n}"));
            let r = sweep_bench_row(case_file, steps, b, k, jobs, &dir)?;
            let name = match b {
                BackendChoice::Cpu => "cpu",
                _ => "gpu",
            };
            let t = &r.transfer;
            let line = format!(
                "| {name} | {} | {:.1} | {:.0} | {:.1} | {:.0} | {:.0} | {:.2} | {:.2} |",
                r.label,
                r.wall,
                r.runs as f64 / r.wall * 3600.0,
                r.cells_steps / r.wall / 1e6,
                t.upload_bytes_per_step,
                t.readback_bytes_per_step,
                t.submits_per_step,
                t.syncs_per_step
            );
            crate::errln!("{line}");
            let _ = writeln!(out, "{line}");
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
    Ok(out)
}
