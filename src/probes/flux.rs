//! Flux through a cross-section S (paper §4.1): the fluid flux Q_f = Σ_S (1 − ε)·u_n sampled
//! every `sample_every` steps, and the solid flux Q_s = the signed area of discs whose
//! centres cross S, per step. Crossings are counted from each disc's unwrapped displacement
//! between samples, so a periodic wrap never counts twice and the net count is exact whatever
//! the path (it depends only on the end points), provided a disc moves less than half the
//! period between two samples.

use super::clogs::{self, ClogRule, Passage};
use super::FluxStats;
use crate::backend::Solver;
use crate::coupling::FluxProbe;
use crate::domain::Axis;

/// Accumulates the per-window fluxes of one run.
pub struct FluxMeter {
    /// The section's line y = row + ½ (cell centres).
    line: f64,
    /// Downstream unit normal of the section (along y).
    normal: [f64; 2],
    period: Option<f64>,
    warmup: u64,
    window: u64,
    windows: u64,
    jam_windows: u64,
    /// The section's flux probe (index in the solver's probes).
    probe: usize,
    /// Last sampled y of each disc (None for fixed discs).
    last_y: Vec<Option<f64>>,
    areas: Vec<f64>,
    fluid_sum: Vec<f64>,
    fluid_samples: Vec<u64>,
    solid_area: Vec<f64>,
    /// Every downstream passage of a moving disc centre, warm-up included.
    passages: Vec<Passage>,
    /// The fluid flux of every sample: (step, Q_f).
    fluid_trace: Vec<(u64, f64)>,
    /// The last step sampled.
    last_step: u64,
    /// What ends the run besides its windows, and what a clog is.
    ending: Ending,
}

/// What ends a flux run besides its windows (`[flux] until`, `max_passages`) and when a stop
/// of the passages is a clog (`clog_intervals`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ending {
    pub until_clog: bool,
    pub max_passages: Option<u64>,
    pub rule: ClogRule,
}

impl Ending {
    pub fn of(f: &crate::case::FluxCase) -> Self {
        Self {
            until_clog: f.until == crate::case::FluxUntil::Clog,
            max_passages: f.max_passages,
            rule: ClogRule {
                intervals: f.clog_intervals,
            },
        }
    }
}

impl FluxMeter {
    /// `section_y` in lattice units; `downstream` = +1 or −1 along y; `period` = the domain
    /// height when y is periodic. Registers the section's flux probe with the solver.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        section_y: f64,
        ny: usize,
        downstream: f64,
        period: Option<f64>,
        warmup: u64,
        window: u64,
        windows: u64,
        jam_windows: u64,
        ending: Ending,
        solver: &mut dyn Solver,
        fixed: &[bool],
    ) -> anyhow::Result<Self> {
        let row = (section_y.floor().max(0.0) as usize).min(ny - 1);
        let rows = solver.particle_rows();
        let radii = solver.particle_radii();
        let normal = [0.0, downstream.signum()];
        let probe = solver.add_probe(FluxProbe::Row { y: row, normal })?;
        Ok(Self {
            line: row as f64 + 0.5,
            normal,
            period,
            warmup,
            window,
            windows,
            jam_windows,
            probe,
            // Fixed discs never cross.
            last_y: rows
                .iter()
                .zip(fixed)
                .map(|(r, &f)| (!f).then_some(r.pos[1]))
                .collect(),
            areas: radii.iter().map(|r| std::f64::consts::PI * r * r).collect(),
            fluid_sum: vec![0.0; windows as usize],
            fluid_samples: vec![0; windows as usize],
            solid_area: vec![0.0; windows as usize],
            passages: Vec::new(),
            fluid_trace: Vec::new(),
            last_step: 0,
            ending,
        })
    }

    /// Steps the run must last.
    pub fn total_steps(&self) -> u64 {
        self.warmup + self.window * self.windows
    }

    /// The window a step belongs to (None during the warm-up).
    fn window_of(&self, step: u64) -> Option<usize> {
        if step <= self.warmup {
            return None;
        }
        let w = ((step - self.warmup - 1) / self.window) as usize;
        (w < self.windows as usize).then_some(w)
    }

    /// Samples the state reached at `step`.
    pub fn sample(&mut self, step: u64, solver: &mut dyn Solver) -> anyhow::Result<()> {
        let rows = solver.particle_rows();
        let window = self.window_of(step);
        for (k, r) in rows.iter().enumerate() {
            let Some(prev) = self.last_y[k] else { continue };
            let now = r.pos[1];
            let mut dy = now - prev;
            if let Some(p) = self.period {
                dy = Axis::periodic(p).min_image(dy);
            }
            // Downstream crossings of the line along the unwrapped path prev → prev + dy.
            let crossings = -crossings(prev, prev + dy, self.line, self.period) * self.normal[1];
            if let Some(w) = window {
                self.solid_area[w] += crossings * self.areas[k];
            }
            for _ in 0..crossings.max(0.0) as usize {
                self.passages.push(Passage {
                    step,
                    disc: k,
                    x: r.pos[0],
                });
            }
            self.last_y[k] = Some(now);
        }
        // Sampled in the warm-up too: a clog that forms there is told a seal or an arch.
        let q = solver.probe_fluxes()?[self.probe];
        if let Some(w) = window {
            self.fluid_sum[w] += q;
            self.fluid_samples[w] += 1;
        }
        self.fluid_trace.push((step, q));
        self.last_step = step;
        Ok(())
    }

    /// Every passage so far, warm-up included (`passages.csv`).
    pub fn passages(&self) -> &[Passage] {
        &self.passages
    }

    /// The steps of the passages since the flow started (the first avalanche begins there).
    fn passage_steps(&self) -> Vec<u64> {
        self.passages.iter().map(|p| p.step).collect()
    }

    /// Why the run ends before its windows do, at the step last sampled: `"clog"` (a clog
    /// holds) or `"max_passages"`; None with `until = "steps"`, in the warm-up (the windows
    /// then have a step to measure) or while neither holds.
    pub fn ended_by(&self) -> Option<&'static str> {
        let e = &self.ending;
        if !e.until_clog || self.last_step <= self.warmup {
            return None;
        }
        let steps = self.passage_steps();
        if e.max_passages.is_some_and(|n| steps.len() as u64 >= n) {
            return Some("max_passages");
        }
        clogs::clogged_now(&steps, self.last_step, e.rule).then_some("clog")
    }

    /// The statistics of the windows completed so far.
    pub fn finish(&self, phi_s_reached: f64) -> FluxStats {
        let done: Vec<usize> = (0..self.windows as usize)
            .filter(|&w| self.fluid_samples[w] > 0)
            .collect();
        let q_f_windows: Vec<f64> = done
            .iter()
            .map(|&w| self.fluid_sum[w] / self.fluid_samples[w] as f64)
            .collect();
        // A run ended early (`until = "clog"`) divides its last window by the steps it ran.
        let steps_in = |w: usize| {
            let from = self.warmup + w as u64 * self.window;
            self.last_step.saturating_sub(from).clamp(1, self.window) as f64
        };
        let q_s_windows: Vec<f64> = done
            .iter()
            .map(|&w| self.solid_area[w] / steps_in(w))
            .collect();
        let mean = |v: &[f64]| {
            if v.is_empty() {
                0.0
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        let k = self.jam_windows as usize;
        // No moving disc: nothing can jam (null, not a jam).
        let has_moving = self.last_y.iter().any(Option::is_some);
        let jammed = has_moving.then(|| {
            k > 0
                && q_s_windows.len() >= k
                && q_s_windows[q_s_windows.len() - k..]
                    .iter()
                    .all(|&q| q.abs() < 1e-12)
        });
        FluxStats {
            q_f: mean(&q_f_windows),
            q_s: mean(&q_s_windows),
            q_f_windows,
            q_s_windows,
            jammed,
            phi_s_reached,
            window: self.window,
            passages: self.passages.len(),
            clogs: clogs::find_clogs(
                &self.passage_steps(),
                0,
                self.last_step,
                &self.fluid_trace,
                self.ending.rule,
            ),
        }
    }
}

/// What a checkpoint keeps of a [`FluxMeter`]: the per-window accumulators and each disc's
/// last sampled y (the rest follows from the case).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FluxMeterState {
    last_y: Vec<Option<f64>>,
    fluid_sum: Vec<f64>,
    fluid_samples: Vec<u64>,
    solid_area: Vec<f64>,
    passages: Vec<Passage>,
    fluid_trace: Vec<(u64, f64)>,
    last_step: u64,
}

impl FluxMeter {
    pub fn save(&self) -> FluxMeterState {
        FluxMeterState {
            last_y: self.last_y.clone(),
            fluid_sum: self.fluid_sum.clone(),
            fluid_samples: self.fluid_samples.clone(),
            solid_area: self.solid_area.clone(),
            passages: self.passages.clone(),
            fluid_trace: self.fluid_trace.clone(),
            last_step: self.last_step,
        }
    }

    /// Continues from `state`, which must be of a meter with the same windows and discs.
    pub fn restore(&mut self, state: &FluxMeterState) -> anyhow::Result<()> {
        if state.last_y.len() != self.last_y.len() || state.fluid_sum.len() != self.fluid_sum.len()
        {
            anyhow::bail!(
                "the saved flux meter has {} discs and {} windows, the case {} and {}",
                state.last_y.len(),
                state.fluid_sum.len(),
                self.last_y.len(),
                self.fluid_sum.len()
            );
        }
        self.last_y.clone_from(&state.last_y);
        self.fluid_sum.clone_from(&state.fluid_sum);
        self.fluid_samples.clone_from(&state.fluid_samples);
        self.solid_area.clone_from(&state.solid_area);
        self.passages.clone_from(&state.passages);
        self.fluid_trace.clone_from(&state.fluid_trace);
        self.last_step = state.last_step;
        Ok(())
    }
}

/// Signed number of times the straight path a → b crosses the line y = c (and, with a
/// period, its images c + kP): +1 per crossing in −y (downward), −1 per crossing upward.
pub fn crossings(a: f64, b: f64, c: f64, period: Option<f64>) -> f64 {
    match period {
        Some(p) => ((a - c) / p).floor() - ((b - c) / p).floor(),
        None => {
            let above = |y: f64| if y >= c { 1.0 } else { 0.0 };
            above(a) - above(b)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::crossings;

    #[test]
    fn crossings_are_signed_and_wrap_once() {
        // Down through the line, up through it, and not at all.
        assert_eq!(crossings(30.0, 20.0, 25.5, Some(100.0)), 1.0);
        assert_eq!(crossings(20.0, 30.0, 25.5, Some(100.0)), -1.0);
        assert_eq!(crossings(30.0, 27.0, 25.5, Some(100.0)), 0.0);
        // Across the periodic seam y = 0 ≡ 100 (a line at 0.5): the unwrapped path 1 → −1
        // crosses once, and the image line at 100.5 is not counted again.
        assert_eq!(crossings(1.0, -1.0, 0.5, Some(100.0)), 1.0);
        // A full period down crosses exactly once.
        assert_eq!(crossings(50.0, -50.0, 25.5, Some(100.0)), 1.0);
        assert_eq!(crossings(30.0, 20.0, 25.5, None), 1.0);
        assert_eq!(crossings(20.0, 30.0, 25.5, None), -1.0);
    }
}
