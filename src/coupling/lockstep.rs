//! The one coupled loop (paper §2) over a [`FluidBatch`] of K cases (a single run is K = 1):
//! the booked steps of every case run in lock-step, each pass one fluid step of the cases
//! with steps left (a run of steps when none has moving discs), their per-disc forces to
//! their DEMs (one rayon task per case), and their moved discs' covered cells for the next
//! fluid step. A case with nothing booked is left out, so a case's numbers do not depend on
//! its batch-mates.

use super::fluid_batch::{Changed, FluidBatch, Transfer};
use super::probes::FluxProbe;
use super::{CaseDem, ParticleSystem, TimeSplit};
use crate::dem::DemState;
use crate::fluid::imb::DiscState;
use crate::fluid::{FluidModel, Geometry};
use crate::scene::Scene;
use std::time::{Duration, Instant};

/// One case's side of the coupling: its grid and model (the outputs), its DEM and the DEM's
/// snapshot, its flux probes and the steps it asked for and has run.
pub(super) struct CaseCoupling {
    pub geometry: Geometry,
    pub model: FluidModel,
    /// The case's discs (None without particles).
    pub dem: Option<CaseDem>,
    pub dem_snapshot: DemState,
    pub probes: Vec<FluxProbe>,
    /// The last probe evaluation and the step it was taken at.
    pub probe_cache: Option<(u64, Vec<f64>)>,
    /// Steps asked for (replays included), for the per-step transfer figures, and run.
    pub steps: u64,
    pub stepped: u64,
    /// The batch's traffic when this case's set-up was done.
    pub setup: Transfer,
    /// The scene has immersed obstacle cells (static covered cells, also without discs).
    pub static_cover: bool,
}

impl CaseCoupling {
    fn new(scene: &Scene) -> Self {
        let particles = ParticleSystem::from_scene(scene);
        let dem_snapshot = particles
            .as_ref()
            .map_or_else(Default::default, |p| p.dem.save());
        Self {
            geometry: scene.geometry.clone(),
            model: scene.derived.model.clone(),
            dem: particles.map(|particles| CaseDem {
                particles,
                split: TimeSplit::default(),
            }),
            dem_snapshot,
            probes: Vec::new(),
            probe_cache: None,
            steps: 0,
            stepped: 0,
            setup: Transfer::default(),
            static_cover: !scene.obstacle_cells.is_empty(),
        }
    }

    /// Whether the case's DEM moves discs (then every step needs its forces).
    fn moving(&self) -> bool {
        self.dem.as_ref().is_some_and(|d| d.particles.moving)
    }
}

/// A fluid batch and its cases' couplings, shared by the cases' solvers.
pub(super) struct Coupled<B> {
    pub fluid: B,
    pub cases: Vec<CaseCoupling>,
    /// A failed pass fails every later call of every case.
    error: Option<String>,
}

/// What one case's DEM hands back from a pass: the discs to re-cover (when they moved) and
/// the DEM's time.
type DemResult = (usize, Option<Vec<DiscState>>, Duration);

impl<B: FluidBatch> Coupled<B> {
    /// Couples `scenes` (one per case of `fluid`, in order): each case's covered cells are
    /// set to its discs, and its set-up traffic is the batch's traffic then.
    pub fn new(scenes: &[&Scene], fluid: B) -> anyhow::Result<Self> {
        anyhow::ensure!(
            scenes.len() == fluid.cases(),
            "{} scenes for a fluid batch of {} cases",
            scenes.len(),
            fluid.cases()
        );
        let mut c = Self {
            fluid,
            cases: Vec::with_capacity(scenes.len()),
            error: None,
        };
        for (case, scene) in scenes.iter().enumerate() {
            c.cases.push(CaseCoupling::new(scene));
            c.cover(case, Changed::All)?;
            c.cases[case].setup = c.fluid.transfer();
        }
        Ok(c)
    }

    /// Sets case `case`'s covered cells to its discs' states (`changed` of them moved).
    pub fn cover(&mut self, case: usize, changed: Changed) -> anyhow::Result<()> {
        let c = &self.cases[case];
        if let Some(d) = &c.dem {
            let discs = d.particles.discs();
            self.fluid.cover(case, &discs, changed)?;
        } else if c.static_cover && changed == Changed::All {
            // Immersed obstacles without discs: their static cells only.
            self.fluid.cover(case, &[], changed)?;
        }
        Ok(())
    }

    /// Books `steps` coupled steps of case `case`; run now unless the batch defers them.
    pub fn book(&mut self, case: usize, steps: u64) -> anyhow::Result<()> {
        self.cases[case].steps += steps;
        if self.fluid.defers() {
            Ok(())
        } else {
            self.flush()
        }
    }

    /// Runs the booked steps of every case; a failure is kept and fails every later call.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        if let Some(e) = &self.error {
            anyhow::bail!("the batch failed: {e}");
        }
        let r = self.run_booked();
        if let Err(e) = &r {
            self.error = Some(format!("{e:#}"));
        }
        r
    }

    /// The lock-step: passes over the cases with steps left, one step each while any of them
    /// has moving discs (their DEMs need every step's forces), else as many as all of them
    /// have left (fixed rocks need only the last step's forces, for the outputs).
    fn run_booked(&mut self) -> anyhow::Result<()> {
        loop {
            let active: Vec<usize> = (0..self.cases.len())
                .filter(|&j| self.cases[j].steps > self.cases[j].stepped)
                .collect();
            let Some(least) = active
                .iter()
                .map(|&j| self.cases[j].steps - self.cases[j].stepped)
                .min()
            else {
                return Ok(());
            };
            let n = if active.iter().any(|&j| self.cases[j].moving()) {
                1
            } else {
                least.min(self.fluid.max_steps())
            };
            self.pass(&active, n)?;
        }
    }

    /// `n` coupled steps of the `active` cases: the fluid steps and the forces of the last,
    /// the DEMs, the moved discs' covered cells.
    fn pass(&mut self, active: &[usize], n: u64) -> anyhow::Result<()> {
        let wants: Vec<bool> = active
            .iter()
            .map(|&j| self.cases[j].dem.is_some())
            .collect();
        let t0 = Instant::now();
        let forces = self.fluid.step(active, n, &wants)?;
        let t1 = Instant::now();
        for &j in active {
            self.cases[j].stepped += n;
        }
        let results = self.run_dems(active, forces);
        let t2 = Instant::now();
        let moved: Vec<(usize, Vec<DiscState>)> = results
            .iter()
            .filter_map(|(j, d, _)| d.clone().map(|d| (*j, d)))
            .collect();
        if !moved.is_empty() {
            self.fluid.cover_moved(&moved)?;
        }
        let cover = t2.elapsed();
        for (j, _, dem) in results {
            let d = self.cases[j].dem.as_mut().expect("a DEM ran");
            d.split.add(t1 - t0, dem, cover);
        }
        Ok(())
    }

    /// The DEM half of the coupled step of each active case with discs from its forces, one
    /// rayon task per case (inline for one).
    fn run_dems(&mut self, active: &[usize], forces: Vec<Vec<[f64; 3]>>) -> Vec<DemResult> {
        use rayon::prelude::*;
        let mut jobs: Vec<(usize, &mut CaseDem, Vec<[f64; 3]>)> = Vec::new();
        let mut forces = forces.into_iter();
        let mut rest = self.cases.iter_mut().enumerate();
        for &j in active {
            let f = forces.next().unwrap_or_default();
            let (_, c) = rest.find(|(k, _)| *k == j).expect("active cases ascend");
            if let Some(d) = c.dem.as_mut() {
                jobs.push((j, d, f));
            }
        }
        let run = |(j, d, f): (usize, &mut CaseDem, Vec<[f64; 3]>)| {
            let t = Instant::now();
            let moved = d.after_fluid_step(&f);
            (j, moved, t.elapsed())
        };
        if jobs.len() <= 1 {
            jobs.into_iter().map(run).collect()
        } else {
            jobs.into_par_iter().map(run).collect()
        }
    }
}
