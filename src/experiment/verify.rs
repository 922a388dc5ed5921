//! Re-checking finished runs bit for bit: what `mmdegat verify` does.
//!
//! ```text
//! DIR... --find (recursive, sorted)--> targets: run directories (a training run's manifest.json
//!     and/or evaluations: eval.json, eval_*.json) and reports (REPORT.md beside a runs/ directory)
//!   --notes--> crate versions, commits and kernel instruction sets that differ from this binary's
//!   --check, one target at a time-->
//!     1. the files in DIR against the hashes the manifests recorded (cheap, catches edited files)
//!     2. each evaluation re-run on DIR's checkpoint (or rule) with the recorded scenario, seed
//!        and episode seeds; its file, with the provenance fields copied from DIR's, against DIR's
//!     3. the training re-run from the recorded config in a temporary directory, against every
//!        recorded hash; with --max-updates N, only up to the last recorded checkpoint hash at or
//!        before update N (see [`super::run`]), and the CSVs against DIR's first rows; the
//!        checkpoint hashes from the first one DIR recorded on (an extended run dropped those
//!        before its extension)
//!     4. a report: rebuilt from DIR/runs into a temporary directory, file by file against DIR's
//!   --> Verdict: Ok, or the first Difference (file, recorded hash, hash found, where it was found)
//! ```
//!
//! Re-runs take their thread count from the manifest unless told otherwise: results do not
//! depend on it. Temporary directories lie under [`std::env::temp_dir`] and are removed after
//! each target, whatever its outcome.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use super::evaluation::{self, EvalJob, EvalResult, PolicyChoice};
use super::layout::{self, CHECKPOINT, CHECKPOINT_HASHES, CONFIG, EPISODES, EVAL, MANIFEST, METRICS};
use super::manifest::{self, Manifest};
use super::report::{self, REPORT};
use super::run::{self, Existing, TrainJob};
use super::run_csv::{csv_rows_from, csv_rows_up_to, CsvTable, UPDATE};
use super::split::Split;
use super::{io_err, read_json, read_text, sha256_hex, to_json, ExpError, Result};
use crate::experiment::plan::RUNS;

/// What one target is.
#[derive(Debug, Clone)]
pub enum Target {
    /// A directory holding a finished training run, an evaluation, or both.
    Run {
        /// The directory.
        dir: PathBuf,
        /// The training run's manifest, when `manifest.json` is there.
        train: Option<Box<Manifest>>,
        /// The evaluations ([`layout::is_eval_file`]) by file name, sorted.
        evals: Vec<(String, EvalResult)>,
    },
    /// A report (`REPORT.md`) built from the `runs/` directory beside it.
    Report {
        /// The directory holding `REPORT.md` and `runs/`.
        dir: PathBuf,
    },
}

impl fmt::Display for Target {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Target::Run { dir, .. } => write!(f, "{}", dir.display()),
            Target::Report { dir } => write!(f, "{} (report)", dir.display()),
        }
    }
}

impl Target {
    /// The manifests this target holds (training first).
    fn manifests(&self) -> Vec<&Manifest> {
        match self {
            Target::Run { train, evals, .. } => {
                train.iter().map(|m| &**m).chain(evals.iter().map(|(_, e)| &e.manifest)).collect()
            }
            Target::Report { .. } => Vec::new(),
        }
    }
}

/// Where a differing hash was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The file in the verified directory (against the manifest's hash).
    InDir,
    /// The file the re-run wrote (against the manifest's hash, or against the verified
    /// directory's own file where nothing else recorded it).
    ReRun,
    /// The file a rebuilt report wrote (against the verified directory's).
    Rebuilt,
}

/// The first file whose hash did not match.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Difference {
    /// The file, with the part of it compared (`checkpoint.json after update 4`, `metrics.csv
    /// (updates 1-4)`) where that is not all of it.
    pub file: String,
    /// The hash recorded (or, where nothing recorded one, of the verified directory's file).
    pub recorded: String,
    /// The hash found, or `missing`.
    pub got: String,
    /// Where the hash found comes from.
    pub source: Source,
}

impl fmt::Display for Difference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let source = match self.source {
            Source::InDir => "the file in the directory",
            Source::ReRun => "re-run",
            Source::Rebuilt => "rebuilt",
        };
        write!(f, "{} recorded {} got {} ({source})", self.file, self.recorded, self.got)
    }
}

/// The outcome of one target.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// Every hash matched; the text says what was checked when it was less than everything.
    Ok(Option<String>),
    /// The first difference.
    Differs(Difference),
}

/// How to verify.
#[derive(Debug, Clone, Copy)]
pub struct Options {
    /// Rayon threads for every re-run; `None` takes each manifest's.
    pub threads: Option<usize>,
    /// Re-run each training only up to its last recorded checkpoint hash at or before this update.
    pub max_updates: Option<u64>,
    /// Report the re-runs' progress on stderr ([`run::TrainJob::progress`]: a bar on a terminal,
    /// plain lines otherwise).
    pub progress: bool,
}

/// What [`find`] found.
#[derive(Debug, Clone, Default)]
pub struct Search {
    /// Everything to verify, in order.
    pub targets: Vec<Target>,
    /// Directories with a checkpoint but no manifest: training runs not finished yet, which
    /// have nothing recorded to verify against.
    pub unfinished: Vec<PathBuf>,
}

/// Every target under `dirs`, each directory's in sorted order.
pub fn find(dirs: &[PathBuf]) -> Result<Search> {
    let mut search = Search::default();
    for dir in dirs {
        if !dir.is_dir() {
            return Err(ExpError::Usage(format!("{}: not a directory", dir.display())));
        }
        walk(dir, &mut search)?;
    }
    if search.targets.is_empty() {
        let names: Vec<String> = dirs.iter().map(|p| p.display().to_string()).collect();
        return Err(ExpError::Usage(format!(
            "nothing to verify under {}: no {MANIFEST} of a finished training run and no evaluation ({EVAL}, eval_*.json)",
            names.join(", ")
        )));
    }
    Ok(search)
}

fn walk(dir: &Path, search: &mut Search) -> Result<()> {
    let manifest = dir.join(MANIFEST);
    let train = if manifest.is_file() {
        let m: Manifest = read_json(&manifest, "manifest")?;
        if m.command != "train" || m.train_config.is_none() {
            return Err(ExpError::Malformed {
                path: manifest.display().to_string(),
                what: "manifest",
                message: "not a training run's (command `train` with a train_config)".into(),
            });
        }
        Some(Box::new(m))
    } else {
        None
    };
    let mut entries: Vec<PathBuf> =
        std::fs::read_dir(dir).map_err(io_err(dir))?.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    let mut evals = Vec::new();
    for p in entries.iter().filter(|p| p.is_file()) {
        if let Some(name) = p.file_name().and_then(|n| n.to_str()).filter(|n| layout::is_eval_file(n)) {
            evals.push((name.to_owned(), read_json::<EvalResult>(p, "evaluation")?));
        }
    }
    if train.is_none() && dir.join(CHECKPOINT).is_file() {
        search.unfinished.push(dir.to_path_buf());
    }
    if train.is_some() || !evals.is_empty() {
        search.targets.push(Target::Run { dir: dir.to_path_buf(), train, evals });
    }
    for p in entries.iter().filter(|p| p.is_dir()) {
        walk(p, search)?;
    }
    if dir.join(REPORT).is_file() && dir.join(RUNS).is_dir() {
        search.targets.push(Target::Report { dir: dir.to_path_buf() });
    }
    Ok(())
}

/// Lines saying where the targets' manifests were written by another crate version, commit or
/// kernel instruction set than this binary runs: one line per distinct difference, with the
/// number of targets it concerns.
pub fn notes(targets: &[Target]) -> Vec<String> {
    let version = env!("CARGO_PKG_VERSION");
    let commit = manifest::git_commit();
    let isa = crate::autodiff::kernels::isa::Isa::current().name();
    let commit_name = |c: &Option<String>| c.clone().unwrap_or_else(|| "an unknown commit".into());
    let mut counts: std::collections::BTreeMap<String, usize> = std::collections::BTreeMap::new();
    for t in targets {
        let mut lines = std::collections::BTreeSet::new();
        for m in t.manifests() {
            if m.crate_version != version || m.git_commit != commit {
                lines.insert(format!(
                    "written by mmdegat {} at {}; this binary is mmdegat {version} at {}",
                    m.crate_version,
                    commit_name(&m.git_commit),
                    commit_name(&commit)
                ));
            }
            if let Some(recorded) = m.isa.as_deref().filter(|&r| r != isa) {
                lines.insert(format!(
                    "ran with the {recorded} kernels; this binary runs the {isa} kernels (results do not depend on them)"
                ));
            }
        }
        for l in lines {
            *counts.entry(l).or_default() += 1;
        }
    }
    counts.into_iter().map(|(line, n)| format!("{n} of {} to verify: {line}", targets.len())).collect()
}

/// Refuses `--max-updates N` when a training run recorded no checkpoint hash at or before N
/// (it was written before hashes were recorded), before anything is re-run.
pub fn check_prefixes(targets: &[Target], max_updates: u64) -> Result<()> {
    for t in targets {
        if let Target::Run { dir, train: Some(m), .. } = t {
            if prefix_point(m, max_updates).is_none() {
                return Err(ExpError::Usage(format!(
                    "--max-updates {max_updates}: {} records no checkpoint hash at or before update {max_updates}; verify it without --max-updates",
                    dir.join(MANIFEST).display()
                )));
            }
        }
    }
    Ok(())
}

/// The last recorded checkpoint hash at or before update `n`.
fn prefix_point(m: &Manifest, n: u64) -> Option<&(u64, String)> {
    m.checkpoint_sha256_at.iter().rfind(|(u, _)| *u <= n)
}

/// Verifies one target.
pub fn verify(target: &Target, options: &Options) -> Result<Verdict> {
    match target {
        Target::Run { dir, train, evals } => verify_run(dir, train.as_deref(), evals, options),
        Target::Report { dir } => verify_report(dir),
    }
}

/// A directory under the system's temporary directory, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new() -> Result<Scratch> {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("mmdegat-verify-{}-{n}", std::process::id()));
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(io_err(&dir))?;
        }
        std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
        Ok(Scratch(dir))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        // Best effort: a leftover directory in the temporary directory is harmless, and an error
        // here must not hide the verdict.
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The hash of `path`'s bytes, or `missing`.
fn hash_of(path: &Path) -> String {
    std::fs::read(path).map_or_else(|_| "missing".to_owned(), |b| sha256_hex(&b))
}

/// A difference when `recorded` and `got` differ.
fn compare(file: impl Into<String>, recorded: &str, got: String, source: Source) -> Option<Difference> {
    (recorded != got).then(|| Difference { file: file.into(), recorded: recorded.to_owned(), got, source })
}

fn verify_run(
    dir: &Path,
    train: Option<&Manifest>,
    evals: &[(String, EvalResult)],
    options: &Options,
) -> Result<Verdict> {
    // 1. The files in DIR, against what was recorded.
    let recorded_in_dir = train.into_iter().chain(evals.iter().map(|(_, e)| &e.manifest)).flat_map(|m| m.sha256.iter());
    for (file, recorded) in recorded_in_dir {
        if let Some(d) = compare(file.as_str(), recorded, hash_of(&dir.join(file)), Source::InDir) {
            return Ok(Verdict::Differs(d));
        }
    }
    // 2. The evaluations: cheap next to training, so first.
    for (file, e) in evals {
        if let Some(d) = rerun_eval(dir, file, e, options)? {
            return Ok(Verdict::Differs(d));
        }
    }
    // 3. The training.
    let Some(m) = train else { return Ok(Verdict::Ok(None)) };
    let config = m.train_config.clone().ok_or_else(|| ExpError::Malformed {
        path: dir.join(MANIFEST).display().to_string(),
        what: "manifest",
        message: "no train_config".into(),
    })?;
    let last = m.checkpoint_sha256_at.last().map(|(u, _)| *u);
    let prefix = options.max_updates.and_then(|n| prefix_point(m, n)).filter(|(u, _)| Some(*u) != last);
    let scratch = Scratch::new()?;
    let out = scratch.0.join("run");
    run::train(&TrainJob {
        config,
        existing: Existing::Refuse,
        out: out.clone(),
        threads: options.threads.unwrap_or(m.threads),
        // No checkpoints on the way: only the one written at the end is compared.
        checkpoint_every: u64::MAX,
        max_updates: prefix.map(|(u, _)| *u),
        progress: options.progress,
        bar: true,
        start_note: None,
    })?;
    match prefix {
        None => {
            for (file, recorded) in &m.sha256 {
                let got = match file.as_str() {
                    CHECKPOINT_HASHES => rerun_hashes(dir, &out)?,
                    _ => hash_of(&out.join(file)),
                };
                if let Some(d) = compare(file.as_str(), recorded, got, Source::ReRun) {
                    return Ok(Verdict::Differs(d));
                }
            }
            Ok(Verdict::Ok(None))
        }
        Some((u, recorded)) => {
            let u = *u;
            let file = format!("{CHECKPOINT} after update {u}");
            if let Some(d) = compare(file, recorded, hash_of(&out.join(CHECKPOINT)), Source::ReRun) {
                return Ok(Verdict::Differs(d));
            }
            for (file, recorded) in m.sha256.iter().filter(|(f, _)| f == CONFIG) {
                if let Some(d) = compare(file.as_str(), recorded, hash_of(&out.join(file)), Source::ReRun) {
                    return Ok(Verdict::Differs(d));
                }
            }
            // The CSVs' first rows in DIR (checked against the manifest above) against the re-run's.
            for file in [METRICS, EPISODES, CHECKPOINT_HASHES] {
                if !m.sha256.iter().any(|(f, _)| f == file) {
                    continue;
                }
                let text = read_text(&dir.join(file))?;
                let header = text.lines().next().unwrap_or_default();
                let rows = csv_rows_up_to(&text, header, u, &dir.join(file))?;
                let label = format!("{file} (updates 1-{u})");
                let got = match file {
                    CHECKPOINT_HASHES => rerun_hashes(dir, &out)?,
                    _ => hash_of(&out.join(file)),
                };
                if let Some(d) = compare(label, &sha256_hex(rows.as_bytes()), got, Source::ReRun) {
                    return Ok(Verdict::Differs(d));
                }
            }
            let of = last.map_or_else(String::new, |l| format!(" of {l}"));
            Ok(Verdict::Ok(Some(format!("training re-run to update {u}{of}"))))
        }
    }
}

/// The hash of the re-run's `checkpoint_hashes.csv` (in `out`) from the first update DIR's
/// records on: all of it, unless DIR's run was extended, which drops the hashes recorded before
/// its length changed (see [`run::train`]); `missing` without the file.
fn rerun_hashes(dir: &Path, out: &Path) -> Result<String> {
    let ours = CsvTable::read(&dir.join(CHECKPOINT_HASHES), "checkpoint hashes")?;
    let update = ours.column(UPDATE)?;
    let first = ours.rows.first().and_then(|row| ours.number::<u64>(row, update).ok()).unwrap_or(u64::MAX);
    let path = out.join(CHECKPOINT_HASHES);
    let Ok(theirs) = std::fs::read_to_string(&path) else { return Ok("missing".into()) };
    Ok(sha256_hex(csv_rows_from(&theirs, first, &path)?.as_bytes()))
}

/// Re-runs the evaluation in DIR's `file` as its manifest describes and compares the file it
/// gives with DIR's. The provenance fields (crate version, commit, instruction set, threads) are DIR's:
/// they describe how it was made, not what it found.
fn rerun_eval(dir: &Path, file: &str, e: &EvalResult, options: &Options) -> Result<Option<Difference>> {
    let m = &e.manifest;
    let path = dir.join(file);
    let malformed = |message: &str| ExpError::Malformed {
        path: path.display().to_string(),
        what: "evaluation",
        message: message.into(),
    };
    let policy = match &m.train_config {
        Some(_) => PolicyChoice::Checkpoint(dir.join(CHECKPOINT)),
        None => PolicyChoice::rule(&e.method)?,
    };
    let scenario = m.scenario.clone().ok_or_else(|| malformed("its manifest records no scenario"))?;
    let mut again = evaluation::eval(&EvalJob {
        policy,
        scenario: Some(scenario),
        seeds: Some(m.episode_seeds.clone()),
        episodes: m.episode_seeds.len(),
        split: e.split,
        seed: Some(m.seed),
        threads: options.threads.unwrap_or(m.threads),
        out: None,
        force: false,
    })?;
    again.manifest.crate_version.clone_from(&m.crate_version);
    again.manifest.git_commit.clone_from(&m.git_commit);
    again.manifest.isa.clone_from(&m.isa);
    again.manifest.threads = m.threads;
    let got = sha256_hex(to_json(&again)?.as_bytes());
    Ok(compare(file, &hash_of(&path), got, Source::ReRun))
}

/// The split DIR's report was built on, as its summary.json records it (`None` where it cannot
/// be read: the rebuild then takes the one split DIR/runs holds).
fn report_split(dir: &Path) -> Option<Split> {
    #[derive(serde::Deserialize)]
    struct RowSplit {
        #[serde(default)]
        split: Split,
    }
    let text = std::fs::read_to_string(dir.join(report::SUMMARY)).ok()?;
    let rows: Vec<RowSplit> = serde_json::from_str(&text).ok()?;
    rows.first().map(|r| r.split)
}

/// Rebuilds the report from DIR/runs and compares every file it writes with DIR's.
fn verify_report(dir: &Path) -> Result<Verdict> {
    let scratch = Scratch::new()?;
    let outcome = report::build(&[dir.join(RUNS)], &scratch.0, dir, report_split(dir))?;
    for file in &outcome.files {
        if let Some(d) =
            compare(file.as_str(), &hash_of(&dir.join(file)), hash_of(&scratch.0.join(file)), Source::Rebuilt)
        {
            return Ok(Verdict::Differs(d));
        }
    }
    Ok(Verdict::Ok(None))
}
