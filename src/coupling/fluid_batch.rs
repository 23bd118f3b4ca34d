//! The narrow interface a fluid batch (the rayon CPU lattice, the wgpu GPU batch of K cases)
//! offers the coupled loop: step some of its cases with their current covered cells and hand
//! over their per-disc hydrodynamic forces, move a case's covered cells to new disc states,
//! keep and restore a case's snapshot, download its state, run its stability guard and
//! measure its fluxes. Everything above it (the DEM, the lock-step of the cases, the time
//! split, the outputs) is written once, in [`super::CoupledSolver`] and its batch.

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

/// Which discs changed since the last `FluidBatch::cover`.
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

/// What the coupled loop needs of a fluid batch: K cases of one grid and compiled variant
/// (a single run is K = 1), each addressed by its index.
pub trait FluidBatch: Send {
    /// The cases K.
    fn cases(&self) -> usize;
    /// Steps one [`Self::step`] may take at most when no case has moving discs (a GPU's
    /// steps per submission).
    fn max_steps(&self) -> u64 {
        u64::MAX
    }
    /// Whether [`super::Solver::advance`] only books its steps, run with the other cases'
    /// when a state is needed (a device batch), rather than at once (the CPU).
    fn defers(&self) -> bool {
        false
    }
    /// Advances the cases in `active` (ascending) by `steps` lattice steps with their current
    /// covered cells. Returns, per active case with `forces[k]` set, its per-disc
    /// (fx, fy, torque) of the last step in disc order, lattice units (empty otherwise).
    fn step(
        &mut self,
        active: &[usize],
        steps: u64,
        forces: &[bool],
    ) -> anyhow::Result<Vec<Vec<[f64; 3]>>>;
    /// Moves case `case`'s covered cells to its discs' states `discs` (all discs, in order);
    /// `changed` says which of them moved since the last call.
    fn cover(&mut self, case: usize, discs: &[DiscState], changed: Changed) -> anyhow::Result<()>;
    /// Moves the covered cells of the cases whose moving discs the DEM step just moved (a
    /// device batch writes them all at once).
    fn cover_moved(&mut self, moved: &[(usize, Vec<DiscState>)]) -> anyhow::Result<()> {
        for (case, discs) in moved {
            self.cover(*case, discs, Changed::Moving)?;
        }
        Ok(())
    }
    /// Keeps a copy of case `case`'s current state (the last state known good).
    fn snapshot(&mut self, case: usize) -> anyhow::Result<()>;
    /// Returns case `case` to its last snapshot (the covered cells are set again by `cover`).
    fn restore(&mut self, case: usize) -> anyhow::Result<()>;
    /// Case `case`'s current state, layout `f[(y·Q + i)·nx + x]`.
    fn download(&mut self, case: usize) -> anyhow::Result<StateRef<'_>>;
    /// Replaces case `case`'s current state (a checkpoint's populations, the layout of
    /// `download`). Errors on another precision or size.
    fn upload(&mut self, case: usize, state: &State) -> anyhow::Result<()>;
    /// Stability guard of case `case`: its first cell with NaN, ρ ≤ 0 or Mach above the
    /// limit, on the streamed moments the outputs write.
    fn guard(&mut self, case: usize, mach_limit: f64) -> anyhow::Result<Option<BadCell>>;
    /// Registers case `case`'s flux probes (replacing earlier ones).
    fn set_probes(&mut self, case: usize, probes: &[FluxProbe]) -> anyhow::Result<()>;
    /// Case `case`'s registered probes' fluxes in its current state, in registration order.
    fn probe_fluxes(&mut self, case: usize) -> anyhow::Result<Vec<f64>>;
    /// Host–device traffic of the whole batch so far (zeros on the CPU).
    fn transfer(&self) -> Transfer;
    /// "cpu" or "gpu".
    fn name(&self) -> &'static str;
    /// Device description.
    fn adapter(&self) -> String;
    /// Device memory allocated now (bytes), where the device reports it.
    fn device_memory_bytes(&self) -> Option<u64> {
        None
    }
}
