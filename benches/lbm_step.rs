//! Criterion-style micro-benchmark (divan) of one CPU lattice step at 256², for tracking
//! regressions of the kernels; the full MLUPS table comes from `rockflow bench`.

use rockflow::backend::create_solver;
use rockflow::bench::bench_case;
use rockflow::case::{BackendChoice, Precision};
use rockflow::fluid::CollisionKind;
use rockflow::scene::Scene;

fn main() {
    divan::main();
}

#[divan::bench(args = [(CollisionKind::Mrt, false), (CollisionKind::Mrt, true), (CollisionKind::Bgk, false)])]
fn cpu_step_256(bencher: divan::Bencher, (collision, bingham): (CollisionKind, bool)) {
    let case = bench_case(256, Precision::F32, collision, bingham);
    let scene = Scene::build(&case, std::path::Path::new("<bench>")).unwrap();
    let mut solver = create_solver(&scene, BackendChoice::Cpu, Precision::F32).unwrap();
    bencher.bench_local(|| solver.advance(1).unwrap());
}
