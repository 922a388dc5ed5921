//! SIGINT and SIGTERM during training: stop at the next checkpointable update, not at once.
//!
//! ```text
//! signal --handler--> PENDING (an atomic, nothing else happens in the handler)
//!   --polled by run::train after each update--> loop ends at the next episode boundary
//!   --> checkpoint + CSVs written as a --max-updates stop writes them
//!   --> TrainOutcome::interrupted --> the CLI prints how to resume, exits 128 + signal
//! a second signal --handler--> _exit(128 + signal) at once
//! ```
//!
//! The handler only stores the signal number and, on a second signal, calls `_exit`: both are
//! async-signal-safe, unlike anything that allocates, locks or writes files. The training loop
//! polls [`pending`] between updates, so the work of the update in flight is kept. The flag is
//! process-wide and is never cleared: once a signal arrived, every later training loop of the
//! process (`reproduce` runs several) stops at its first chance.
//!
//! Only the `train` and `reproduce` commands call [`install`]; elsewhere (the library, `verify`)
//! the signals keep their default action and [`pending`] stays `None`.

use std::sync::atomic::{AtomicI32, Ordering};

/// The signal number received first, 0 while none.
static PENDING: AtomicI32 = AtomicI32::new(0);

/// A signal that asks a run to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopSignal {
    /// SIGINT (Ctrl-C).
    Interrupt,
    /// SIGTERM (`kill`, Slurm's preemption, requeue and time limit).
    Terminate,
}

/// SIGINT's number on Linux and the BSDs, macOS included.
const SIGINT: i32 = 2;
/// SIGTERM's number on Linux and the BSDs, macOS included.
const SIGTERM: i32 = 15;

impl StopSignal {
    fn number(self) -> i32 {
        match self {
            StopSignal::Interrupt => SIGINT,
            StopSignal::Terminate => SIGTERM,
        }
    }

    /// The signal's name, `SIGINT` or `SIGTERM`.
    pub fn name(self) -> &'static str {
        match self {
            StopSignal::Interrupt => "SIGINT",
            StopSignal::Terminate => "SIGTERM",
        }
    }

    /// The exit status of a process stopped by it: 128 + the signal number (130 for SIGINT, 143
    /// for SIGTERM), what a shell reports for a process the signal killed, so scripts and Slurm
    /// see the run as interrupted, not failed or finished.
    pub fn exit_code(self) -> u8 {
        128 + self.number() as u8
    }
}

/// The first stop signal received since [`install`], if any.
pub fn pending() -> Option<StopSignal> {
    match PENDING.load(Ordering::SeqCst) {
        SIGINT => Some(StopSignal::Interrupt),
        SIGTERM => Some(StopSignal::Terminate),
        _ => None,
    }
}

/// Catches SIGINT and SIGTERM for the rest of the process (see the module docs). Installing
/// twice is harmless. Does nothing on platforms without Unix signals.
pub fn install() {
    #[cfg(unix)]
    unix::install();
}

#[cfg(unix)]
mod unix {
    use super::{Ordering, PENDING, SIGINT, SIGTERM};

    extern "C" {
        fn signal(signum: i32, handler: usize) -> usize;
        fn _exit(status: i32) -> !;
    }

    /// Records the first signal; ends the process at once on the second.
    extern "C" fn on_signal(signum: i32) {
        if PENDING.swap(signum, Ordering::SeqCst) != 0 {
            // SAFETY: `_exit` is async-signal-safe. The checkpoint on disk stays whole: it is
            // only ever replaced by a rename.
            unsafe { _exit(128 + signum) }
        }
    }

    pub(super) fn install() {
        let handler = on_signal as extern "C" fn(i32) as usize;
        // SAFETY: `signal` is async-signal-safe and takes plain integers; the handler only
        // touches an atomic and calls `_exit`. On Linux (glibc, musl) and the BSDs `signal`
        // installs a handler that stays installed and restarts interrupted system calls.
        unsafe {
            signal(SIGINT, handler);
            signal(SIGTERM, handler);
        }
    }
}
