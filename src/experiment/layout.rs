//! The files of a run directory: their names, what marks a directory as holding a run, how an
//! evaluation's file is named, and the lock of the one process writing the directory.
//!
//! ```text
//! config.json      the resolved TrainConfig (written first)
//! metrics.csv      one row per PPO update (losses, diagnostics, mean episode KPIs)
//! episodes.csv     one row per finished training episode (reward parts and KPIs)
//! checkpoint.json  the TrainState: every `checkpoint_every` updates (at the first episode
//!                  boundary at or after each multiple) and at the end, atomically
//! checkpoint_hashes.csv  the SHA-256 the checkpoint has after update u, for every u that ends a
//!                  power-of-two number of episodes and the last update, whatever
//!                  `checkpoint_every` is (see [`super::run`])
//! timing.csv       wall-clock seconds per update (the only file that is not reproducible)
//! curve.svg        accumulated reward per episode (Fig. 3 style), when the run is finished
//! manifest.json    crate version, git commit, kernel instruction set, config, seeds, threads,
//!                  SHA-256 of the checkpoint, the config and the CSVs, and the checkpoint hashes
//!                  of `checkpoint_hashes.csv`, when the run is finished ([`super::manifest`])
//! eval.json        an evaluation ([`super::evaluation`]): a rule-based policy's, or a
//!                  checkpoint's on its own training scenario
//! eval_<scenario>_<hash>.json  a checkpoint's evaluation on another scenario ([`eval_file`])
//! eval_test.json, eval_test_<scenario>_<hash>.json  the same on the test split
//!                  ([`super::split`]), so that both splits' evaluations can lie side by side
//! mmdegat.lock     the lock of the one process writing the run (its pid while it runs)
//! ```
//!
//! A [`RunDir`] is the directory with these rules attached: the training driver
//! ([`super::run`]) and the CSV writers ([`super::run_csv`]) reach every file of a run through
//! it. The CSVs' columns, and how their rows are written and read, are [`super::run_csv`]'s. Any
//! file of [`RUN_FILES`] or any `eval_*.json` in a directory means it holds a run
//! ([`existing_run_file`]). A training run takes the directory's lock (`RunDir::lock`, an OS
//! lock on [`LOCK`]) before it writes anything, then claims the directory (`RunDir::claim`),
//! clearing a previous run only when told to (`--force`).

use std::fmt;
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::env::ScenarioConfig;
use crate::rl::TrainConfig;

use super::split::Split;
use super::{io_err, read_json, write_atomic, ExpError, Result};

/// The resolved config.
pub const CONFIG: &str = "config.json";
/// Per-update metrics.
pub const METRICS: &str = "metrics.csv";
/// Per-episode metrics.
pub const EPISODES: &str = "episodes.csv";
/// The checkpoint.
pub const CHECKPOINT: &str = "checkpoint.json";
/// Wall-clock timings.
pub const TIMING: &str = "timing.csv";
/// The learning curve.
pub const CURVE: &str = "curve.svg";
/// The manifest.
pub const MANIFEST: &str = "manifest.json";
/// An evaluation's results: a rule-based policy's, or a checkpoint's on the scenario it was
/// trained on. A checkpoint evaluated on another scenario writes [`eval_file`]'s
/// `eval_<scenario>_<hash>.json` beside it instead.
pub const EVAL: &str = "eval.json";
/// The checkpoint's SHA-256 after update u, for the updates [`super::run::is_hash_point`] picks.
pub const CHECKPOINT_HASHES: &str = "checkpoint_hashes.csv";

/// The lock file of a run directory. It is not a run file: `--force` never removes it, since a
/// process that opened it before the removal would lock a file no other process can see.
pub const LOCK: &str = "mmdegat.lock";

/// Every file a run may write; any of them in an output directory means it holds a run.
pub const RUN_FILES: [&str; 9] =
    [CONFIG, METRICS, EPISODES, CHECKPOINT, CHECKPOINT_HASHES, TIMING, CURVE, MANIFEST, EVAL];

/// The file an evaluation of `scenario` on `split` writes: [`EVAL`] for a rule-based policy
/// (`trained_on` is `None`) and for a checkpoint on the scenario it was trained on, else
/// `eval_<name>_<hash>.json` with the scenario's [`scenario_name`](super::presets::scenario_name)
/// and [`scenario_hash`](super::presets::scenario_hash); on the test split `eval_test.json` and
/// `eval_test_<name>_<hash>.json`.
pub fn eval_file(scenario: &ScenarioConfig, trained_on: Option<&ScenarioConfig>, split: Split) -> Result<String> {
    match trained_on {
        Some(own) if own != scenario => Ok(format!(
            "{}_{}_{}.json",
            own_eval_file(split).trim_end_matches(".json"),
            super::presets::scenario_name(scenario),
            super::presets::scenario_hash(scenario)?
        )),
        _ => Ok(own_eval_file(split).to_owned()),
    }
}

/// The evaluation file of a rule-based policy, or of a checkpoint on its own scenario, on
/// `split`: [`EVAL`], or `eval_test.json` on the test split.
pub fn own_eval_file(split: Split) -> &'static str {
    match split {
        Split::Test => "eval_test.json",
        Split::Train | Split::Validation => EVAL,
    }
}

/// Whether a file name is an evaluation's: [`EVAL`] or an [`eval_file`] name `eval_*.json`.
pub fn is_eval_file(name: &str) -> bool {
    name == EVAL || name.starts_with("eval_") && name.ends_with(".json")
}

/// The first run file present in `dir`, if any: one of [`RUN_FILES`], else the first (by name)
/// evaluation of a checkpoint on another scenario ([`is_eval_file`]).
pub fn existing_run_file(dir: &Path) -> Option<String> {
    RUN_FILES
        .into_iter()
        .find(|f| dir.join(f).exists())
        .map(str::to_owned)
        .or_else(|| other_evals(dir).into_iter().next())
}

/// The names of the `eval_*.json` files in `dir`, sorted (none when it cannot be read).
fn other_evals(dir: &Path) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n != EVAL && is_eval_file(n))
        .collect();
    names.sort();
    names
}

/// A run directory: its path, and the rules of the files a run keeps in it (their names above,
/// the lock, what counts as an occupied directory). It need not exist until `RunDir::create` makes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// The run directory at `path`.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        RunDir { path: path.into() }
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The path of its file `name` (one of [`RUN_FILES`], an evaluation's, [`LOCK`]).
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Whether it holds the file `name`.
    pub fn has(&self, name: &str) -> bool {
        self.file(name).exists()
    }

    /// The first run file it holds ([`existing_run_file`]).
    pub fn existing_run_file(&self) -> Option<String> {
        existing_run_file(&self.path)
    }

    /// Creates the directory and its parents.
    pub(crate) fn create(&self) -> Result<()> {
        std::fs::create_dir_all(&self.path).map_err(io_err(&self.path))
    }

    /// Takes its lock, held until the returned value drops ([`RunLock`]); the directory must
    /// exist.
    pub(crate) fn lock(&self) -> Result<RunLock> {
        RunLock::acquire(&self.path)
    }

    /// Refuses an occupied directory unless `force`, then clears its run files and the
    /// evaluations of the previous checkpoint on other scenarios. Called under the directory's
    /// lock, so no other process is writing them.
    pub(crate) fn claim(&self, force: bool) -> Result<()> {
        if let Some(file) = self.existing_run_file() {
            if !force {
                return Err(ExpError::Occupied(self.to_string(), file));
            }
            for f in RUN_FILES.into_iter().map(str::to_owned).chain(other_evals(&self.path)) {
                self.remove(&f)?;
            }
        }
        Ok(())
    }

    /// Removes its file `name`, if it holds one.
    pub(crate) fn remove(&self, name: &str) -> Result<()> {
        let p = self.file(name);
        if p.exists() {
            std::fs::remove_file(&p).map_err(io_err(&p))?;
        }
        Ok(())
    }

    /// Writes its file `name` atomically (a temporary file renamed over it).
    pub(crate) fn write(&self, name: &str, bytes: &[u8]) -> Result<()> {
        write_atomic(&self.file(name), bytes)
    }

    /// Appends `text` to its file `name` (a CSV's rows), creating the file when missing.
    pub(crate) fn append(&self, name: &str, text: &str) -> Result<()> {
        let p = self.file(name);
        let mut f = OpenOptions::new().append(true).create(true).open(&p).map_err(io_err(&p))?;
        f.write_all(text.as_bytes()).map_err(io_err(&p))
    }

    /// The bytes of its file `name`.
    pub(crate) fn read(&self, name: &str) -> Result<Vec<u8>> {
        let p = self.file(name);
        std::fs::read(&p).map_err(io_err(&p))
    }

    /// The config its `config.json` records, if it holds one.
    pub(crate) fn recorded_config(&self) -> Result<Option<TrainConfig>> {
        let p = self.file(CONFIG);
        if p.exists() {
            Ok(Some(read_json(&p, "run config")?))
        } else {
            Ok(None)
        }
    }
}

impl fmt::Display for RunDir {
    /// The path, as errors and progress lines name the run.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.path.display())
    }
}

/// The exclusive lock on a run directory, held until dropped.
///
/// It is an OS lock on [`LOCK`] (`flock` on Unix), so it is released when the process ends,
/// however it ends: a killed run leaves no stale lock. The pid written into the file only tells
/// a refused process who holds it.
#[derive(Debug)]
pub(crate) struct RunLock {
    file: std::fs::File,
}

impl RunLock {
    /// Takes the lock of `dir` (which must exist), or fails at once naming the holder.
    fn acquire(dir: &Path) -> Result<Self> {
        let path = dir.join(LOCK);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io_err(&path))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let pid = std::fs::read_to_string(&path).ok().and_then(|s| s.trim().parse().ok());
                return Err(ExpError::Busy { dir: dir.display().to_string(), pid });
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io_err(&path)(e)),
        }
        file.set_len(0).map_err(io_err(&path))?;
        file.write_all(format!("{}\n", std::process::id()).as_bytes()).map_err(io_err(&path))?;
        Ok(RunLock { file })
    }
}

impl Drop for RunLock {
    /// Empties the file before the lock goes with it, so that a finished run directory holds the
    /// same bytes whichever process wrote it. Best effort: a stale pid only misnames a holder.
    fn drop(&mut self) {
        let _ = self.file.set_len(0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_on_another_scenario_writes_a_file_named_by_it() {
        let own = ScenarioConfig::default();
        let low = ScenarioConfig { uav_altitude_m: 60.0, ..own.clone() };
        let v = Split::Validation;
        assert_eq!(eval_file(&low, None, v).unwrap(), EVAL, "a rule-based policy");
        assert_eq!(eval_file(&own, Some(&own), v).unwrap(), EVAL, "a checkpoint on its own scenario");
        assert_eq!(eval_file(&own, Some(&own), Split::Test).unwrap(), "eval_test.json");
        let other = eval_file(&low, Some(&own), v).unwrap();
        let other_test = eval_file(&low, Some(&own), Split::Test).unwrap();
        assert_eq!(other_test, other.replacen("eval_", "eval_test_", 1));
        let hash = other.strip_prefix("eval_k4n100_").and_then(|h| h.strip_suffix(".json")).unwrap_or_default();
        assert!(hash.len() == 8 && hash.chars().all(|c| c.is_ascii_hexdigit()), "{other}");
        assert_ne!(other, eval_file(&own, Some(&low), v).unwrap(), "each scenario its own file");
        for name in [EVAL, other.as_str(), "eval_test.json", other_test.as_str()] {
            assert!(is_eval_file(name), "{name}");
        }
        for name in ["eval.json.tmp", "eval_k4n100_0011aabb.json.tmp", "evaluation.json", "manifest.json"] {
            assert!(!is_eval_file(name), "{name}");
        }
        // Such a file occupies a directory as any run file does, so `train --force` clears it.
        let dir = std::env::temp_dir().join(format!("mmdegat-eval-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(existing_run_file(&dir), None);
        std::fs::write(dir.join(&other), "{}").unwrap();
        assert_eq!(existing_run_file(&dir), Some(other.clone()));
        RunDir::new(&dir).claim(true).unwrap();
        assert!(!dir.join(&other).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
