//! The `mmdegat` command-line program. All logic lives in [`mmdegat::cli`]; this file only maps
//! errors to a one-line message and a non-zero exit code.

use std::process::ExitCode;

/// Restores the default action of SIGPIPE (end the process quietly), as other Unix command-line
/// tools behave. Rust ignores SIGPIPE, so `println!` to a closed pipe (`mmdegat ... | head`)
/// panicked with a backtrace instead.
#[cfg(unix)]
fn default_sigpipe() {
    extern "C" {
        fn signal(signum: i32, handler: usize) -> usize;
    }
    // SIGPIPE is 13 and SIG_DFL is 0 on Linux and the BSDs, macOS included.
    const SIGPIPE: i32 = 13;
    const SIG_DFL: usize = 0;
    // SAFETY: `signal` is async-signal-safe, takes plain integers, and runs before any thread
    // is started.
    unsafe {
        signal(SIGPIPE, SIG_DFL);
    }
}

fn main() -> ExitCode {
    #[cfg(unix)]
    default_sigpipe();
    match mmdegat::cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
