//! The manifest of a finished run or evaluation: how it was produced and the hashes of what it
//! wrote.
//!
//! ```text
//! a finished training run (super::run::train) --> manifest.json: crate version, git commit,
//!     kernel instruction set, threads, the config, the SHA-256 of the checkpoint, the config and
//!     the CSVs, and the checkpoint hashes of checkpoint_hashes.csv
//! an evaluation (super::evaluation::eval) --> the `manifest` field of its eval file: the same
//!     provenance, the episode seeds, the scenario and the evaluated checkpoint's SHA-256
//! manifests --> super::report (which runs there are) and super::verify (what to re-run, and the
//!     hashes to compare)
//! ```

use serde::{Deserialize, Serialize};

use crate::env::ScenarioConfig;
use crate::rl::TrainConfig;

/// The manifest of a finished run or evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// `train` or `eval`.
    pub command: String,
    /// The crate version that wrote it.
    pub crate_version: String,
    /// The commit of the checkout the binary was built in, when there is one.
    pub git_commit: Option<String>,
    /// The instruction-set copy of the kernels that ran (`avx512`, `avx2` or `portable`, see
    /// [`crate::autodiff::kernels::isa`]); absent from manifests written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub isa: Option<String>,
    /// Rayon threads (results do not depend on it).
    pub threads: usize,
    /// The run seed.
    pub seed: u64,
    /// The episode seeds (evaluation) or empty (training draws them from the run seed).
    pub episode_seeds: Vec<u64>,
    /// The full training config (training runs and evaluated checkpoints).
    pub train_config: Option<TrainConfig>,
    /// The evaluated scenario (evaluations).
    pub scenario: Option<ScenarioConfig>,
    /// SHA-256 of each written (or evaluated) file, by name.
    pub sha256: Vec<(String, String)>,
    /// Training runs: the checkpoint's SHA-256 after update u, for each u that
    /// [`super::run::is_hash_point`] picks (ascending), as in `checkpoint_hashes.csv`; empty for
    /// evaluations and for runs written before it was recorded.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub checkpoint_sha256_at: Vec<(u64, String)>,
}

impl Manifest {
    /// The manifest of `command` (`train` or `eval`) run with `threads` threads and run seed
    /// `seed`, with this binary's version, commit and kernels; the caller fills in the rest.
    pub(crate) fn new(command: &str, threads: usize, seed: u64) -> Self {
        Manifest {
            command: command.into(),
            crate_version: env!("CARGO_PKG_VERSION").into(),
            git_commit: git_commit(),
            isa: Some(crate::autodiff::kernels::isa::Isa::current().name().into()),
            threads,
            seed,
            episode_seeds: Vec::new(),
            train_config: None,
            scenario: None,
            sha256: Vec::new(),
            checkpoint_sha256_at: Vec::new(),
        }
    }
}

/// The git commit of the checkout the running binary was built in (`git rev-parse HEAD` in the
/// executable's directory, e.g. `target/release`), if it is one and git is installed; the
/// working directory does not matter.
pub fn git_commit() -> Option<String> {
    let exe = std::env::current_exe().ok()?;
    let dir = exe.parent()?;
    let out = std::process::Command::new("git").arg("-C").arg(dir).args(["rev-parse", "HEAD"]).output().ok()?;
    let s = String::from_utf8(out.stdout).ok()?.trim().to_owned();
    (out.status.success() && !s.is_empty()).then_some(s)
}
