//! What keeps a long run alive across interruptions: checkpoints written during the run and
//! read back by `--resume` ([`checkpoint`]), and the SIGINT/SIGTERM handling that writes one
//! before the process exits ([`signals`]). The run loop itself is `crate::simulation`.

pub mod checkpoint;
pub mod signals;
