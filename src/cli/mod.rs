//! The command-line interface: one clap subcommand per job. Each subcommand lives in its own file
//! and returns a [`CliError`] instead of panicking, so that bad input gives a one-line message.

mod bench;
mod gradcheck;
mod svg;
pub mod trace;

use clap::{Parser, Subcommand};

/// Errors surfaced to the user of the command-line program.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A gradient check failed (the message names the checks).
    #[error("{0}")]
    Check(String),
    /// An argument outside its allowed range.
    #[error("{0}")]
    Invalid(String),
    /// A network error (building, running or loading a model).
    #[error(transparent)]
    Nn(#[from] crate::nn::NnError),
    /// An I/O error with the path it concerns.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory that could not be read or written.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A scenario config was unreadable or invalid.
    #[error(transparent)]
    Config(#[from] crate::env::ConfigError),
    /// The simulator rejected a request.
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    /// `--policy` named no known policy.
    #[error("unknown policy `{0}` (expected `greedy` or `random`)")]
    UnknownPolicy(String),
    /// `trace` was given neither `--out` nor `--svg`.
    #[error("nothing to write: give --out FILE and/or --svg FILE")]
    NoOutput,
    /// A record could not be serialised.
    #[error("cannot serialise a trace record: {0}")]
    Json(serde_json::Error),
    /// An SVG picture could not be drawn.
    #[error("{path}: cannot draw SVG: {message}")]
    Svg {
        /// The SVG file.
        path: String,
        /// The drawing backend's message.
        message: String,
    },
}

/// `mmdegat`: reproduce the MM-DEGAT paper on an ordinary machine.
#[derive(Debug, Parser)]
#[command(name = "mmdegat", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print the crate version and the paper it reproduces.
    Info,
    /// Check every autodiff op's gradient against central finite differences (f64).
    Gradcheck(gradcheck::Args),
    /// Run one episode with a rule-based policy; write it as JSON lines and/or an SVG picture.
    Trace(trace::TraceArgs),
    /// Time a network's forward pass and train step on the reference workload (one JSON line).
    Bench(bench::Args),
}

/// Parses `std::env::args` and runs the chosen subcommand.
pub fn run() -> Result<(), CliError> {
    let cli = Cli::parse();
    match cli.command {
        Command::Gradcheck(args) => gradcheck::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Info => {
            println!(
                "mmdegat {}: reproduces \"A Multi-Modal DRL Framework for Fair and Efficient \
                 Multi-UAV Communication Coverage\" (MM-DEGAT)",
                env!("CARGO_PKG_VERSION")
            );
            Ok(())
        }
        Command::Trace(args) => trace::run(&args),
    }
}
