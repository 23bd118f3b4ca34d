//! The wgpu backend: one fluid batch of K cases of one grid and compiled variant, a single
//! run being K = 1 (`batch`, the one owner of the device state), over the batched step
//! (`step`), the discs' rasteriser (`cover`), the flux probes (`probes`) and their buffer
//! layout (`layout`); WGSL generated from the lattice descriptor with the scene's switches as
//! constants (`shadergen`, `unroll`); device selection (`context`) and plumbing (`device`).

pub mod batch;
pub mod context;
pub mod cover;
pub mod device;
pub mod layout;
pub mod probes;
pub mod shadergen;
pub mod step;
pub mod unroll;

/// GPU set-up failures; `GridTooLarge`, `NoF64`, `TooManyParticles` and `OutOfDeviceMemory`
/// are input problems (exit code 2).
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no GPU adapter found (install a Vulkan driver, e.g. Debian's mesa-vulkan-drivers for the lavapipe software GPU, or use --backend cpu)")]
    NoAdapter,
    #[error("adapter {adapter} lacks SHADER_F64: run.precision = \"f64\" needs it (use f32 or --backend cpu)")]
    NoF64 { adapter: String },
    #[error("grid too large for {adapter}: a distribution buffer needs {needed} bytes but the device allows {limit} per storage buffer; use a smaller domain.nx × domain.ny, f32, or --backend cpu")]
    GridTooLarge {
        adapter: String,
        needed: u64,
        limit: u64,
    },
    #[error("particles[{first_excess}]: the GPU buffers of {adapter} hold at most {max} discs here ({why}); the case has {count}; use fewer or larger-grid-fraction particles, a smaller domain, or --backend cpu")]
    TooManyParticles {
        adapter: String,
        /// Index of the first disc that does not fit.
        first_excess: usize,
        max: usize,
        count: usize,
        why: String,
    },
    #[error("case too large for {adapter}: its device buffers need about {needed} bytes ({cells} cells × {per_cell} B + the coupling's), but the device has {available} bytes of device-local memory; use a smaller domain.nx × domain.ny, f32, or --backend cpu")]
    OutOfDeviceMemory {
        adapter: String,
        needed: u64,
        cells: u64,
        per_cell: u64,
        available: u64,
    },
    #[error("GPU device request failed on {adapter}: {message}")]
    Device { adapter: String, message: String },
    #[error("GPU readback failed: {0}")]
    Readback(String),
}
