//! The experiments layer: training and evaluation runs on disk, the reproduction grid, reports.
//!
//! ```text
//! presets (quick/study/paper) --plan--> jobs (one `mmdegat train`/`eval` line each)
//!   --train (run) and eval (evaluation), locally or as a Slurm array--> run directories (layout:
//!     config, metrics, checkpoint, manifest, eval)
//!   --report--> REPORT.md, per-seed CSV, summary JSON, learning-curve SVGs
//!   --verify--> each run re-run from its manifest in a temporary directory, hashes compared
//! ```
//!
//! - [`interrupt`]: SIGINT/SIGTERM stop a training run at its next checkpointable update.
//! - [`presets`]: the three reproduction sizes, the methods and how a run's config is built.
//! - [`plan`]: the grid of jobs as command lines, the job list and the Slurm script.
//! - [`layout`]: the files of a run directory, evaluation file names, the directory's lock.
//! - [`run_csv`]: the run CSVs' columns (defined once), the rows written, reading them by name.
//! - [`run`]: the training driver: fresh and resumed runs, checkpoints, progress.
//! - [`split`]: the train, validation and test layouts, by name, and the rule of their use.
//! - [`claims`]: paired contrasts, their aggregate over scenarios, the paper's claims judged.
//! - [`evaluation`]: evaluating a checkpoint or a rule-based policy on fixed layouts.
//! - [`manifest`]: the manifest of a finished run or evaluation, with the git commit.
//! - [`stats`]: mean and Student-t 95% confidence intervals.
//! - [`report`]: aggregation of finished run directories into REPORT.md, CSV and JSON.
//! - [`plot`]: learning curves and training diagnostics as SVG (plotters).
//! - [`paper`]: the paper's Table III and IV numbers, as data.
//! - [`verify`]: re-runs finished runs from their manifests and compares every recorded hash.
//!
//! Everything a run writes except `timing.csv` and the progress bar is a function of its config
//! and seed, so the same inputs give byte-identical files.

pub mod claims;
pub mod evaluation;
pub mod interrupt;
pub mod layout;
pub mod manifest;
pub mod paper;
pub mod plan;
pub mod plot;
pub mod presets;
pub mod report;
pub mod run;
pub mod run_csv;
pub mod split;
pub mod stats;
pub mod verify;

use std::path::Path;

/// Why an experiment step failed. Every message is one line.
#[derive(Debug, thiserror::Error)]
pub enum ExpError {
    /// A file or directory could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The path concerned.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A JSON file could not be parsed.
    #[error("{path}: malformed {what}: {message}")]
    Malformed {
        /// The file.
        path: String,
        /// What it should have held (a checkpoint, a config, ...).
        what: &'static str,
        /// The parser's message, on one line.
        message: String,
    },
    /// A value could not be serialised.
    #[error("cannot serialise {0}")]
    Serialise(String),
    /// Training failed.
    #[error(transparent)]
    Train(#[from] crate::rl::TrainError),
    /// A training checkpoint parses but does not restore a run (it does not fit its own config,
    /// or holds values a run cannot continue from).
    #[error("{path}: {source}")]
    Checkpoint {
        /// The checkpoint file.
        path: String,
        /// Why it does not restore.
        source: crate::rl::TrainError,
    },
    /// Another process holds the run directory's lock.
    #[error("{dir} is in use by another mmdegat process ({})", pid.map_or("pid unknown".to_owned(), |p| format!("pid {p}")))]
    Busy {
        /// The run directory.
        dir: String,
        /// The holder's process id, as it wrote it into the lock file.
        pid: Option<u32>,
    },
    /// The simulator failed.
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    /// A scenario config was invalid.
    #[error(transparent)]
    Config(#[from] crate::env::ConfigError),
    /// The network failed during evaluation.
    #[error("evaluation: {0}")]
    Nn(#[from] crate::nn::NnError),
    /// The output directory already holds a run.
    #[error("{0} already holds a run ({1}); use --force to overwrite it or --resume to continue it")]
    Occupied(String, String),
    /// The output directory already holds this evaluation's file (or, for a rule-based policy,
    /// another run's); `eval` has no `--resume`, so the way out is `--force` or another `--out`.
    #[error("{dir} already holds {what}; use --force to overwrite it or give another --out")]
    EvalExists {
        /// The output directory.
        dir: String,
        /// What it holds: the evaluation file, or `a run (FILE)`.
        what: String,
    },
    /// A checkpoint's network cannot read the evaluated scenario's observations.
    #[error("{path}: checkpoint was trained for {trained}, scenario has {given}{hint}")]
    ScenarioShape {
        /// The checkpoint.
        path: String,
        /// What the network was built for (`K=4 UAVs`).
        trained: String,
        /// What the scenario has (`K=3`).
        given: String,
        /// How to give a scenario the network can read, when there is a way (`; give --config
        /// with "image_cells": 16`), else empty.
        hint: String,
    },
    /// Two result files give different results for what must be one entry of a report.
    #[error("{first} and {second} both hold {what}, with different results; report them with separate `mmdegat report` calls or remove one")]
    Conflict {
        /// The file found first (inputs in the order given, each in sorted path order).
        first: String,
        /// The file found second.
        second: String,
        /// The entry: method, scenario and seed.
        what: String,
    },
    /// `--resume` was given a config that is not the run's.
    #[error(
        "{dir} holds a run of another config ({diff}); resume it with its own config, or give --force to replace it"
    )]
    OtherConfig {
        /// The run directory.
        dir: String,
        /// The differing fields, `path: recorded A, given B`.
        diff: String,
    },
    /// A name given on the command line is not known.
    #[error("unknown {what} `{name}` (expected one of: {expected})")]
    Unknown {
        /// What kind of name (model, preset, scenario, ...).
        what: &'static str,
        /// The name given.
        name: String,
        /// The accepted names.
        expected: String,
    },
    /// The arguments do not fit together.
    #[error("{0}")]
    Usage(String),
    /// A picture could not be drawn.
    #[error("{path}: cannot draw SVG: {message}")]
    Svg {
        /// The SVG file.
        path: String,
        /// The backend's message.
        message: String,
    },
    /// Nothing to report.
    #[error("no finished runs found under {0}")]
    NoRuns(String),
}

/// Result alias of the experiments layer.
pub type Result<T> = std::result::Result<T, ExpError>;

/// An I/O error about `path`.
pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ExpError + '_ {
    move |source| ExpError::Io { path: path.display().to_string(), source }
}

/// Reads `path` as text.
pub(crate) fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(io_err(path))
}

/// Parses JSON as a `T`. A value of the wrong type and an unknown field are named by their
/// path in the document (`ppo.learning_rate`, `model.cnn.channels[1]`, `scenario`), and serde_json's
/// message ends with the line and column; the message is one line.
pub(crate) fn parse_json<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> std::result::Result<T, String> {
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    let value = serde_path_to_error::deserialize(&mut *de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        // A syntax error has no value to blame, only the line and column.
        let message = if inner.is_data() && path != "." { format!("{path}: {inner}") } else { inner.to_string() };
        message.replace('\n', " ")
    })?;
    // Text after the document is an error, as `serde_json::from_slice` has it.
    de.end().map_err(|e| e.to_string())?;
    Ok(value)
}

/// Parses the JSON file `path` as a `T`, naming `what`, the file and the value to blame in the
/// error.
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &'static str) -> Result<T> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    parse_json(&bytes).map_err(|message| ExpError::Malformed { path: path.display().to_string(), what, message })
}

/// Pretty JSON of `value` with a trailing newline.
pub(crate) fn to_json<T: serde::Serialize>(value: &T) -> Result<String> {
    let mut s = serde_json::to_string_pretty(value).map_err(|e| ExpError::Serialise(e.to_string()))?;
    s.push('\n');
    Ok(s)
}

/// Writes `text` to `path` atomically: a temporary file beside it, then a rename.
pub(crate) fn write_atomic(path: &Path, text: &[u8]) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, text).map_err(io_err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io_err(path))
}

/// A rayon pool of `threads` threads (at least one).
pub fn pool(threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| ExpError::Usage(format!("cannot start {threads} threads: {e}")))
}

/// The SHA-256 of `bytes`, as lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}
