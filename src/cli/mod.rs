//! The command-line interface: one clap subcommand per job. Each subcommand lives in its own file
//! and returns a [`CliError`] instead of panicking, so that bad input gives a one-line message.

mod bench;
mod cpu_steal;
pub mod diagnose;
pub mod eval;
mod gradcheck;
pub mod report;
pub mod reproduce;
pub mod svg;
pub mod trace;
pub mod train;
pub mod verify;
pub mod viewer;

use clap::{Parser, Subcommand};

/// Errors surfaced to the user of the command-line program.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// The command line did not parse.
    #[error("{0}")]
    Usage(String),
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
    #[error("unknown policy `{0}` (expected `greedy`, `random` or `patrol`)")]
    UnknownPolicy(String),
    /// `trace` was given none of `--out`, `--svg` and `--html`.
    #[error("nothing to write: give --out FILE, --svg FILE and/or --html FILE")]
    NoOutput,
    /// An output file exists and `--force` was not given.
    #[error("{0} exists; give --force to replace it")]
    Exists(String),
    /// A record could not be serialised.
    #[error("cannot serialise a trace record: {0}")]
    Json(serde_json::Error),
    /// An experiment step (train, eval, reproduce, report) failed.
    #[error(transparent)]
    Experiment(#[from] crate::experiment::ExpError),
    /// An SVG picture could not be drawn.
    #[error("{path}: cannot draw SVG: {message}")]
    Svg {
        /// The SVG file.
        path: String,
        /// The drawing backend's message.
        message: String,
    },
    /// A stop signal ended a training run early, its checkpoint written; the message says how
    /// to continue. `main` exits with [`crate::experiment::interrupt::StopSignal::exit_code`].
    #[error("{stopped}; continue with {resume}")]
    Interrupted {
        /// The signal.
        signal: crate::experiment::interrupt::StopSignal,
        /// What stopped, where.
        stopped: String,
        /// The command that continues it.
        resume: String,
    },
    /// `verify` found differences (each named on its own line of stdout).
    #[error("{differing} of {total} verified differ")]
    Differs {
        /// Targets with a difference.
        differing: usize,
        /// Targets verified.
        total: usize,
    },
}

/// Parses a thread count for clap: 0 is refused here, as `bench` does, because rayon reads 0
/// as "one per core", which is not what the user typed.
fn thread_count(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

/// A clap message on one line: its first line without the `error: ` prefix, then its tips (`a
/// similar argument exists: '--policy'`) and its pointer to `--help`, joined by `; `.
fn one_line(message: &str) -> String {
    let mut lines = message.lines().map(str::trim).filter(|l| !l.is_empty());
    let first = lines.next().unwrap_or_default();
    let mut parts = vec![first.strip_prefix("error: ").unwrap_or(first).to_owned()];
    for line in lines {
        if line.starts_with("tip:") {
            parts.push(line.to_owned());
        } else if let Some(rest) = line.strip_prefix("For more information, ") {
            parts.push(rest.trim_end_matches('.').to_owned());
        }
    }
    parts.join("; ")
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
    /// Print the crate version, the paper it reproduces and the kernels' instruction set.
    Info,
    /// Check every autodiff op's gradient against central finite differences (f64).
    Gradcheck(gradcheck::Args),
    /// Run one episode with a rule-based policy or a checkpoint; write it as JSON lines, an SVG
    /// picture and/or an HTML page that plays it back.
    Trace(trace::TraceArgs),
    /// Time a network's forward pass and train step on the reference workload (one JSON line).
    Bench(bench::Args),
    /// Train one model into a run directory (config, metrics, checkpoint, curve, manifest).
    Train(train::TrainArgs),
    /// Evaluate a checkpoint or a rule-based policy: KPIs with 95% confidence intervals.
    Eval(eval::EvalArgs),
    /// Train and evaluate every method of a preset (or write the plan), then report.
    Reproduce(reproduce::ReproduceArgs),
    /// Aggregate finished run directories into REPORT.md.
    Report(report::ReportArgs),
    /// Re-run finished runs (or a whole reproduction) from their manifests; compare every hash.
    Verify(verify::VerifyArgs),
    /// Split a checkpoint's next update's gradients by loss term and branch; how far each moved.
    Diagnose(diagnose::DiagnoseArgs),
}

/// Parses `std::env::args` and runs the chosen subcommand.
///
/// Usage errors (an unknown flag, a value that does not parse) become one-line errors like every
/// other; `--help` and `--version` print and exit as usual.
pub fn run() -> Result<(), CliError> {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => match e.kind() {
            clap::error::ErrorKind::DisplayHelp
            | clap::error::ErrorKind::DisplayVersion
            | clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => e.exit(),
            _ => return Err(CliError::Usage(one_line(&e.to_string()))),
        },
    };
    match cli.command {
        Command::Gradcheck(args) => gradcheck::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Info => {
            println!(
                "mmdegat {}: reproduces \"A Multi-Modal DRL Framework for Fair and Efficient \
                 Multi-UAV Communication Coverage\" (MM-DEGAT)",
                env!("CARGO_PKG_VERSION")
            );
            let isa = crate::autodiff::kernels::isa::Isa::current();
            println!(
                "kernels: {} (this CPU's best: {}; {}=1 or {}=1 lower it, results do not change)",
                isa.name(),
                crate::autodiff::kernels::isa::Isa::detect().name(),
                crate::autodiff::kernels::isa::NO_AVX512_VAR,
                crate::autodiff::kernels::isa::PORTABLE_VAR
            );
            Ok(())
        }
        Command::Trace(args) => trace::run(&args),
        Command::Train(args) => train::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Reproduce(args) => reproduce::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Verify(args) => verify::run(&args),
        Command::Diagnose(args) => diagnose::run(&args),
    }
}
