//! The probes the run loop feeds (paper §4.1–4.2): the section flux meter (`flux`) and the
//! throat meter (`channels`), and the statistics they report. They sit with the run loop
//! (`crate::simulation`), below the study that interprets them (`crate::passing`: references,
//! passing factors; `crate::sweep`: matrices and replicas), so the run loop imports nothing
//! from the study. [`PassingResult`] is here as plain data: the study computes it
//! (`passing::passing_factor`) and the run's summary.json carries it.

pub mod channels;
pub mod clogs;
pub mod flux;
pub mod throat_bins;

use serde::{Deserialize, Serialize};

/// Per-window and mean fluxes through the section S of one run (lattice units: area per
/// time step, positive downstream, i.e. along the body force).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct FluxStats {
    /// Fluid flux Q_f = Σ_section (1 − ε)·u_n of each window.
    pub q_f_windows: Vec<f64>,
    /// Solid flux Q_s = particle area crossing per step, of each window.
    pub q_s_windows: Vec<f64>,
    /// Means over the windows.
    pub q_f: f64,
    pub q_s: f64,
    /// The particle flux was zero over the last `jam_windows` windows; `None` (null) for a
    /// scene with no moving discs, where there is nothing to jam.
    pub jammed: Option<bool>,
    /// Moving-particle solid fraction the packing reached (φ_s actually used).
    pub phi_s_reached: f64,
    /// Steps per window.
    pub window: u64,
    /// Downstream passages of moving disc centres through S since step 0.
    #[serde(default)]
    pub passages: usize,
    /// The clogs since step 0 ([`clogs::find_clogs`]).
    #[serde(default)]
    pub clogs: Vec<clogs::Clog>,
}

/// `summary.json`'s `passing` object (Eqs 14–15).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct PassingResult {
    pub pf: f64,
    pub pf_s: f64,
    pub pf_f: f64,
    /// φ_s^p = Q_s/(Q_s + Q_f).
    pub phi_s_passed: f64,
    pub q_s: f64,
    pub q_f: f64,
    pub q_s0: f64,
    pub q_f0: f64,
    pub windows: usize,
    /// Standard deviation of PF over the windows (each window against the reference mean).
    pub pf_window_std: f64,
    pub pf_s_window_std: f64,
    pub pf_f_window_std: f64,
    /// See [`FluxStats::jammed`].
    pub jammed: Option<bool>,
    pub phi_s_reached: f64,
    /// The hydraulic passing factor PF_hyd = Q_hyd/Q_open: the same scene with its rocks and
    /// no moving discs against the open channel (no rocks, no moving discs), both fluid only:
    /// the rocks' hydraulic resistance alone. `None` when the run had no hydraulic references.
    #[serde(default)]
    pub pf_hyd: Option<f64>,
    /// PF_rel = PF/PF_hyd = (Q/Q_hyd)·(Q_open/Q0): what the moving particles lose to the rocks
    /// beyond what they lose in the open channel (1 for a scene with no moving discs, and
    /// for rocks that leave the channel open).
    #[serde(default)]
    pub pf_rel: Option<f64>,
    /// Downstream passages of moving disc centres through S since step 0 (the rows of
    /// `passages.csv`).
    #[serde(default)]
    pub passages: usize,
    /// The clogs: stops of the passages longer than `flux.clog_intervals` mean passage
    /// intervals ([`clogs::Clog`]).
    #[serde(default)]
    pub clogs: Vec<clogs::Clog>,
}
