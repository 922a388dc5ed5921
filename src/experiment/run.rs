//! The training driver: one `mmdegat train` job, fresh or resumed, into its run directory.
//!
//! ```text
//! TrainJob --fresh_run / resume_or_start (config checked, checkpoint restored, CSVs read,
//!     all before any file changes)--> the directory's lock, then config.json and the CSV headers
//!     (fresh) or the CSVs cut back to the checkpoint (resume)
//!   --one PPO update at a time--> a row of each CSV (super::run_csv), the checkpoint every
//!     `checkpoint_every` updates and its hash at the hash points, progress on stderr
//!   --at the end--> checkpoint.json; when the run is finished, curve.svg and manifest.json
//! ```
//!
//! The files a run directory holds are [`super::layout`]'s, the CSVs' columns
//! [`super::run_csv`]'s, the manifest [`super::manifest`]'s.
//!
//! The checkpoint hashes at fixed update counts let `mmdegat verify --max-updates N` check a long
//! run by re-running only its first updates: the checkpoint a run stopped after update u writes
//! must hash to what the full run recorded at u. A checkpoint holds no half-run episode, so the
//! points, the cadence and `--max-updates` all fall on episode boundaries (every update is one when
//! `rollout_steps` is the whole episode, the default). Powers of two make the points independent of
//! every flag (checkpoint cadence, interruptions) and cost one serialisation each, about
//! log2(updates) in all, while leaving a point within a factor of two of any prefix
//! ([`is_hash_point`]).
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
//! `mmdegat.lock` ([`super::layout::LOCK`]) for the whole run, and another process is refused
//! with the holder's pid. The OS releases the lock when its holder ends, however it ends, so a
//! killed run never blocks its `--resume`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::rl::{TrainConfig, TrainState, Trainer, UpdateReport};

use super::interrupt::{self, StopSignal};
use super::layout::{
    RunDir, RunLock, CHECKPOINT, CHECKPOINT_HASHES, CONFIG, CURVE, EPISODES, MANIFEST, METRICS, RUN_FILES, TIMING,
};
use super::manifest::Manifest;
use super::run_csv::{
    checkpoint_hash_row, cut_csvs, episode_rows, header, metrics_row, read_checkpoint_hashes, timing_row,
    write_headers, CHECKPOINT_HASHES_COLUMNS,
};
use super::{io_err, parse_json, pool, sha256_hex, to_json, ExpError, Result};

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
    /// With `progress`, allow the bar on a terminal; false prints plain lines there too (runs side
    /// by side, whose bars would overwrite each other).
    pub bar: bool,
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

/// The bytes `checkpoint.json` holds for the trainer's present state.
fn checkpoint_json(trainer: &Trainer) -> Result<String> {
    let state = trainer.state()?;
    serde_json::to_string(&state).map_err(|e| ExpError::Serialise(format!("checkpoint: {e}")))
}

fn write_checkpoint(trainer: &Trainer, dir: &RunDir) -> Result<()> {
    dir.write(CHECKPOINT, checkpoint_json(trainer)?.as_bytes())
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

/// The CSVs and the config file of the run `trainer` resumes in `dir`, as they must be before it
/// continues: each CSV cut back to the checkpoint's update and `config.json` when its bytes are
/// not the config's. Nothing is written.
///
/// When the run's length changed (`config.json` records another `episodes` than the trainer
/// runs), every checkpoint hash recorded so far is dropped: those were the hashes of checkpoints
/// that recorded the old length, which no run of the new length writes. Returns the files and
/// whether the length changed.
fn resumed_files(dir: &RunDir, trainer: &Trainer) -> Result<(Vec<(PathBuf, String)>, bool)> {
    let path = dir.file(CONFIG);
    let recorded = dir.recorded_config()?;
    let changed = recorded.is_some_and(|c| c.episodes != trainer.config().episodes);
    let mut files = cut_csvs(dir, trainer.updates_done())?;
    if changed {
        for (p, text) in &mut files {
            if p.ends_with(CHECKPOINT_HASHES) {
                *text = format!("{}\n", header(CHECKPOINT_HASHES_COLUMNS));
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
    dir: &RunDir,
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
                dir: dir.to_string(),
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
    dir: &RunDir,
    given: &TrainConfig,
    check_config: bool,
    episodes: Option<usize>,
) -> Result<(Trainer, Vec<u8>)> {
    let c = load_checkpoint(&dir.file(CHECKPOINT))?;
    let config = resumed_config(dir, &c.config, given, check_config, episodes)?;
    let mut trainer = c.trainer;
    trainer.set_episodes(config.episodes).map_err(|e| ExpError::Usage(format!("{dir}: {e}")))?;
    Ok((trainer, c.bytes))
}

/// Opens the run in `dir` for `--resume`: checks everything, takes the lock, then cuts the CSVs
/// back, rewrites `config.json` if the run's length changed, and removes the finished run's
/// curve and manifest.
fn resume_run(
    dir: &RunDir,
    given: &TrainConfig,
    check_config: bool,
    episodes: Option<usize>,
) -> Result<(Trainer, RunLock)> {
    let path = dir.file(CHECKPOINT);
    // Checked before the lock is taken, so a checkpoint that does not fit changes no file at all.
    let (trainer, bytes) = open_checkpoint(dir, given, check_config, episodes)?;
    resumed_files(dir, &trainer)?;
    let lock = dir.lock()?;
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
        super::write_atomic(&p, text.as_bytes())?;
    }
    for f in [CURVE, MANIFEST] {
        dir.remove(f)?;
    }
    Ok((trainer, lock))
}

/// The files a run writes before its first checkpoint: all a `--resume` without a checkpoint
/// may find, and replace.
const BEFORE_CHECKPOINT: [&str; 5] = [CONFIG, METRICS, EPISODES, TIMING, CHECKPOINT_HASHES];

/// The config `--resume` starts from when `dir` has no checkpoint: the one in `config.json`
/// (the leftover of a run stopped before its first checkpoint, [`resumed_config`]) or else
/// `given`.
fn start_config(dir: &RunDir, given: &TrainConfig, check_config: bool, episodes: Option<usize>) -> Result<TrainConfig> {
    match dir.recorded_config()? {
        None => Ok(given.clone()),
        Some(recorded) => resumed_config(dir, &recorded, given, check_config, episodes),
    }
}

/// Opens `dir` for `--resume`: the run in it continues from its checkpoint ([`resume_run`]);
/// with no checkpoint yet (no directory, an empty one, or one a run left before its first
/// checkpoint, every row of which a resume would replay) a fresh run starts, and says so.
/// Returns whether it started fresh.
fn resume_or_start(
    dir: &RunDir,
    given: &TrainConfig,
    check_config: bool,
    episodes: Option<usize>,
) -> Result<(Trainer, RunLock, bool)> {
    let resume = || resume_run(dir, given, check_config, episodes).map(|(t, lock)| (t, lock, false));
    if dir.has(CHECKPOINT) {
        return resume();
    }
    // Validated before anything is created.
    let config = start_config(dir, given, check_config, episodes)?;
    let trainer = Trainer::new(config.clone())?;
    dir.create()?;
    let lock = dir.lock()?;
    // Under the lock, as things are now: another process may have started the run meanwhile.
    if dir.has(CHECKPOINT) {
        drop(lock);
        return resume();
    }
    let now = start_config(dir, given, check_config, episodes)?;
    let trainer = if now == config { trainer } else { Trainer::new(now.clone())? };
    if let Some(file) = RUN_FILES.into_iter().find(|f| !BEFORE_CHECKPOINT.contains(f) && dir.has(f)) {
        return Err(ExpError::Occupied(dir.to_string(), format!("{file} but no {CHECKPOINT}")));
    }
    eprintln!("{dir}: no checkpoint to resume yet, starting a fresh run");
    dir.claim(true)?;
    write_fresh_files(dir, &now)?;
    Ok((trainer, lock, true))
}

/// Opens `dir` for a fresh run of `config`: validates the config, takes the lock, and only then
/// clears a previous run (with `force`) and writes the config and the CSV headers.
fn fresh_run(dir: &RunDir, config: &TrainConfig, force: bool) -> Result<(Trainer, RunLock)> {
    let trainer = Trainer::new(config.clone())?;
    // Refused before anything is created; checked again under the lock.
    if let (Some(file), false) = (dir.existing_run_file(), force) {
        return Err(ExpError::Occupied(dir.to_string(), file));
    }
    dir.create()?;
    let lock = dir.lock()?;
    dir.claim(force)?;
    write_fresh_files(dir, config)?;
    Ok((trainer, lock))
}

/// Writes a fresh run's `config.json` and the CSVs' headers.
fn write_fresh_files(dir: &RunDir, config: &TrainConfig) -> Result<()> {
    dir.write(CONFIG, to_json(config)?.as_bytes())?;
    write_headers(dir)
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
    fn new(show: bool, bar: bool, dir: &RunDir, trainer: &Trainer) -> Self {
        use std::io::IsTerminal;
        let total = trainer.total_updates();
        if !show {
            return Progress::Hidden;
        }
        if !bar || !std::io::stderr().is_terminal() {
            return Progress::Lines(ProgressLines {
                dir: dir.to_string(),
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
    let dir = &RunDir::new(&job.out);
    // The lock is held to the end of this function, over every write of the run.
    let (mut trainer, _lock, fresh) = match job.existing {
        Existing::Refuse => fresh_run(dir, &job.config, false).map(|(t, l)| (t, l, true))?,
        Existing::Replace => fresh_run(dir, &job.config, true).map(|(t, l)| (t, l, true))?,
        Existing::Resume { check_config, episodes } => resume_or_start(dir, &job.config, check_config, episodes)?,
    };
    if let (true, true, Some(note)) = (fresh, job.progress, &job.start_note) {
        eprintln!("{dir}: {note}");
    }
    let pool = pool(job.threads)?;
    let total = trainer.total_updates();
    let mut progress = Progress::new(job.progress, job.bar, dir, &trainer);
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
            dir.append(METRICS, &metrics_row(&r))?;
            dir.append(EPISODES, &episode_rows(&r))?;
            dir.append(TIMING, &timing_row(r.update, &trainer.last_timing()))?;
            let cadence = trainer.on_episode_boundary() && r.update / every > last_checkpoint / every;
            let point = is_hash_point(r.update, total, per_episode);
            if cadence || point {
                let json = checkpoint_json(&trainer)?;
                // The hash row goes first: a crash before the checkpoint is written leaves a row
                // past the last checkpoint, which `--resume` cuts and replays like the CSVs'.
                if point {
                    dir.append(CHECKPOINT_HASHES, &checkpoint_hash_row(r.update, &sha256_hex(json.as_bytes())))?;
                }
                if cadence {
                    dir.write(CHECKPOINT, json.as_bytes())?;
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
        let curves = super::report::read_episode_curve(&dir.file(EPISODES))?;
        let config = trainer.config();
        let title = format!(
            "{} training on {}, seed {}",
            config.model.kind,
            super::presets::scenario_label(&config.scenario)?,
            config.seed
        );
        super::plot::run_curve(&curves, &dir.file(CURVE), &title)?;
        let mut m = Manifest::new("train", job.threads, trainer.config().seed);
        m.train_config = Some(trainer.config().clone());
        for f in [CHECKPOINT, CONFIG, METRICS, EPISODES, CHECKPOINT_HASHES] {
            let bytes = dir.read(f)?;
            m.sha256.push((f.into(), sha256_hex(&bytes)));
        }
        m.checkpoint_sha256_at = read_checkpoint_hashes(&dir.file(CHECKPOINT_HASHES))?;
        dir.write(MANIFEST, to_json(&m)?.as_bytes())?;
    }
    let steps_per_s = (steps - first_steps) as f64 / start.elapsed().as_secs_f64().max(1e-9);
    Ok(TrainOutcome { updates: trainer.updates_done(), total_updates: total, finished, interrupted, steps_per_s })
}
