//! The rayon CPU fluid batch of one case: `CpuSolver` with the discs' covered cells
//! rasterised on the host (src/fluid/imb.rs), forces summed from the covered cells,
//! snapshots in host memory. A CPU batch of K runs is K of these in one rayon pool
//! (`simulation::run_batch`).

use crate::coupling::probes::{self, FluxProbe};
use crate::coupling::{Changed, FluidBatch, State, StateRef, Transfer};
use crate::fluid::coverage::IncrementalCoverage;
use crate::fluid::cpu::CpuSolver;
use crate::fluid::imb::{total_forces, DiscState};
use crate::fluid::macroscopic::{self, BadCell};
use crate::fluid::FluidModel;
use crate::real::Real;
use crate::scene::Scene;

/// The CPU lattice and its snapshot.
pub struct CpuFluid<T: Real> {
    solver: CpuSolver<T>,
    model: FluidModel,
    snapshot: Vec<T>,
    probes: Vec<FluxProbe>,
    /// The covered cells, rebuilt for the moving discs only after a DEM step.
    coverage: IncrementalCoverage,
    /// The scene's discs; with immersed obstacles a pseudo disc at rest follows them.
    n_discs: usize,
    has_static: bool,
}

impl<T: Real> CpuFluid<T> {
    pub fn new(scene: &Scene) -> Self {
        let solver = CpuSolver::new(scene.geometry.clone(), &scene.derived.model, &scene.initial);
        let snapshot = solver.state().to_vec();
        let fixed: Vec<bool> = scene.particles.iter().map(|p| p.fixed).collect();
        let c = &scene.coupling;
        let g = &scene.geometry;
        Self {
            coverage: IncrementalCoverage::new(&fixed, c.solid_fraction, c.samples).with_static(
                &scene.obstacle_cells,
                g.nx,
                g.ny,
            ),
            n_discs: fixed.len(),
            has_static: !scene.obstacle_cells.is_empty(),
            solver,
            model: scene.derived.model.clone(),
            snapshot,
            probes: Vec::new(),
        }
    }
}

/// The one case of a CPU batch.
fn only(case: usize) {
    debug_assert_eq!(case, 0, "a CPU fluid batch holds one case");
}

impl<T: Real> FluidBatch for CpuFluid<T> {
    fn cases(&self) -> usize {
        1
    }
    fn step(
        &mut self,
        active: &[usize],
        steps: u64,
        forces: &[bool],
    ) -> anyhow::Result<Vec<Vec<[f64; 3]>>> {
        if active.is_empty() {
            return Ok(Vec::new());
        }
        only(active[0]);
        self.solver.step(steps as usize);
        Ok(vec![if forces[0] {
            total_forces(&self.solver.coverage, self.n_discs)
        } else {
            Vec::new()
        }])
    }
    fn cover(&mut self, case: usize, discs: &[DiscState], changed: Changed) -> anyhow::Result<()> {
        only(case);
        let s = &mut self.solver;
        s.discs.clear();
        s.discs.extend_from_slice(discs);
        if self.has_static {
            // The immersed obstacles' pseudo disc: solid velocity 0.
            s.discs.push(DiscState::default());
        }
        match changed {
            Changed::All => self.coverage.rebuild(discs, &s.geometry, &mut s.coverage),
            Changed::Moving => self.coverage.update(discs, &s.geometry, &mut s.coverage),
        }
        Ok(())
    }
    fn snapshot(&mut self, case: usize) -> anyhow::Result<()> {
        only(case);
        self.snapshot.copy_from_slice(self.solver.state());
        Ok(())
    }
    fn restore(&mut self, case: usize) -> anyhow::Result<()> {
        only(case);
        self.solver.set_state(&self.snapshot);
        Ok(())
    }
    fn download(&mut self, case: usize) -> anyhow::Result<StateRef<'_>> {
        only(case);
        Ok(StateRef::of(self.solver.state()))
    }
    fn upload(&mut self, case: usize, state: &State) -> anyhow::Result<()> {
        only(case);
        let f = state.expect::<T>(self.solver.state().len())?;
        self.solver.set_state(f);
        Ok(())
    }
    fn guard(&mut self, case: usize, mach_limit: f64) -> anyhow::Result<Option<BadCell>> {
        only(case);
        Ok(macroscopic::find_instability_streamed(
            self.solver.state(),
            &self.solver.geometry,
            &self.model,
            mach_limit,
        ))
    }
    fn set_probes(&mut self, case: usize, probes: &[FluxProbe]) -> anyhow::Result<()> {
        only(case);
        self.probes = probes.to_vec();
        Ok(())
    }
    fn probe_fluxes(&mut self, case: usize) -> anyhow::Result<Vec<f64>> {
        only(case);
        let s = &self.solver;
        Ok(self
            .probes
            .iter()
            .map(|p| probes::evaluate(p, s.state(), &s.geometry, &self.model, &s.coverage))
            .collect())
    }
    fn transfer(&self) -> Transfer {
        Transfer::default()
    }
    fn name(&self) -> &'static str {
        "cpu"
    }
    fn adapter(&self) -> String {
        format!("rayon, {} threads", rayon::current_num_threads())
    }
}
