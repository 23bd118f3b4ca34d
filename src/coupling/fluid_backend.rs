//! The narrow interface a fluid backend (the rayon CPU path, the wgpu GPU path) offers the
//! coupled solver: step the lattice with the current covered cells, hand over the per-disc
//! hydrodynamic forces, move the covered cells to new disc states, keep and restore a
//! snapshot, download the state, run the stability guard and measure fluxes. Everything above
//! it (the DEM, the time split, the outputs) is written once, in `CoupledSolver`.

use super::probes::FluxProbe;
use crate::fluid::imb::DiscState;
use crate::fluid::macroscopic::BadCell;
use crate::real::Real;

/// A distribution state in either precision, layout `f[(y·Q + i)·nx + x]`. Serialised
/// bit-exactly into checkpoints (`run::checkpoint`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum State {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// What a solver carries from step to step besides its fixed set-up: the populations and,
/// with discs, the DEM (discs and contact springs). The covered cells follow from the discs.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolverState {
    pub populations: State,
    pub dem: Option<crate::dem::DemState>,
}

impl State {
    /// The values as `T` when they are of that precision.
    pub fn as_slice<T: Real>(&self) -> Option<&[T]> {
        match self {
            State::F32(v) if std::mem::size_of::<T>() == 4 => Some(bytemuck::cast_slice(v)),
            State::F64(v) if std::mem::size_of::<T>() == 8 => Some(bytemuck::cast_slice(v)),
            _ => None,
        }
    }

    /// "f32" or "f64".
    pub fn precision(&self) -> &'static str {
        match self {
            State::F32(_) => "f32",
            State::F64(_) => "f64",
        }
    }

    /// The state as `T` of `len` values, or an error naming what differs.
    pub fn expect<T: Real>(&self, len: usize) -> anyhow::Result<&[T]> {
        let v = self.as_slice::<T>().ok_or_else(|| {
            anyhow::anyhow!(
                "the state is {} but the solver runs in f{}",
                self.precision(),
                8 * std::mem::size_of::<T>()
            )
        })?;
        if v.len() != len {
            anyhow::bail!("the state has {} values but the lattice {len}", v.len());
        }
        Ok(v)
    }

    pub fn len(&self) -> usize {
        match self {
            State::F32(v) => v.len(),
            State::F64(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Value k widened to f64.
    pub fn get(&self, k: usize) -> f64 {
        match self {
            State::F32(v) => v[k] as f64,
            State::F64(v) => v[k],
        }
    }
}

/// A borrowed distribution state (the CPU's own, or the GPU's last download).
#[derive(Clone, Copy, Debug)]
pub enum StateRef<'a> {
    F32(&'a [f32]),
    F64(&'a [f64]),
}

impl<'a> StateRef<'a> {
    /// Wraps a slice of either precision.
    pub fn of<T: Real>(v: &'a [T]) -> Self {
        if std::mem::size_of::<T>() == 4 {
            StateRef::F32(bytemuck::cast_slice(v))
        } else {
            StateRef::F64(bytemuck::cast_slice(v))
        }
    }

    pub fn to_owned(self) -> State {
        match self {
            StateRef::F32(v) => State::F32(v.to_vec()),
            StateRef::F64(v) => State::F64(v.to_vec()),
        }
    }
}

/// Which discs changed since the last `FluidBackend::cover`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Changed {
    /// Every disc (at the start and after a restore).
    All,
    /// The moving discs (after a DEM step); fixed rocks keep their cells.
    Moving,
}

/// Bytes and synchronisations between host and device, summed over a run. `state_bytes` are
/// the whole-state downloads (field outputs, mass, the guard's search for the failing cell,
/// coverage checks), kept apart from the stepping's own traffic: their submits and waits are
/// not counted in `submits` and `syncs`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Transfer {
    /// Host → device bytes (queue writes) of the stepping.
    pub upload_bytes: u64,
    /// Device → host bytes (mapped reads) of the stepping.
    pub readback_bytes: u64,
    /// Command-buffer submissions.
    pub submits: u64,
    /// Host waits on the device.
    pub syncs: u64,
    /// Device → host bytes of whole-state downloads.
    pub state_bytes: u64,
}

impl std::ops::Add for Transfer {
    type Output = Transfer;
    fn add(self, o: Transfer) -> Transfer {
        Transfer {
            upload_bytes: self.upload_bytes + o.upload_bytes,
            readback_bytes: self.readback_bytes + o.readback_bytes,
            submits: self.submits + o.submits,
            syncs: self.syncs + o.syncs,
            state_bytes: self.state_bytes + o.state_bytes,
        }
    }
}

impl std::ops::Sub for Transfer {
    type Output = Transfer;
    fn sub(self, o: Transfer) -> Transfer {
        Transfer {
            upload_bytes: self.upload_bytes - o.upload_bytes,
            readback_bytes: self.readback_bytes - o.readback_bytes,
            submits: self.submits - o.submits,
            syncs: self.syncs - o.syncs,
            state_bytes: self.state_bytes - o.state_bytes,
        }
    }
}

/// A run's traffic: the set-up (initial state, static tables, the first disc states) and
/// what the stepping moved since, over `steps` steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TransferCount {
    pub setup: Transfer,
    pub run: Transfer,
    pub steps: u64,
    /// Some(K): the counters are those of a GPU ensemble of K cases stepped as one (its whole
    /// traffic, per batch step); None: of this run alone.
    pub batch_cases: Option<usize>,
}

/// What the coupled solver needs of a fluid backend.
pub trait FluidBackend {
    /// Advances `steps` lattice steps with the current covered cells. With `forces`, the
    /// per-disc hydrodynamic force and torque of the last step are made ready for
    /// `disc_forces`.
    fn step(&mut self, steps: u64, forces: bool) -> anyhow::Result<()>;
    /// Per-disc (fx, fy, torque) from the fluid in the last step, disc order, lattice units.
    fn disc_forces(&mut self) -> anyhow::Result<Vec<[f64; 3]>>;
    /// Moves the covered cells to the discs' states `discs` (all discs, in order); `changed`
    /// says which of them moved since the last call.
    fn cover(&mut self, discs: &[DiscState], changed: Changed) -> anyhow::Result<()>;
    /// Keeps a copy of the current state (the last state known good).
    fn snapshot(&mut self) -> anyhow::Result<()>;
    /// Returns to the last snapshot (the covered cells are set again by `cover`).
    fn restore(&mut self) -> anyhow::Result<()>;
    /// The current state, layout `f[(y·Q + i)·nx + x]`.
    fn download(&mut self) -> anyhow::Result<StateRef<'_>>;
    /// Replaces the current state (a checkpoint's populations, same layout as `download`);
    /// the GPU uploads it into its current buffers. Errors on another precision or size.
    fn upload(&mut self, state: &State) -> anyhow::Result<()>;
    /// Stability guard: the first cell with NaN, ρ ≤ 0 or Mach above the limit.
    fn guard(&mut self, mach_limit: f64) -> anyhow::Result<Option<BadCell>>;
    /// Registers the flux probes `probe_fluxes` evaluates (replacing earlier ones).
    fn set_probes(&mut self, probes: &[FluxProbe]) -> anyhow::Result<()>;
    /// The registered probes' fluxes in the current state, in registration order.
    fn probe_fluxes(&mut self) -> anyhow::Result<Vec<f64>>;
    /// Host–device traffic so far (zeros on the CPU).
    fn transfer(&self) -> Transfer;
    /// "cpu" or "gpu".
    fn name(&self) -> &'static str;
    /// Device description.
    fn adapter(&self) -> String;
    /// Device memory allocated now (bytes), where the device reports it.
    fn device_memory_bytes(&self) -> Option<u64> {
        None
    }
    /// Some(K) when the backend is one case of K stepped as one, whose `transfer` counts the
    /// whole batch's traffic.
    fn batch_cases(&self) -> Option<usize> {
        None
    }
    /// Offers the backend the case's DEM. A backend that takes it (returns true: a coupled GPU
    /// ensemble case) runs the coupled steps itself, DEM included ([`super::CaseDem`]):
    /// `step(n, true)` then books n coupled steps, run with the other cases' when a state is
    /// needed. Others return false and the coupled solver runs the DEM.
    fn attach_dem(&mut self, _dem: &super::SharedDem) -> bool {
        false
    }
    /// Runs whatever steps are booked, so that the DEM shared by [`Self::attach_dem`] is
    /// current (a failure is reported by the next fallible call).
    fn settle(&self) {}
}
