//! rockflow: lattice Boltzmann simulation of self-compacting concrete (a Papanastasiou–Bingham
//! mortar) flowing through the voids of rock-filled concrete.
//!
//! The public flow is `Case` (a TOML file) → `Scene` (lattice-unit geometry and model) →
//! `Simulation` (a backend stepping it) → outputs.

// Lattice loops index several tables (C, W, M, OPPOSITE) by the same direction i; iterator
// chains would hide that correspondence.
#![allow(clippy::needless_range_loop)]

pub mod backend;
pub mod bench;
pub mod case;
pub mod console;
pub mod coupling;
pub mod dem;
pub mod domain;
pub mod fluid;
pub mod gpu;
pub mod lattice;
pub mod output;
pub mod passing;
pub mod plot;
pub mod plot_throats;
pub mod probes;
pub mod real;
pub mod run;
pub mod scene;
pub mod simulation;
pub mod sweep;
pub mod units;
