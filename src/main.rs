//! The `rockflow` command line: run / check / info / bench / plot / animate / sweep.

use anyhow::Context;
use clap::{Parser, Subcommand};
use rockflow::case::{BackendChoice, Case, CaseError};
use rockflow::gpu::GpuError;
use rockflow::scene::Scene;
use rockflow::simulation::{self, RunOptions, Status};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "rockflow",
    version,
    about = "LBM simulation of self-compacting concrete flowing through rock-filled concrete"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a case and write summary.json, fields/*.vti and frames/*.png.
    Run(RunArgs),
    /// Parse and validate a case, print the derived lattice parameters; run nothing.
    Check {
        case: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// List the GPU adapters wgpu sees, with features and limits.
    Info,
    /// Turn particles.csv into PNG charts of x(t), y(t), vx(t), vy(t).
    Plot {
        csv: PathBuf,
        /// Output directory (default: plots/ in the csv's folder).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Turn OUT_DIR/frames/<quantity>_<step>.png into animated GIFs, one per quantity
    /// (OUT_DIR/velocity.gif, OUT_DIR/yielded.gif).
    Animate {
        out_dir: PathBuf,
        /// Frames per second, 1 to 50.
        #[arg(long, value_name = "N", default_value_t = 10)]
        fps: u32,
        /// Only this quantity (velocity, yielded).
        #[arg(long)]
        quantity: Option<String>,
        /// Write the GIF here (one quantity only).
        #[arg(long, value_name = "FILE")]
        output: Option<PathBuf>,
    },
    /// Measure MLUPS of both backends and the memory bandwidth of this machine.
    Bench(BenchArgs),
    /// Run a parameter sweep (docs/sweep-format.md), or merge the results of its shards.
    Sweep(SweepArgs),
}

// The arguments of `rockflow run` (its help text is the variant's doc comment).
#[derive(clap::Args)]
struct RunArgs {
    case: PathBuf,
    /// Overrides run.backend.
    #[arg(long, value_enum)]
    backend: Option<BackendChoice>,
    /// Output directory.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Overrides run.steps (not for a [flux] case, whose length is set by its windows).
    #[arg(long, value_name = "N", allow_hyphen_values = true, value_parser = parse_steps)]
    steps: Option<u64>,
    /// Override any case field: --set fluid.yield_stress=2e-6 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
    /// Continue from OUT/checkpoint.bin (written with [run] checkpoint_every = N, or on
    /// SIGINT/SIGTERM). The case, with the same --set overrides, must be the one that wrote it.
    #[arg(long)]
    resume: bool,
    /// Testing: stop at step N as if SIGINT arrived then (checkpoint, exit 130).
    #[arg(long, value_name = "N", hide = true)]
    interrupt_at: Option<u64>,
}

// The arguments of `rockflow bench` (its help text is the variant's doc comment).
#[derive(clap::Args)]
struct BenchArgs {
    /// Grid sizes (square), e.g. --sizes 256,1024,2048.
    #[arg(long, value_delimiter = ',', default_value = "256,1024,2048")]
    sizes: Vec<usize>,
    /// Which backends: cpu, gpu or both.
    #[arg(long, value_delimiter = ',', default_value = "cpu,gpu")]
    backends: Vec<String>,
    /// Minimum seconds of stepping per measurement.
    #[arg(long, default_value_t = 1.0)]
    seconds: f64,
    /// Also write the table as Markdown to this file.
    #[arg(long)]
    markdown: Option<PathBuf>,
    /// Instead: the coupled fluid–particle step at 512² with 100, 1 000 and 10 000 discs.
    #[arg(long)]
    coupled: bool,
    /// Instead: CPU MRT f32 Newtonian, Bingham (SIMD-lane yield solve) and Bingham (scalar
    /// solve) at each size, stepped in interleaved rounds in one process, best round each:
    /// the ratios hold on a loaded machine.
    #[arg(long)]
    rheology: bool,
    /// Instead: runs/hour and total MLUPS of the shipped single-channel case (--case),
    /// shortened to --steps, at each batch size of --batches (as `rockflow sweep --batch
    /// K`), per backend, with the transfer counters; on the CPU also --jobs-runs runs with
    /// `--jobs 2` beside a batch of the same size.
    #[arg(long)]
    sweep: bool,
    /// The case of --sweep.
    #[arg(long, value_name = "FILE", default_value = "cases/single_channel.toml")]
    case: PathBuf,
    /// Batch sizes of --sweep.
    #[arg(long, value_delimiter = ',', default_value = "1,4,16,64", value_parser = clap::value_parser!(u32).range(1..=4096))]
    batches: Vec<u32>,
    /// Steps of each --sweep run (flux warm-up and 3 windows).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(5..=100_000_000))]
    steps: u64,
    /// Runs of the --sweep `--jobs 2` comparison on the CPU (0: none).
    #[arg(long, default_value_t = 4)]
    jobs_runs: usize,
}

// The arguments of `rockflow sweep` (its help text is the variant's doc comment).
#[derive(clap::Args)]
struct SweepArgs {
    /// The sweep file.
    #[arg(required_unless_present = "merge", conflicts_with = "merge")]
    spec: Option<PathBuf>,
    /// Output directory (cases/, references/, results.csv, plots/).
    #[arg(long, required_unless_present = "merge", conflicts_with = "merge")]
    out: Option<PathBuf>,
    /// Runs at once; each gets max(1, cores / N) CPU threads.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    jobs: u32,
    /// Step K runs of one grid size and solver variant together as one batch (overrides
    /// the sweep file's `batch`); 1 runs them one at a time.
    #[arg(long, value_name = "K", conflicts_with = "merge", value_parser = clap::value_parser!(u32).range(1..=rockflow::sweep::spec::MAX_BATCH as i64))]
    batch: Option<u32>,
    /// Run only the cases with index % N == I − 1 (1-based I), e.g. --shard 2/4.
    #[arg(long, value_name = "I/N", conflicts_with = "merge")]
    shard: Option<rockflow::sweep::Shard>,
    /// Overrides run.backend of every run.
    #[arg(long, value_enum, conflicts_with = "merge")]
    backend: Option<BackendChoice>,
    /// Instead: merge DIR/results-shard-*.csv and DIR/cases/*/result.json into
    /// DIR/results.csv and make the plots.
    #[arg(long, value_name = "DIR")]
    merge: Option<PathBuf>,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
}

/// `--steps N`: a whole number in [0, 2^53], named with its range when it is not one.
fn parse_steps(s: &str) -> Result<u64, String> {
    let max = rockflow::case::MAX_STEPS;
    match s.trim().parse::<u64>() {
        Ok(n) if n <= max => Ok(n),
        _ => Err(format!(
            "`{}` is not a step count: allowed a whole number in [0, {max}]",
            rockflow::case::messages::clip(s)
        )),
    }
}

/// Exit codes: 0 completed, 1 failure, 2 bad input, 3 unstable run, 130 / 143 interrupted by
/// SIGINT / SIGTERM (128 + the signal).
fn main() -> ExitCode {
    let cli = Cli::parse();
    if matches!(cli.command, Command::Run { .. } | Command::Sweep { .. }) {
        if let Err(e) = rockflow::run::signals::install() {
            rockflow::errln!("warning: cannot handle SIGINT/SIGTERM ({e}): a signal kills the run without a checkpoint");
        }
    }
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            if let Some(i) = e.downcast_ref::<rockflow::sweep::SweepInterrupted>() {
                rockflow::errln!("{e:#}");
                return interrupted_code(Some(i.signal));
            }
            let bad_input = e.downcast_ref::<CaseError>().is_some()
                || e.downcast_ref::<rockflow::run::checkpoint::CheckpointError>()
                    .is_some()
                || e.downcast_ref::<rockflow::sweep::SweepError>().is_some()
                || e.downcast_ref::<rockflow::output::out_dir::OutDirError>()
                    .is_some()
                || e.downcast_ref::<rockflow::plot::BadPlotInput>().is_some()
                || e.downcast_ref::<rockflow::sweep::lock::SweepLocked>()
                    .is_some()
                || e.downcast_ref::<rockflow::output::animate::AnimateError>()
                    .is_some_and(|a| a.is_bad_input())
                || matches!(
                    e.downcast_ref::<GpuError>(),
                    Some(
                        GpuError::GridTooLarge { .. }
                            | GpuError::NoF64 { .. }
                            | GpuError::TooManyParticles { .. }
                            | GpuError::OutOfDeviceMemory { .. }
                    )
                );
            rockflow::errln!("error: {e:#}");
            ExitCode::from(if bad_input { 2 } else { 1 })
        }
    }
}

/// 128 + the signal that stopped the run (SIGINT when it was `--interrupt-at`).
fn interrupted_code(signal: Option<i32>) -> ExitCode {
    let s = signal.unwrap_or(rockflow::run::signals::INTERRUPT);
    ExitCode::from(rockflow::run::signals::exit_code(s) as u8)
}

/// `--steps` or `--set run.steps=…` on a `[flux]` case, whose length its windows set: refused,
/// naming the real length.
fn refuse_steps_on_flux(
    file: &std::path::Path,
    c: &Case,
    steps: Option<u64>,
    set: &[String],
) -> Result<(), CaseError> {
    use rockflow::passing::{refuse_steps_on_flux, steps_override};
    match (steps, steps_override(set)) {
        (Some(n), _) => refuse_steps_on_flux(file, c, "--steps", &n.to_string()),
        (None, Some(v)) => refuse_steps_on_flux(file, c, "--set run.steps", v),
        (None, None) => Ok(()),
    }
}

fn load(case: &std::path::Path, set: &[String]) -> anyhow::Result<(Case, Scene)> {
    let case_data = rockflow::scene::load_case(case, set)?;
    let scene = Scene::build(&case_data, case)?;
    Ok((case_data, scene))
}

/// `check`'s cost estimate: a short measured probe of the case's own solver (its backend,
/// precision and particles; at most ~0.3 s or 2 000 steps after a 5-step warm-up) gives the
/// MLUPS, and the case's steps × cells (× 3 for a [flux] case with rocks: the no-rock and
/// A GPU set-up error that a smaller grid would avoid, as the case error naming the grid.
fn grid_error(case: &std::path::Path, scene: &Scene, e: anyhow::Error) -> anyhow::Error {
    match e.downcast_ref::<GpuError>() {
        Some(g @ (GpuError::GridTooLarge { .. } | GpuError::OutOfDeviceMemory { .. })) => {
            CaseError::Invalid {
                file: case.to_path_buf(),
                field: "domain.nx × domain.ny".into(),
                value: format!("{} cells", scene.geometry.cells()),
                reason: g.to_string(),
            }
            .into()
        }
        _ => e,
    }
}

/// `check` on a case that runs on a GPU (`--backend gpu`, or auto with a hardware GPU): the
/// device-memory estimate against the adapter's device-local memory and limits; a case that
/// does not fit is refused (exit 2), as its run would be.
fn print_device_memory(c: &Case, file: &std::path::Path, scene: &Scene) -> anyhow::Result<()> {
    let want_gpu = match c.run.backend {
        BackendChoice::Cpu => false,
        BackendChoice::Gpu => true,
        BackendChoice::Auto => rockflow::gpu::context::hardware_gpu_available(),
    };
    if !want_gpu {
        return Ok(());
    }
    let ctx = match rockflow::gpu::context::GpuContext::new(
        c.run.backend == BackendChoice::Gpu,
        c.run.precision,
    ) {
        Ok(ctx) => ctx,
        Err(e) => {
            rockflow::outln!("  device memory: not estimated ({e})");
            return Ok(());
        }
    };
    let value_bytes = match c.run.precision {
        rockflow::case::Precision::F32 => 4,
        rockflow::case::Precision::F64 => 8,
    };
    let needed = rockflow::gpu::device::fits_device(&ctx, scene, value_bytes)
        .map_err(|e| grid_error(file, scene, e.into()))?;
    let gib = |b: u64| rockflow::case::memory::gib(b as u128);
    rockflow::outln!(
        "  device memory estimate: {} on {}; device-local {}",
        gib(needed),
        ctx.describe(),
        ctx.device_local_bytes
            .map_or("not reported".to_string(), gib)
    );
    Ok(())
}

/// `check`'s estimate of a case's wall time: a quick measured MLUPS probe of its solver times
/// its steps × cells, for every run a passing study makes (the case and, when it has rocks,
/// its no-rock, hydraulic and open-channel references, each taken as fast as the case).
fn print_wall_time_estimate(c: &Case, file: &std::path::Path, scene: &Scene) -> anyhow::Result<()> {
    let mut solver = rockflow::backend::create_solver(scene, c.run.backend, c.run.precision)
        .with_context(|| format!("{}: the speed probe's solver", file.display()))?;
    solver.advance(5)?;
    solver.total_mass()?;
    let (t0, mut steps) = (std::time::Instant::now(), 0u64);
    while steps < 2000 && t0.elapsed().as_secs_f64() < 0.3 {
        solver.advance(10)?;
        steps += 10;
    }
    // The GPU queues steps: a read-back waits for them.
    solver.total_mass()?;
    let seconds = t0.elapsed().as_secs_f64();
    let cells = scene.geometry.cells() as f64;
    let mlups = cells * steps as f64 / seconds / 1e6;
    let runs = if c.flux.windows > 0 && rockflow::passing::has_rocks(c) {
        4
    } else {
        1
    };
    let total = c.total_steps() as f64 * runs as f64;
    let wall = total * cells / (mlups * 1e6);
    rockflow::errln!(
        "estimated wall time: {runs} run{} × {} steps × {} cells at {mlups:.2} MLUPS (measured over {steps} steps on {}) ≈ {}",
        if runs > 1 { "s (the case, and the no-rock, hydraulic and open-channel references)" } else { "" },
        c.total_steps(),
        scene.geometry.cells(),
        solver.backend(),
        human_duration(wall)
    );
    Ok(())
}

/// Seconds as `42 s`, `12.5 min`, `3.2 h` or `4.1 days`.
fn human_duration(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.1} min", s / 60.0)
    } else if s < 172_800.0 {
        format!("{:.1} h", s / 3600.0)
    } else {
        format!("{:.1} days", s / 86_400.0)
    }
}

fn print_derived(scene: &Scene) {
    rockflow::errln!("{}", scene.derived.report());
    for w in &scene.derived.warnings {
        rockflow::errln!("warning: {w}");
    }
}

/// The end-of-run line, with the fluxes and passing factor when there are any.
fn report(summary: &simulation::Summary) {
    rockflow::errln!(
        "{}: {} steps in {:.2} s, {:.1} MLUPS, max |u| = {:.4e}, mass drift {:.2e}",
        match summary.status {
            Status::Completed => "completed",
            Status::Unstable => "UNSTABLE",
            Status::Error => "error",
            Status::Interrupted => "interrupted",
        },
        summary.steps_done,
        summary.wall_seconds,
        summary.mlups,
        summary.max_velocity,
        summary.mass_relative_drift
    );
    if let Some(f) = &summary.flux {
        rockflow::errln!(
            "fluxes through S (lattice units, {} windows): Q_f = {:.4e}, Q_s = {:.4e}, φ_s = {:.3}",
            f.q_f_windows.len(),
            f.q_f,
            f.q_s,
            f.phi_s_reached
        );
        if f.jammed == Some(true) {
            rockflow::errln!("JAMMED: no particle crossed S over the last windows");
        }
    }
    if let Some(p) = &summary.passing {
        rockflow::errln!(
            "passing factor PF = {:.3} (PF_s = {:.3}, PF_f = {:.3}, window std {:.3}), φ_s^p = {:.3}",
            p.pf, p.pf_s, p.pf_f, p.pf_window_std, p.phi_s_passed
        );
        if let (Some(h), Some(r)) = (p.pf_hyd, p.pf_rel) {
            rockflow::errln!(
                "hydraulic references (fluid only, the rocks against the open channel): PF_hyd = {h:.3}; PF_rel = PF/PF_hyd = {r:.3}"
            );
        }
    }
}

fn dispatch(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Check { case, set } => check(&case, &set),
        Command::Run(args) => run(args),
        Command::Plot { csv, out } => plot(&csv, out),
        Command::Animate {
            out_dir,
            fps,
            quantity,
            output,
        } => {
            let options = rockflow::output::animate::AnimateOptions {
                fps,
                quantity,
                output,
            };
            for p in rockflow::output::animate::animate(&out_dir, &options)? {
                rockflow::outln!("{}", p.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Sweep(args) => sweep(args),
        Command::Info => info(),
        Command::Bench(args) => bench(args),
    }
}

/// `rockflow check`: the case, its scene, memory and derived parameters, and the estimated
/// wall time.
fn check(case: &std::path::Path, set: &[String]) -> anyhow::Result<ExitCode> {
    let (c, scene) = load(case, set)?;
    refuse_steps_on_flux(case, &c, None, set)?;
    rockflow::outln!(
        "{}: ok, {}×{} cells ({} fluid), {} steps, {:?} units",
        case.display(),
        c.domain.nx,
        c.domain.ny,
        scene.geometry.fluid_cells(),
        c.total_steps(),
        c.domain.units
    );
    if let Some(r) = &c.scene_report {
        rockflow::outln!("{}", r.describe());
    }
    rockflow::outln!(
        "{}",
        rockflow::case::memory::describe(
            scene.geometry.cells() as u128,
            c.particles.len() as u128,
            c.run.precision
        )
    );
    print_device_memory(&c, case, &scene)?;
    print_derived(&scene);
    print_wall_time_estimate(&c, case, &scene)?;
    Ok(ExitCode::SUCCESS)
}

/// `rockflow run`: a `[flux]` case as a passing study, any other as one run; exit 3 when it
/// went unstable, 128 + the signal when interrupted.
fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let RunArgs {
        case,
        backend,
        out,
        steps,
        mut set,
        quiet,
        resume,
        interrupt_at,
    } = args;
    let user_set = set.clone();
    if let Some(s) = steps {
        set.push(format!("run.steps={s}"));
    }
    let (mut c, scene) = load(&case, &set)?;
    refuse_steps_on_flux(&case, &c, steps, &user_set)?;
    rockflow::output::out_dir::check(&out)?;
    rockflow::sweep::lock::refuse_live_sweep(&out)?;
    if let Some(b) = backend {
        c.run.backend = b;
    }
    print_derived(&scene);
    let opts = RunOptions {
        out_dir: out,
        progress: !quiet,
        resume,
        interrupt_at,
    };
    let summary = if c.flux.windows > 0 {
        rockflow::passing::run_study(&c, &case, &opts)?
    } else {
        run_single(&c, &case, &scene, &opts)?
    };
    report(&summary);
    if summary.status == Status::Interrupted {
        rockflow::errln!("{}", summary.message);
        return Ok(interrupted_code(rockflow::run::signals::pending()));
    }
    if summary.status == Status::Unstable {
        rockflow::errln!("error: {}", summary.message);
        return Ok(ExitCode::from(3));
    }
    Ok(ExitCode::SUCCESS)
}

/// One run of a case without `[flux]` windows, on its own solver.
fn run_single(
    c: &Case,
    case: &std::path::Path,
    scene: &Scene,
    opts: &RunOptions,
) -> anyhow::Result<simulation::Summary> {
    let mut solver = rockflow::backend::create_solver(scene, c.run.backend, c.run.precision)
        .map_err(|e| grid_error(case, scene, e))?;
    rockflow::errln!(
        "running {} on {} [{}], {}×{} cells, {} steps → {}",
        case.display(),
        solver.backend(),
        solver.adapter(),
        c.domain.nx,
        c.domain.ny,
        c.run.steps,
        opts.out_dir.display()
    );
    simulation::run(c, scene, solver.as_mut(), opts)
        .with_context(|| format!("running {}", case.display()))
}

/// `rockflow plot`: the particle charts, and a rockfill run's throat map beside them.
fn plot(csv: &std::path::Path, out: Option<PathBuf>) -> anyhow::Result<ExitCode> {
    let run_dir = csv.parent().unwrap_or(std::path::Path::new("."));
    let out = out.unwrap_or_else(|| run_dir.join("plots"));
    for p in rockflow::plot::plot_particles(csv, &out)? {
        rockflow::outln!("{}", p.display());
    }
    let channels = run_dir.join("channels.csv");
    if channels.is_file() {
        let grid = rockflow::plot_throats::grid_of_run(run_dir);
        let p = rockflow::plot_throats::plot_throats(&channels, &out, grid)?;
        rockflow::outln!("{}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// `rockflow info`: the GPU adapters wgpu sees, with the features and limits rockflow uses.
fn info() -> anyhow::Result<ExitCode> {
    let adapters = rockflow::gpu::context::adapters();
    if adapters.is_empty() {
        rockflow::outln!("no GPU adapters found; the cpu backend will be used");
    }
    for a in adapters {
        let info = a.get_info();
        let f = a.features();
        let l = a.limits();
        rockflow::outln!("{}", rockflow::gpu::context::describe(&info));
        rockflow::outln!(
            "  f64: {}, timestamps: {}",
            f.contains(wgpu::Features::SHADER_F64),
            f.contains(wgpu::Features::TIMESTAMP_QUERY)
        );
        rockflow::outln!(
            "  max storage buffer binding {} MiB, max buffer {} MiB, storage buffers per stage {}, workgroups per dim {}",
            l.max_storage_buffer_binding_size >> 20,
            l.max_buffer_size >> 20,
            l.max_storage_buffers_per_shader_stage,
            l.max_compute_workgroups_per_dimension
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `--backends cpu,gpu` as backend choices.
fn backend_choices(backends: &[String]) -> anyhow::Result<Vec<BackendChoice>> {
    backends
        .iter()
        .map(|b| match b.as_str() {
            "cpu" => Ok(BackendChoice::Cpu),
            "gpu" => Ok(BackendChoice::Gpu),
            other => Err(anyhow::anyhow!(
                "unknown backend `{other}` (use cpu or gpu)"
            )),
        })
        .collect()
}

/// `rockflow bench`: the table of the chosen measurement, also as Markdown with --markdown.
fn bench(args: BenchArgs) -> anyhow::Result<ExitCode> {
    let table = if args.sweep {
        let batches: Vec<usize> = args.batches.iter().map(|&b| b as usize).collect();
        rockflow::bench::run_sweep_bench(
            &args.case,
            &backend_choices(&args.backends)?,
            &batches,
            args.steps,
            args.jobs_runs,
        )?
    } else if args.rheology {
        rockflow::bench::run_rheology_bench(&args.sizes, args.seconds)?
    } else if args.coupled {
        let mut t = String::new();
        for choice in backend_choices(&args.backends)? {
            t += &rockflow::bench::run_coupled_bench(512, &[100, 1000, 10000], 2.0, 50, choice)?;
        }
        t
    } else {
        rockflow::bench::run_bench(&args.sizes, &args.backends, args.seconds)?
    };
    rockflow::outln!("{table}");
    if let Some(p) = args.markdown {
        rockflow::output::atomic::write_atomic(&p, table.as_bytes())?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The notes and written files of a sweep's plots.
fn print_plots(p: &rockflow::sweep::PlotReport) {
    for n in &p.notes {
        rockflow::errln!("note: {n}");
    }
    for f in &p.written {
        rockflow::outln!("{}", f.display());
    }
}

/// `rockflow sweep`: exit 1 when any run (or, with --merge, any listed case) failed, or a
/// merge lacks cases.
fn sweep(args: SweepArgs) -> anyhow::Result<ExitCode> {
    use rockflow::sweep;
    if let Some(dir) = args.merge {
        return merge_sweep(&dir);
    }
    let (Some(spec), Some(out)) = (args.spec, args.out) else {
        unreachable!("clap requires SWEEP.toml and --out without --merge");
    };
    let opts = sweep::SweepOptions {
        jobs: args.jobs as usize,
        shard: args.shard,
        progress: !args.quiet,
        plots: true,
        batch: args.batch.map(|b| b as usize),
    };
    let runner = sweep::SimulationRunner {
        backend: args.backend,
    };
    let report = sweep::run_sweep(&spec, &out, &opts, &runner)?;
    print_sweep_report(&report, args.shard);
    if args.shard.is_some() {
        rockflow::errln!(
            "plots: run `rockflow sweep --merge {}` once every shard is done",
            out.display()
        );
    }
    print_plots(&report.plots);
    Ok(ExitCode::from(if report.any_failed() { 1 } else { 0 }))
}

/// What a sweep ran and reused, and its failures.
fn print_sweep_report(
    report: &rockflow::sweep::SweepReport,
    shard: Option<rockflow::sweep::Shard>,
) {
    rockflow::errln!(
        "sweep{}: {} cases ({} run, {} already done{}), {} references ({} run, {} already done), {} hydraulic references ({} run, {} already done), {} open-channel references ({} run, {} already done) → {}",
        shard.map_or(String::new(), |s| format!(" shard {s}")),
        report.cases,
        report.cases_run,
        report.cases_reused,
        if report.cases_repassed > 0 {
            format!(
                ", {} of them with passing factors recomputed against the open channel",
                report.cases_repassed
            )
        } else {
            String::new()
        },
        report.references,
        report.references_run,
        report.references_reused,
        report.hydraulic,
        report.hydraulic_run,
        report.hydraulic_reused,
        report.open,
        report.open_run,
        report.open_reused,
        report.results_csv.display()
    );
    for (id, msg) in &report.failed_references {
        rockflow::errln!("  {id} failed: {msg}");
    }
    for r in &report.failed {
        rockflow::errln!("  {} {}: {}", r.status, r.name, r.message);
    }
}

/// `rockflow sweep --merge DIR`: exit 1 when a merged case failed or a case of the sweep has
/// no result.
fn merge_sweep(dir: &std::path::Path) -> anyhow::Result<ExitCode> {
    let m = rockflow::sweep::merge(dir)?;
    let failed: Vec<_> = m.failed().collect();
    rockflow::errln!(
        "merged {} cases from {} shard files and the case folders into {} ({} failed)",
        m.rows.len(),
        m.sources.len(),
        m.results_csv.display(),
        failed.len()
    );
    for r in &failed {
        rockflow::errln!("  {} {}: {}", r.status, r.name, r.message);
    }
    if !m.missing.is_empty() {
        rockflow::errln!(
            "error: no result for {} of the sweep's {} cases (shards not run or not finished): {}",
            m.missing.len(),
            if m.planned.is_empty() {
                format!("at least {}", m.rows.len() + m.missing.len())
            } else {
                m.planned.len().to_string()
            },
            m.missing_cases().join(", ")
        );
    }
    if m.planned.is_empty() {
        rockflow::errln!(
            "warning: {} has no sweep-plan.json (an older sweep's folder): cases missing after the last result cannot be told",
            dir.display()
        );
    }
    print_plots(&m.plots);
    let complete = failed.is_empty() && m.missing.is_empty();
    Ok(ExitCode::from(if complete { 0 } else { 1 }))
}
