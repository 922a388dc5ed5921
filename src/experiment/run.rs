//! The train and eval runners and the files of a run directory.
//!
//! A training run directory holds:
//!
//! ```text
//! config.json      the resolved TrainConfig (written first)
//! metrics.csv      one row per PPO update (losses, diagnostics, mean episode KPIs)
//! episodes.csv     one row per finished training episode (reward parts and KPIs)
//! checkpoint.json  the TrainState: every `checkpoint_every` updates (at the first episode
//!                  boundary at or after each multiple) and at the end, atomically
//! checkpoint_hashes.csv  the SHA-256 the checkpoint has after update u, for every u that ends a
//!                  power-of-two number of episodes and the last update, whatever
//!                  `checkpoint_every` is (see below)
//! timing.csv       wall-clock seconds per update (the only file that is not reproducible)
//! curve.svg        accumulated reward per episode (Fig. 3 style), when the run is finished
//! manifest.json    crate version, git commit, kernel instruction set, config, seeds, threads,
//!                  SHA-256 of the checkpoint, the config and the CSVs, and the checkpoint hashes
//!                  of `checkpoint_hashes.csv`, when the run is finished
//! mmdegat.lock     the lock of the one process writing the run (its pid while it runs)
//! ```
//!
//! The checkpoint hashes at fixed update counts let `mmdegat verify --max-updates N` check a long
//! run by re-running only its first updates: the checkpoint a run stopped after update u writes
//! must hash to what the full run recorded at u. A checkpoint holds no half-run episode, so the
//! points, the cadence and `--max-updates` all fall on episode boundaries (every update is one when
//! `rollout_steps` is the whole episode, the default). Powers of two make the points independent of
//! every flag (checkpoint cadence, interruptions) and cost one serialisation each, about
//! log2(updates) in all, while leaving a point within a factor of two of any prefix.
//!
//! `--resume` restores the checkpoint, cuts every CSV back to the checkpoint's update count (rows
//! written after the last checkpoint are replayed), and continues: the final files are the
//! bytes an uninterrupted run writes. The checkpoint is checked in full against its config, and
//! the CSVs are read, before any file of the run changes, so a checkpoint that does not fit
//! leaves the directory as it was; a fresh run likewise validates its config before `--force`
//! clears the previous run. A config given with `--resume` must be the recorded one
//! ([`Existing::Resume`]). With no checkpoint yet (no directory, an empty one, or the files of a
//! run stopped before its first checkpoint) `--resume` starts the run fresh, so one command line
//! both starts a job and continues it: what a requeued Slurm job needs.
//!
//! `--resume` with another `episodes` changes the run's length ([`Trainer::set_episodes`]),
//! refused when the log-std schedule or learning-rate annealing spans the run. The checkpoint,
//! `config.json`, `metrics.csv`, `episodes.csv` and the curve are then the bytes of a run of the
//! new length from the start. `checkpoint_hashes.csv` is not: its hashes of the checkpoints
//! before the change are of checkpoints that recorded the old length, so they are dropped, and
//! the file (and the manifest's list) starts after the change; `verify` compares the hashes a
//! run recorded.
//!
//! SIGINT and SIGTERM ([`super::interrupt`]) stop a run at the next update that ends on an
//! episode boundary; it is left as a `--max-updates` stop leaves it, ready for `--resume`.
//!
//! Progress goes to stderr: indicatif's bar on a terminal; without one (nohup, Slurm, a pipe),
//! where the bar draws nothing, a plain line after every tenth of the run's updates, after its
//! last, and after any update that ends 30 s or more after the previous line, giving the update,
//! the episode, the mean reward of the episodes since the last line and the env steps per second.
//!
//! One process writes a run directory at a time: it holds an exclusive OS lock on
//! `mmdegat.lock` for the whole run, and another process is refused with the holder's pid.
//! The OS releases the lock when its holder ends, however it ends, so a killed run never blocks
//! its `--resume`. An evaluation writes its own manifest, the per-episode KPIs and their
//! summaries into its output directory: `eval.json` for a rule-based policy and for a checkpoint
//! on its own training scenario (what `reproduce` and `verify` use), and
//! `eval_<scenario>_<hash>.json` ([`eval_file`]) for a checkpoint on another scenario, so that
//! evaluations of one checkpoint on several scenarios lie side by side. Before anything runs,
//! a checkpoint is refused on a scenario whose observations its network cannot read (another K,
//! another image size), with one line naming both.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::env::kpi::Kpis;
use crate::env::{Env, Greedy, Patrol, Policy, RandomPolicy, ScenarioConfig};
use crate::rl::{ActionMode, LearnedPolicy, TrainConfig, TrainState, Trainer, UpdateReport};

use super::interrupt::{self, StopSignal};
use super::stats::Summary;
use super::{io_err, parse_json, read_json, read_text, sha256_hex, to_json, write_atomic, ExpError, Result};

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
/// The checkpoint's SHA-256 after update u, for the updates [`is_hash_point`] picks.
pub const CHECKPOINT_HASHES: &str = "checkpoint_hashes.csv";

/// The lock file of a run directory. It is not a run file: `--force` never removes it, since a
/// process that opened it before the removal would lock a file no other process can see.
pub const LOCK: &str = "mmdegat.lock";

/// Every file a run may write; any of them in an output directory means it holds a run.
pub const RUN_FILES: [&str; 9] =
    [CONFIG, METRICS, EPISODES, CHECKPOINT, CHECKPOINT_HASHES, TIMING, CURVE, MANIFEST, EVAL];

const METRICS_HEADER: &str = "update,env_steps,learning_rate,policy_loss,value_loss,entropy,approx_kl,clip_fraction,\
grad_norm,explained_variance,gate_graph,gate_image,epochs_run,episodes,mean_reward,mean_fairness,mean_efficiency_norm,\
mean_composite";
const EPISODES_HEADER: &str = "update,actor,episode,seed,reward,reward_efficiency,reward_fairness,penalty,\
efficiency_bit_per_j,efficiency_norm,fairness,composite";
const TIMING_HEADER: &str = "update,inference_s,env_s,update_s,total_s";
const CHECKPOINT_HASHES_HEADER: &str = "update,checkpoint_sha256";

/// Whether the checkpoint's hash after `update` (of `total`, `per_episode` updates to an episode)
/// is recorded: after every power-of-two number of episodes per actor, and after the last update.
/// A checkpoint exists only on an episode boundary, so with one update per episode (the default
/// `rollout_steps`) these are the powers of two of the update count.
pub fn is_hash_point(update: u64, total: u64, per_episode: u64) -> bool {
    update.is_multiple_of(per_episode) && ((update / per_episode).is_power_of_two() || update == total)
}

/// What a training job does with a run already in its directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Existing {
    /// Refuse a directory that holds a run (a plain `train`).
    Refuse,
    /// Clear a previous run first (`--force`).
    Replace,
    /// Continue the run in the directory (`--resume`; see [`train`]). The recorded config is the
    /// checkpoint's, or, before the first checkpoint, `config.json`'s.
    Resume {
        /// The recorded config must equal the job's `config` (apart from `episodes` when
        /// `episodes` is given): the command line named a config, and a different one is refused.
        check_config: bool,
        /// Continue to this many episodes per actor instead of the recorded number
        /// ([`Trainer::set_episodes`]: refused when a schedule depends on the run's length).
        episodes: Option<usize>,
    },
}

/// How to run one training job.
#[derive(Debug, Clone)]
pub struct TrainJob {
    /// The config of a fresh run. With [`Existing::Resume`] it is used when the directory
    /// records no run yet, and checked against the recorded config when `check_config`.
    pub config: TrainConfig,
    /// What to do with a run already in `out`.
    pub existing: Existing,
    /// The run directory.
    pub out: PathBuf,
    /// Rayon threads.
    pub threads: usize,
    /// Write the checkpoint every this many updates, at the next episode boundary (and at the end).
    pub checkpoint_every: u64,
    /// Stop after this many updates in this invocation, or at the next episode boundary after them
    /// (checkpoint written; resume later).
    pub max_updates: Option<u64>,
    /// Report progress on stderr: a progress bar on a terminal, plain lines otherwise (see the
    /// module docs).
    pub progress: bool,
    /// A line printed on stderr (with `progress`) when the job starts a run from scratch:
    /// `train`'s account of where each config value came from.
    pub start_note: Option<String>,
}

/// What a training invocation did.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOutcome {
    /// Updates done in total.
    pub updates: u64,
    /// Updates the run takes.
    pub total_updates: u64,
    /// Whether the run finished (manifest written).
    pub finished: bool,
    /// The signal that stopped the run early, if one did ([`super::interrupt`]); the
    /// checkpoint and CSVs are written as for a `max_updates` stop.
    pub interrupted: Option<StopSignal>,
    /// Environment steps per wall-clock second in this invocation.
    pub steps_per_s: f64,
}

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
    /// [`crate::autodiff::isa`]); absent from manifests written before it was recorded.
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
    /// Training runs: the checkpoint's SHA-256 after update u, for each u that [`is_hash_point`]
    /// picks (ascending), as in `checkpoint_hashes.csv`; empty for evaluations and for runs
    /// written before it was recorded.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub checkpoint_sha256_at: Vec<(u64, String)>,
}

impl Manifest {
    fn new(command: &str, threads: usize, seed: u64) -> Self {
        Manifest {
            command: command.into(),
            crate_version: env!("CARGO_PKG_VERSION").into(),
            git_commit: git_commit(),
            isa: Some(crate::autodiff::isa::Isa::current().name().into()),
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

/// Refuses an occupied `dir` unless `force`, then clears the run files. Called under the
/// directory's lock, so no other process is writing them.
fn claim_dir(dir: &Path, force: bool) -> Result<()> {
    if let Some(file) = existing_run_file(dir) {
        if !force {
            return Err(ExpError::Occupied(dir.display().to_string(), file));
        }
        // The evaluations of the previous checkpoint on other scenarios go with it.
        for f in RUN_FILES.into_iter().map(str::to_owned).chain(other_evals(dir)) {
            let p = dir.join(f);
            if p.exists() {
                std::fs::remove_file(&p).map_err(io_err(&p))?;
            }
        }
    }
    Ok(())
}

/// The exclusive lock on a run directory, held until dropped.
///
/// It is an OS lock on [`LOCK`] (`flock` on Unix), so it is released when the process ends,
/// however it ends: a killed run leaves no stale lock. The pid written into the file only tells
/// a refused process who holds it.
#[derive(Debug)]
struct RunLock {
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

/// A rayon pool of `threads` threads.
pub fn pool(threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| ExpError::Usage(format!("cannot start {threads} threads: {e}")))
}

/// `header` and the rows of `text` (after its header line) whose first column, the update, is at
/// most `update`; `path` names the file in the error about a row without an update number. A
/// last row without its newline is dropped: a killed writer can leave one torn anywhere, even
/// within its update number.
pub fn csv_rows_up_to(text: &str, header: &str, update: u64, path: &Path) -> Result<String> {
    let mut out = format!("{header}\n");
    let whole_rows = text.split_inclusive('\n').filter_map(|l| l.strip_suffix('\n'));
    for line in whole_rows.skip(1) {
        let u = line.split(',').next().and_then(|f| f.parse::<u64>().ok());
        match u {
            Some(u) if u <= update => {
                out.push_str(line);
                out.push('\n');
            }
            Some(_) => {}
            None => {
                return Err(ExpError::Malformed {
                    path: path.display().to_string(),
                    what: "run CSV",
                    message: format!("row `{line}` has no update number"),
                })
            }
        }
    }
    Ok(out)
}

/// The header and the rows of the CSV `path` (empty when it is missing) whose first column, the
/// update, is at most `update` ([`csv_rows_up_to`], torn last row dropped); nothing is written.
fn truncated_csv(path: &Path, header: &str, update: u64) -> Result<String> {
    let text = if path.exists() { read_text(path)? } else { String::new() };
    csv_rows_up_to(&text, header, update, path)
}

/// The rows of `checkpoint_hashes.csv` as (update, hash) pairs.
fn read_checkpoint_hashes(path: &Path) -> Result<Vec<(u64, String)>> {
    let text = read_text(path)?;
    text.lines()
        .skip(1)
        .map(|line| match line.split_once(',').and_then(|(u, h)| Some((u.parse::<u64>().ok()?, h))) {
            Some((u, h)) if h.len() == 64 => Ok((u, h.to_owned())),
            _ => Err(ExpError::Malformed {
                path: path.display().to_string(),
                what: "checkpoint hashes",
                message: format!("row `{line}` is not `update,sha256`"),
            }),
        })
        .collect()
}

fn append(path: &Path, text: &str) -> Result<()> {
    let mut f = OpenOptions::new().append(true).create(true).open(path).map_err(io_err(path))?;
    f.write_all(text.as_bytes()).map_err(io_err(path))
}

fn opt(v: Option<f64>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

/// The metrics row of one update.
fn metrics_row(r: &UpdateReport) -> String {
    let n = r.episodes.len();
    let mean = |f: &dyn Fn(&crate::rl::rollout::EpisodeReport) -> f64| {
        (n > 0).then(|| r.episodes.iter().map(f).sum::<f64>() / n as f64)
    };
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
        r.update,
        r.env_steps,
        r.learning_rate,
        r.policy_loss,
        r.value_loss,
        r.entropy,
        r.approx_kl,
        r.clip_fraction,
        r.grad_norm,
        r.explained_variance,
        opt(r.gate.map(|g| g[0])),
        opt(r.gate.map(|g| g[1])),
        r.epochs_run,
        n,
        opt(mean(&|e| e.reward)),
        opt(mean(&|e| e.kpis.fairness)),
        opt(mean(&|e| e.kpis.efficiency_norm)),
        opt(mean(&|e| e.kpis.composite)),
    )
}

/// The episode rows of one update.
fn episode_rows(r: &UpdateReport) -> String {
    r.episodes
        .iter()
        .map(|e| {
            format!(
                "{},{},{},{},{},{},{},{},{},{},{},{}\n",
                r.update,
                e.actor,
                e.episode,
                e.seed,
                e.reward,
                e.reward_efficiency,
                e.reward_fairness,
                e.penalty,
                e.kpis.efficiency_bit_per_j,
                e.kpis.efficiency_norm,
                e.kpis.fairness,
                e.kpis.composite
            )
        })
        .collect()
}

/// The bytes `checkpoint.json` holds for the trainer's present state.
fn checkpoint_json(trainer: &Trainer) -> Result<String> {
    let state = trainer.state()?;
    serde_json::to_string(&state).map_err(|e| ExpError::Serialise(format!("checkpoint: {e}")))
}

fn write_checkpoint(trainer: &Trainer, dir: &Path) -> Result<()> {
    write_atomic(&dir.join(CHECKPOINT), checkpoint_json(trainer)?.as_bytes())
}

/// A training checkpoint, read and restored.
#[derive(Debug)]
pub struct LoadedCheckpoint {
    /// The run's config.
    pub config: TrainConfig,
    /// The file's bytes, to hash or to compare.
    pub bytes: Vec<u8>,
    /// The run, restored and checked in full ([`Trainer::resume`]).
    pub trainer: Trainer,
}

/// Reads the training checkpoint `path` and restores its run; every error names the file (and
/// the value to blame, for one that does not parse). Nothing is written.
pub fn load_checkpoint(path: &Path) -> Result<LoadedCheckpoint> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let state: TrainState = parse_json(&bytes).map_err(|message| ExpError::Malformed {
        path: path.display().to_string(),
        what: "checkpoint",
        message,
    })?;
    let config = state.config.clone();
    let trainer =
        Trainer::resume(state).map_err(|source| ExpError::Checkpoint { path: path.display().to_string(), source })?;
    Ok(LoadedCheckpoint { config, bytes, trainer })
}

/// The CSVs of the run in `dir`, each with its contents cut back to `update`; nothing is written.
fn cut_csvs(dir: &Path, update: u64) -> Result<Vec<(PathBuf, String)>> {
    [
        (METRICS, METRICS_HEADER),
        (EPISODES, EPISODES_HEADER),
        (TIMING, TIMING_HEADER),
        (CHECKPOINT_HASHES, CHECKPOINT_HASHES_HEADER),
    ]
    .into_iter()
    .map(|(f, header)| {
        let p = dir.join(f);
        truncated_csv(&p, header, update).map(|text| (p, text))
    })
    .collect()
}

/// The CSVs and the config file of the run `trainer` resumes in `dir`, as they must be before it
/// continues: each CSV cut back to the checkpoint's update and `config.json` when its bytes are
/// not the config's. Nothing is written.
///
/// When the run's length changed (`config.json` records another `episodes` than the trainer
/// runs), every checkpoint hash recorded so far is dropped: those were the hashes of checkpoints
/// that recorded the old length, which no run of the new length writes. Returns the files and
/// whether the length changed.
fn resumed_files(dir: &Path, trainer: &Trainer) -> Result<(Vec<(PathBuf, String)>, bool)> {
    let path = dir.join(CONFIG);
    let recorded: Option<TrainConfig> = if path.exists() { Some(read_json(&path, "run config")?) } else { None };
    let changed = recorded.is_some_and(|c| c.episodes != trainer.config().episodes);
    let mut files = cut_csvs(dir, trainer.updates_done())?;
    if changed {
        for (p, text) in &mut files {
            if p.ends_with(CHECKPOINT_HASHES) {
                *text = format!("{CHECKPOINT_HASHES_HEADER}\n");
            }
        }
    }
    let config = to_json(trainer.config())?;
    if std::fs::read(&path).ok().as_deref() != Some(config.as_bytes()) {
        // Last, so that an interrupted write leaves `config.json` telling the length change.
        files.push((path, config));
    }
    Ok((files, changed))
}

/// The fields in which `given` differs from `recorded`, as `path: recorded A, given B`.
fn config_diff(recorded: &TrainConfig, given: &TrainConfig) -> Vec<String> {
    fn short(v: &serde_json::Value) -> String {
        let s = v.to_string();
        if s.chars().count() > 40 {
            format!("{}...", s.chars().take(40).collect::<String>())
        } else {
            s
        }
    }
    fn walk(path: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
        use serde_json::Value;
        match (a, b) {
            (Value::Object(x), Value::Object(y)) => {
                for key in x.keys().chain(y.keys().filter(|k| !x.contains_key(*k))) {
                    let sub = if path.is_empty() { key.clone() } else { format!("{path}.{key}") };
                    walk(&sub, x.get(key).unwrap_or(&Value::Null), y.get(key).unwrap_or(&Value::Null), out);
                }
            }
            _ if a != b => out.push(format!("{path}: recorded {}, given {}", short(a), short(b))),
            _ => {}
        }
    }
    let mut out = Vec::new();
    match (serde_json::to_value(recorded), serde_json::to_value(given)) {
        (Ok(a), Ok(b)) => walk("", &a, &b, &mut out),
        // A config always serialises; should one not, the two are not known to be equal.
        _ => out.push("the configs could not be compared".into()),
    }
    out
}

/// The config a resumed run continues with: the recorded one, with `episodes` if given. With
/// `check_config`, `given` must equal the recorded config (`episodes` aside when `episodes` is
/// given); a difference is refused, naming the fields.
fn resumed_config(
    dir: &Path,
    recorded: &TrainConfig,
    given: &TrainConfig,
    check_config: bool,
    episodes: Option<usize>,
) -> Result<TrainConfig> {
    if check_config {
        let expected =
            TrainConfig { episodes: episodes.map_or(given.episodes, |_| recorded.episodes), ..given.clone() };
        let diff = config_diff(recorded, &expected);
        if !diff.is_empty() {
            let more = if diff.len() > 3 { format!("; and {} more", diff.len() - 3) } else { String::new() };
            return Err(ExpError::OtherConfig {
                dir: dir.display().to_string(),
                diff: diff[..diff.len().min(3)].join("; ") + &more,
            });
        }
    }
    Ok(TrainConfig { episodes: episodes.unwrap_or(recorded.episodes), ..recorded.clone() })
}

/// Reads and checks the checkpoint of the run in `dir` and restores it with the config the
/// resume asks for ([`resumed_config`], [`Trainer::set_episodes`]); returns the trainer and
/// the file's bytes. Nothing is written.
fn open_checkpoint(
    dir: &Path,
    given: &TrainConfig,
    check_config: bool,
    episodes: Option<usize>,
) -> Result<(Trainer, Vec<u8>)> {
    let c = load_checkpoint(&dir.join(CHECKPOINT))?;
    let config = resumed_config(dir, &c.config, given, check_config, episodes)?;
    let mut trainer = c.trainer;
    trainer.set_episodes(config.episodes).map_err(|e| ExpError::Usage(format!("{}: {e}", dir.display())))?;
    Ok((trainer, c.bytes))
}

/// Opens the run in `dir` for `--resume`: checks everything, takes the lock, then cuts the CSVs
/// back, rewrites `config.json` if the run's length changed, and removes the finished run's
/// curve and manifest.
fn resume_run(
    dir: &Path,
    given: &TrainConfig,
    check_config: bool,
    episodes: Option<usize>,
) -> Result<(Trainer, RunLock)> {
    let path = dir.join(CHECKPOINT);
    // Checked before the lock is taken, so a checkpoint that does not fit changes no file at all.
    let (trainer, bytes) = open_checkpoint(dir, given, check_config, episodes)?;
    resumed_files(dir, &trainer)?;
    let lock = RunLock::acquire(dir)?;
    // Another process may have written the run between the check and the lock: then check the
    // checkpoint as it is now. The CSVs are read again in any case, under the lock.
    let unchanged = std::fs::read(&path).is_ok_and(|b| b == bytes);
    let trainer = if unchanged { trainer } else { open_checkpoint(dir, given, check_config, episodes)?.0 };
    let (files, length_changed) = resumed_files(dir, &trainer)?;
    if length_changed {
        // The checkpoint first, then the CSVs, then `config.json`: until that last write, a
        // resume that finds the checkpoint's length differ from `config.json`'s redoes this.
        write_checkpoint(&trainer, dir)?;
    }
    for (p, text) in files {
        write_atomic(&p, text.as_bytes())?;
    }
    for f in [CURVE, MANIFEST] {
        let p = dir.join(f);
        if p.exists() {
            std::fs::remove_file(&p).map_err(io_err(&p))?;
        }
    }
    Ok((trainer, lock))
}

/// The files a run writes before its first checkpoint: all a `--resume` without a checkpoint
/// may find, and replace.
const BEFORE_CHECKPOINT: [&str; 5] = [CONFIG, METRICS, EPISODES, TIMING, CHECKPOINT_HASHES];

/// The config `--resume` starts from when `dir` has no checkpoint: the one in `config.json`
/// (the leftover of a run stopped before its first checkpoint, [`resumed_config`]) or else
/// `given`.
fn start_config(dir: &Path, given: &TrainConfig, check_config: bool, episodes: Option<usize>) -> Result<TrainConfig> {
    let path = dir.join(CONFIG);
    if !path.exists() {
        return Ok(given.clone());
    }
    let recorded: TrainConfig = read_json(&path, "run config")?;
    resumed_config(dir, &recorded, given, check_config, episodes)
}

/// Opens `dir` for `--resume`: the run in it continues from its checkpoint ([`resume_run`]);
/// with no checkpoint yet (no directory, an empty one, or one a run left before its first
/// checkpoint, every row of which a resume would replay) a fresh run starts, and says so.
/// Returns whether it started fresh.
fn resume_or_start(
    dir: &Path,
    given: &TrainConfig,
    check_config: bool,
    episodes: Option<usize>,
) -> Result<(Trainer, RunLock, bool)> {
    let resume = || resume_run(dir, given, check_config, episodes).map(|(t, lock)| (t, lock, false));
    if dir.join(CHECKPOINT).exists() {
        return resume();
    }
    // Validated before anything is created.
    let config = start_config(dir, given, check_config, episodes)?;
    let trainer = Trainer::new(config.clone())?;
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let lock = RunLock::acquire(dir)?;
    // Under the lock, as things are now: another process may have started the run meanwhile.
    if dir.join(CHECKPOINT).exists() {
        drop(lock);
        return resume();
    }
    let now = start_config(dir, given, check_config, episodes)?;
    let trainer = if now == config { trainer } else { Trainer::new(now.clone())? };
    if let Some(file) = RUN_FILES.into_iter().find(|f| !BEFORE_CHECKPOINT.contains(f) && dir.join(f).exists()) {
        return Err(ExpError::Occupied(dir.display().to_string(), format!("{file} but no {CHECKPOINT}")));
    }
    eprintln!("{}: no checkpoint to resume yet, starting a fresh run", dir.display());
    claim_dir(dir, true)?;
    write_fresh_files(dir, &now)?;
    Ok((trainer, lock, true))
}

/// Opens `dir` for a fresh run of `config`: validates the config, takes the lock, and only then
/// clears a previous run (with `force`) and writes the config and the CSV headers.
fn fresh_run(dir: &Path, config: &TrainConfig, force: bool) -> Result<(Trainer, RunLock)> {
    let trainer = Trainer::new(config.clone())?;
    // Refused before anything is created; checked again under the lock.
    if let (Some(file), false) = (existing_run_file(dir), force) {
        return Err(ExpError::Occupied(dir.display().to_string(), file));
    }
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let lock = RunLock::acquire(dir)?;
    claim_dir(dir, force)?;
    write_fresh_files(dir, config)?;
    Ok((trainer, lock))
}

/// Writes a fresh run's `config.json` and the CSVs' headers.
fn write_fresh_files(dir: &Path, config: &TrainConfig) -> Result<()> {
    write_atomic(&dir.join(CONFIG), to_json(config)?.as_bytes())?;
    write_atomic(&dir.join(METRICS), format!("{METRICS_HEADER}\n").as_bytes())?;
    write_atomic(&dir.join(EPISODES), format!("{EPISODES_HEADER}\n").as_bytes())?;
    write_atomic(&dir.join(TIMING), format!("{TIMING_HEADER}\n").as_bytes())?;
    write_atomic(&dir.join(CHECKPOINT_HASHES), format!("{CHECKPOINT_HASHES_HEADER}\n").as_bytes())
}

/// Seconds after which a plain progress line is printed even between tenths of the run.
const PROGRESS_LINE_S: u64 = 30;

/// A run's progress on stderr.
enum Progress {
    /// `--quiet`.
    Hidden,
    /// A terminal: indicatif's bar.
    Bar(ProgressBar),
    /// No terminal (nohup, Slurm, a pipe), where a bar draws nothing: one plain line after every
    /// tenth of the run's updates (`ceil(total / 10)`), after its last update, and after any
    /// update that ends [`PROGRESS_LINE_S`] or more after the previous line.
    Lines(ProgressLines),
}

/// The state of [`Progress::Lines`].
struct ProgressLines {
    dir: String,
    total: u64,
    every: u64,
    episodes: usize,
    last_line: Instant,
    /// Rewards of the episodes finished since the previous line.
    rewards: Vec<f64>,
}

impl Progress {
    fn new(show: bool, dir: &Path, trainer: &Trainer) -> Self {
        use std::io::IsTerminal;
        let total = trainer.total_updates();
        if !show {
            return Progress::Hidden;
        }
        if !std::io::stderr().is_terminal() {
            return Progress::Lines(ProgressLines {
                dir: dir.display().to_string(),
                total,
                every: total.div_ceil(10).max(1),
                episodes: trainer.config().episodes,
                last_line: Instant::now(),
                rewards: Vec::new(),
            });
        }
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
        let style = ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} updates, ETA {eta} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
        bar.set_style(style);
        bar.set_position(trainer.updates_done());
        Progress::Bar(bar)
    }

    /// Reports update `r`, after which the run steps at `rate` env steps/s.
    fn update(&mut self, r: &UpdateReport, rate: f64) {
        match self {
            Progress::Hidden => {}
            Progress::Bar(bar) => {
                bar.set_position(r.update);
                if let Some(e) = r.episodes.last() {
                    bar.set_message(format!(
                        "episode {} reward {:.2} F {:.3} E {:.3} C {:.3} {rate:.0} steps/s",
                        e.episode + 1,
                        e.reward,
                        e.kpis.fairness,
                        e.kpis.efficiency_norm,
                        e.kpis.composite,
                    ));
                }
            }
            Progress::Lines(p) => {
                p.rewards.extend(r.episodes.iter().map(|e| e.reward));
                let due = r.update.is_multiple_of(p.every)
                    || r.update == p.total
                    || p.last_line.elapsed().as_secs() >= PROGRESS_LINE_S;
                if due {
                    let reward = match p.rewards.len() {
                        0 => "no episode finished".to_owned(),
                        n => format!("mean reward {:.2} over {n} episodes", p.rewards.iter().sum::<f64>() / n as f64),
                    };
                    // Every actor runs its episodes in step: the episodes done per actor.
                    let episode = r.update * p.episodes as u64 / p.total.max(1);
                    eprintln!(
                        "{}: update {}/{} ({}%), episode {episode}/{} per actor, {reward}, {rate:.0} env steps/s",
                        p.dir,
                        r.update,
                        p.total,
                        r.update * 100 / p.total.max(1),
                        p.episodes
                    );
                    p.rewards.clear();
                    p.last_line = Instant::now();
                }
            }
        }
    }

    fn finish(self) {
        if let Progress::Bar(bar) = self {
            bar.finish_and_clear();
        }
    }
}

/// Runs (or resumes) one training job and writes its run directory.
///
/// With [`Existing::Resume`], the run in `out` continues from its checkpoint, bit-identical to
/// an uninterrupted run (see the module docs); with no checkpoint yet it starts fresh. A
/// different `episodes` changes the run's length ([`Trainer::set_episodes`]): the files are then
/// those of a run of that length from the start.
///
/// A stop signal ([`super::interrupt`]) ends the loop at the first update boundary that is also
/// an episode boundary (where a checkpoint can be taken; every update is one when a rollout is
/// a whole episode), and the run is left exactly as a `max_updates` stop leaves it.
pub fn train(job: &TrainJob) -> Result<TrainOutcome> {
    let dir = &job.out;
    // The lock is held to the end of this function, over every write of the run.
    let (mut trainer, _lock, fresh) = match job.existing {
        Existing::Refuse => fresh_run(dir, &job.config, false).map(|(t, l)| (t, l, true))?,
        Existing::Replace => fresh_run(dir, &job.config, true).map(|(t, l)| (t, l, true))?,
        Existing::Resume { check_config, episodes } => resume_or_start(dir, &job.config, check_config, episodes)?,
    };
    if let (true, true, Some(note)) = (fresh, job.progress, &job.start_note) {
        eprintln!("{}: {note}", dir.display());
    }
    let pool = pool(job.threads)?;
    let total = trainer.total_updates();
    let mut progress = Progress::new(job.progress, dir, &trainer);
    let start = Instant::now();
    let first_steps = trainer.env_steps();
    let mut steps = first_steps;
    let mut done_here = 0;
    // A checkpoint can only be taken between episodes, so the cadence, `--max-updates` and a
    // stop signal are met at the first episode boundary at or after their update count.
    let per_episode = trainer.updates_per_episode();
    let mut last_checkpoint = trainer.updates_done();
    let every = job.checkpoint_every.max(1);
    let mut interrupted = None;
    pool.install(|| -> Result<()> {
        loop {
            let boundary = trainer.on_episode_boundary();
            let stop_here = job.max_updates.is_some_and(|m| done_here >= m) && boundary;
            if trainer.is_done() || stop_here {
                break;
            }
            if let Some(signal) = interrupt::pending().filter(|_| boundary) {
                interrupted = Some(signal);
                break;
            }
            let r = trainer.update()?;
            done_here += 1;
            steps = r.env_steps;
            append(&dir.join(METRICS), &metrics_row(&r))?;
            append(&dir.join(EPISODES), &episode_rows(&r))?;
            let t = trainer.last_timing();
            let timing = format!("{},{},{},{},{}\n", r.update, t.inference_s, t.env_s, t.update_s, t.total());
            append(&dir.join(TIMING), &timing)?;
            let cadence = trainer.on_episode_boundary() && r.update / every > last_checkpoint / every;
            let point = is_hash_point(r.update, total, per_episode);
            if cadence || point {
                let json = checkpoint_json(&trainer)?;
                // The hash row goes first: a crash before the checkpoint is written leaves a row
                // past the last checkpoint, which `--resume` cuts and replays like the CSVs'.
                if point {
                    append(&dir.join(CHECKPOINT_HASHES), &format!("{},{}\n", r.update, sha256_hex(json.as_bytes())))?;
                }
                if cadence {
                    write_atomic(&dir.join(CHECKPOINT), json.as_bytes())?;
                    last_checkpoint = r.update;
                }
            }
            let rate = (steps - first_steps) as f64 / start.elapsed().as_secs_f64().max(1e-9);
            progress.update(&r, rate);
        }
        Ok(())
    })?;
    progress.finish();
    write_checkpoint(&trainer, dir)?;
    let finished = trainer.is_done();
    if finished {
        let curves = super::report::read_episode_curve(&dir.join(EPISODES))?;
        let config = trainer.config();
        let title = format!(
            "{} training on {}, seed {}",
            config.model.kind,
            super::presets::scenario_label(&config.scenario)?,
            config.seed
        );
        super::plot::run_curve(&curves, &dir.join(CURVE), &title)?;
        let mut m = Manifest::new("train", job.threads, trainer.config().seed);
        m.train_config = Some(trainer.config().clone());
        for f in [CHECKPOINT, CONFIG, METRICS, EPISODES, CHECKPOINT_HASHES] {
            let bytes = std::fs::read(dir.join(f)).map_err(io_err(&dir.join(f)))?;
            m.sha256.push((f.into(), sha256_hex(&bytes)));
        }
        m.checkpoint_sha256_at = read_checkpoint_hashes(&dir.join(CHECKPOINT_HASHES))?;
        write_atomic(&dir.join(MANIFEST), to_json(&m)?.as_bytes())?;
    }
    let steps_per_s = (steps - first_steps) as f64 / start.elapsed().as_secs_f64().max(1e-9);
    Ok(TrainOutcome { updates: trainer.updates_done(), total_updates: total, finished, interrupted, steps_per_s })
}

/// The policy an evaluation runs.
#[derive(Debug, Clone)]
pub enum PolicyChoice {
    /// A trained network from a checkpoint.
    Checkpoint(PathBuf),
    /// The Greedy baseline.
    Greedy,
    /// Uniform random actions (seeded by the episode seed).
    Random,
    /// The hand-written [`Patrol`] reference (not a method of the paper).
    Patrol,
}

impl PolicyChoice {
    /// Parses `greedy`, `random` or `patrol`.
    pub fn rule(name: &str) -> Result<Self> {
        match name {
            "greedy" => Ok(PolicyChoice::Greedy),
            "random" => Ok(PolicyChoice::Random),
            "patrol" => Ok(PolicyChoice::Patrol),
            other => {
                Err(ExpError::Unknown { what: "policy", name: other.into(), expected: "greedy, random, patrol".into() })
            }
        }
    }
}

/// One evaluation episode's outcome.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalEpisode {
    /// The episode seed (the layout).
    pub seed: u64,
    /// Accumulated reward.
    pub reward: f64,
    /// The episode's KPIs at its end.
    pub kpis: Kpis,
}

/// The summaries of an evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalSummary {
    /// Jain's fairness.
    pub fairness: Summary,
    /// Normalised efficiency.
    pub efficiency: Summary,
    /// Composite score.
    pub composite: Summary,
    /// Accumulated reward.
    pub reward: Summary,
}

impl EvalSummary {
    /// Summarises episodes.
    pub fn of(episodes: &[EvalEpisode]) -> Self {
        let col = |f: fn(&EvalEpisode) -> f64| Summary::of(&episodes.iter().map(f).collect::<Vec<_>>());
        EvalSummary {
            fairness: col(|e| e.kpis.fairness),
            efficiency: col(|e| e.kpis.efficiency_norm),
            composite: col(|e| e.kpis.composite),
            reward: col(|e| e.reward),
        }
    }
}

/// The sampled-action half of a learned policy's evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampledEval {
    /// Every episode.
    pub episodes: Vec<EvalEpisode>,
    /// Mean and 95% CI over the episodes.
    pub summary: EvalSummary,
}

/// The contents of `eval.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalResult {
    /// The method (`mm-degat`, ..., `greedy`, `random`, `patrol`).
    pub method: String,
    /// The scenario's name, `k{K}n{N}`.
    pub scenario: String,
    /// UAVs K.
    pub num_uavs: usize,
    /// Users N.
    pub num_users: usize,
    /// The run seed the evaluation belongs to.
    pub seed: u64,
    /// Every episode (a learned policy acting with its mean action).
    pub episodes: Vec<EvalEpisode>,
    /// Mean and 95% CI over the episodes.
    pub summary: EvalSummary,
    /// A learned policy's episodes on the same layouts acting with sampled actions, as in
    /// training (`None` for the rule-based policies).
    #[serde(default)]
    pub sampled: Option<SampledEval>,
    /// How it was produced.
    pub manifest: Manifest,
}

/// How to run one evaluation.
#[derive(Debug, Clone)]
pub struct EvalJob {
    /// The policy.
    pub policy: PolicyChoice,
    /// The scenario; `None` takes the checkpoint's.
    pub scenario: Option<ScenarioConfig>,
    /// The episode seeds.
    pub seeds: Option<Vec<u64>>,
    /// Episodes when `seeds` is `None`: seeds [`eval_seeds`] of the run seed.
    pub episodes: usize,
    /// The run seed (a checkpoint's own seed when `None`).
    pub seed: Option<u64>,
    /// Rayon threads (episodes run in parallel; results do not depend on it).
    pub threads: usize,
    /// Write the evaluation file ([`eval_file`]) into this directory.
    pub out: Option<PathBuf>,
    /// Overwrite a previous evaluation file of the same name.
    pub force: bool,
}

/// The file an evaluation of `scenario` writes: [`EVAL`] for a rule-based policy
/// (`trained_on` is `None`) and for a checkpoint on the scenario it was trained on, else
/// `eval_<name>_<hash>.json` with the scenario's [`scenario_name`](super::presets::scenario_name)
/// and [`scenario_hash`](super::presets::scenario_hash).
pub fn eval_file(scenario: &ScenarioConfig, trained_on: Option<&ScenarioConfig>) -> Result<String> {
    match trained_on {
        Some(own) if own != scenario => Ok(format!(
            "eval_{}_{}.json",
            super::presets::scenario_name(scenario),
            super::presets::scenario_hash(scenario)?
        )),
        _ => Ok(EVAL.to_owned()),
    }
}

/// Whether a file name is an evaluation's: [`EVAL`] or an [`eval_file`] name `eval_*.json`.
pub fn is_eval_file(name: &str) -> bool {
    name == EVAL || name.starts_with("eval_") && name.ends_with(".json")
}

/// Refuses to evaluate the checkpoint `path`, whose network is `model`, on `scenario` when the
/// network cannot read that scenario's observations: another number of UAVs K (the actor head
/// has K outputs) or, for the models with an image, another image size. Without this the
/// network's first forward pass fails with a low-level batch error.
fn check_fits(path: &Path, model: &crate::nn::ModelConfig, scenario: &ScenarioConfig) -> Result<()> {
    let refuse =
        |trained: String, given: String| ExpError::ScenarioShape { path: path.display().to_string(), trained, given };
    if model.num_uavs != scenario.num_uavs {
        return Err(refuse(format!("K={} UAVs", model.num_uavs), format!("K={}", scenario.num_uavs)));
    }
    if model.kind.uses_image() && model.cnn.image_size != scenario.image_cells {
        return Err(refuse(
            format!("{0}x{0} images", model.cnn.image_size),
            format!("image_cells={}", scenario.image_cells),
        ));
    }
    Ok(())
}

/// The evaluation episode seeds of run seed `seed`: `1_000_000 + 1000 seed + i`. Training draws
/// its episode seeds from 64-bit random streams, so these layouts are unseen in training (with
/// overwhelming probability), and every method of the same run seed meets the same layouts.
pub fn eval_seeds(seed: u64, episodes: usize) -> Vec<u64> {
    (0..episodes as u64).map(|i| 1_000_000 + 1000 * seed + i).collect()
}

/// Runs one episode of `policy` on layout `seed`: the one evaluation path of every method.
pub fn run_episode(env: &mut Env, policy: &mut dyn Policy, seed: u64) -> Result<EvalEpisode> {
    let mut obs = env.reset(seed);
    policy.reset(env);
    let mut reward = 0.0;
    loop {
        let action = policy.act(env, &obs);
        let step = env.step(&action)?;
        reward += step.reward;
        obs = step.obs;
        if step.done {
            return Ok(EvalEpisode { seed, reward, kpis: env.kpis() });
        }
    }
}

/// Evaluates `policy` on `scenario` over `seeds`, episodes in parallel, results in seed order.
pub fn evaluate(
    scenario: &ScenarioConfig,
    seeds: &[u64],
    learned: Option<&LearnedPolicy>,
    rule: &PolicyChoice,
) -> Result<Vec<EvalEpisode>> {
    seeds
        .par_iter()
        .map(|&seed| {
            let mut env = Env::new(scenario.clone())?;
            match (learned, rule) {
                (Some(policy), _) => {
                    let mut p = policy.clone();
                    let e = run_episode(&mut env, &mut p, seed)?;
                    match p.take_error() {
                        Some(err) => Err(ExpError::Nn(err)),
                        None => Ok(e),
                    }
                }
                (None, PolicyChoice::Random) => run_episode(&mut env, &mut RandomPolicy::new(seed), seed),
                (None, PolicyChoice::Patrol) => run_episode(&mut env, &mut Patrol::new(), seed),
                (None, _) => run_episode(&mut env, &mut Greedy::new(), seed),
            }
        })
        .collect()
}

/// Runs an evaluation job; writes its [`eval_file`] into `job.out` when asked.
pub fn eval(job: &EvalJob) -> Result<EvalResult> {
    let (model, train_config, method, mut sha) = match &job.policy {
        PolicyChoice::Checkpoint(path) => {
            let c = load_checkpoint(path)?;
            // The trainer's policy carries the run's observation normalisation, if it used one.
            let model = c.trainer.policy();
            let method = c.config.model.kind.name().to_owned();
            (Some(model), Some(c.config), method, vec![(CHECKPOINT.to_owned(), sha256_hex(&c.bytes))])
        }
        PolicyChoice::Greedy => (None, None, "greedy".to_owned(), Vec::new()),
        PolicyChoice::Random => (None, None, "random".to_owned(), Vec::new()),
        PolicyChoice::Patrol => (None, None, "patrol".to_owned(), Vec::new()),
    };
    let mut scenario = match (&job.scenario, &train_config) {
        (Some(s), _) => s.clone(),
        (None, Some(c)) => c.scenario.clone(),
        (None, None) => ScenarioConfig::default(),
    };
    if let Some(c) = &train_config {
        // Which node features the observation carries belongs to the network, not the layout.
        scenario.uav_velocity_features = c.scenario.uav_velocity_features;
    }
    scenario.validate()?;
    if let (PolicyChoice::Checkpoint(path), Some(c)) = (&job.policy, &train_config) {
        check_fits(path, &c.model, &scenario)?;
    }
    let file = eval_file(&scenario, train_config.as_ref().map(|c| &c.scenario))?;
    if let Some(dir) = &job.out {
        // A checkpoint's evaluations belong beside its training run, one file per scenario; a
        // rule-based policy's evaluation needs a directory of its own.
        let taken = match job.policy {
            PolicyChoice::Checkpoint(_) => dir.join(&file).exists().then(|| file.clone()),
            _ => existing_run_file(dir).map(|f| if f == EVAL { f } else { format!("a run ({f})") }),
        };
        if let (Some(what), false) = (taken, job.force) {
            return Err(ExpError::EvalExists { dir: dir.display().to_string(), what });
        }
    }
    let seed = job.seed.or(train_config.as_ref().map(|c| c.seed)).unwrap_or(1);
    let seeds = job.seeds.clone().unwrap_or_else(|| eval_seeds(seed, job.episodes));
    if seeds.is_empty() {
        return Err(ExpError::Usage("no evaluation episodes (give --episodes >= 1 or --seeds)".into()));
    }
    let pool = pool(job.threads)?;
    let episodes = pool.install(|| evaluate(&scenario, &seeds, model.as_ref(), &job.policy))?;
    // A learned policy is also evaluated with sampled actions, on the same layouts.
    let sampled = match &model {
        Some(m) => {
            let sampler = m.clone().with_mode(ActionMode::Sampled);
            let episodes = pool.install(|| evaluate(&scenario, &seeds, Some(&sampler), &job.policy))?;
            Some(SampledEval { summary: EvalSummary::of(&episodes), episodes })
        }
        None => None,
    };
    let mut manifest = Manifest::new("eval", job.threads, seed);
    manifest.episode_seeds = seeds;
    manifest.train_config = train_config;
    manifest.scenario = Some(scenario.clone());
    manifest.sha256.append(&mut sha);
    let result = EvalResult {
        method,
        scenario: super::presets::scenario_name(&scenario),
        num_uavs: scenario.num_uavs,
        num_users: scenario.num_users,
        seed,
        summary: EvalSummary::of(&episodes),
        episodes,
        sampled,
        manifest,
    };
    if let Some(dir) = &job.out {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        write_atomic(&dir.join(&file), to_json(&result)?.as_bytes())?;
    }
    Ok(result)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncation_keeps_the_header_and_rows_up_to_the_update() {
        let dir = std::env::temp_dir().join(format!("mmdegat-truncate-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("m.csv");
        std::fs::write(&p, "update,x\n1,a\n2,b\n3,c\n").unwrap();
        assert_eq!(truncated_csv(&p, "update,x", 2).unwrap(), "update,x\n1,a\n2,b\n");
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "update,x\n1,a\n2,b\n3,c\n", "nothing written");
        std::fs::write(&p, "update,x\n1,a\n2,b\n1").unwrap();
        assert_eq!(truncated_csv(&p, "update,x", 2).unwrap(), "update,x\n1,a\n2,b\n", "a torn last row");
        std::fs::write(&p, "update,x\nnot-a-number,a\n").unwrap();
        assert!(truncated_csv(&p, "update,x", 2).unwrap_err().to_string().contains("no update number"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_checkpoint_on_another_scenario_writes_a_file_named_by_it() {
        let own = ScenarioConfig::default();
        let low = ScenarioConfig { uav_altitude_m: 60.0, ..own.clone() };
        assert_eq!(eval_file(&low, None).unwrap(), EVAL, "a rule-based policy");
        assert_eq!(eval_file(&own, Some(&own)).unwrap(), EVAL, "a checkpoint on its own scenario");
        let other = eval_file(&low, Some(&own)).unwrap();
        let hash = other.strip_prefix("eval_k4n100_").and_then(|h| h.strip_suffix(".json")).unwrap_or_default();
        assert!(hash.len() == 8 && hash.chars().all(|c| c.is_ascii_hexdigit()), "{other}");
        assert_ne!(other, eval_file(&own, Some(&low)).unwrap(), "each scenario its own file");
        for name in [EVAL, other.as_str()] {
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
        claim_dir(&dir, true).unwrap();
        assert!(!dir.join(&other).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn evaluation_seeds_depend_on_the_run_seed_only() {
        assert_eq!(eval_seeds(2, 3), vec![1_002_000, 1_002_001, 1_002_002]);
        assert_ne!(eval_seeds(1, 3), eval_seeds(2, 3));
    }
}
