//! SIGINT and SIGTERM: the first one asks the run loop to stop at the end of its current batch
//! of steps, write a checkpoint and a `summary.json` with status "interrupted", and exit with
//! 128 + the signal number (130 for SIGINT, 143 for SIGTERM, the shell's convention). A second
//! one ends the process at once with the same code; every file is written atomically
//! (write, then rename), so what is on disk stays whole either way.
//!
//! The handlers only store into atomics (`signal_hook::flag`), which is async-signal-safe;
//! everything else happens in the run loop, which polls [`pending`].

use signal_hook::consts::{SIGINT, SIGTERM};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Once;

/// The last signal received (0 = none).
static SIGNAL: AtomicUsize = AtomicUsize::new(0);
/// Set by the first signal: arms the immediate exit on the next one.
static ARMED: AtomicBool = AtomicBool::new(false);
static INSTALL: Once = Once::new();

/// Installs the handlers (once per process; later calls do nothing). Without it a signal
/// kills the process as usual.
pub fn install() -> std::io::Result<()> {
    let mut result = Ok(());
    INSTALL.call_once(|| {
        result = (|| {
            for sig in [SIGINT, SIGTERM] {
                // The exit must be registered first: on the first signal ARMED is still false.
                signal_hook::flag::register_conditional_shutdown(sig, exit_code(sig), &ARMED)?;
                signal_hook::flag::register_usize(sig, &SIGNAL, sig as usize)?;
                signal_hook::flag::register(sig, &ARMED)?;
            }
            Ok(())
        })();
    });
    result
}

/// The signal received, if any.
pub fn pending() -> Option<i32> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s as i32),
    }
}

/// The exit status for a run stopped by `signal`: 128 + its number.
pub fn exit_code(signal: i32) -> i32 {
    128 + signal
}

/// "SIGINT", "SIGTERM" or "signal N".
pub fn name(signal: i32) -> String {
    match signal {
        SIGINT => "SIGINT".into(),
        SIGTERM => "SIGTERM".into(),
        s => format!("signal {s}"),
    }
}

/// The SIGINT number, for a stop that acts like one (`--interrupt-at`).
pub const INTERRUPT: i32 = SIGINT;
