//! The `mmdegat` command-line program. All logic lives in [`mmdegat::cli`]; this file only maps
//! errors to a one-line message and a non-zero exit code: 1 for an error, 130 or 143 for a
//! training run that SIGINT or SIGTERM stopped (checkpoint written, `--resume` continues it).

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
        // Not an error: the run stopped as asked. 130 for SIGINT, 143 for SIGTERM.
        Err(e @ mmdegat::cli::CliError::Interrupted { signal, .. }) => {
            eprintln!("{e}");
            ExitCode::from(signal.exit_code())
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
