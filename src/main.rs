//! The `mmdegat` command-line program. All logic lives in [`mmdegat::cli`]; this file only maps
//! errors to a one-line message and a non-zero exit code.

use std::process::ExitCode;

fn main() -> ExitCode {
    match mmdegat::cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
