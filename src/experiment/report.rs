//! Aggregates finished run directories into `REPORT.md`, `per_seed.csv`, `summary.json`,
//! learning-curve SVGs and one training-diagnostics SVG per training run.
//!
//! ```text
//! every eval.json / eval_*.json under the inputs --> keyed by (scenario, method, seed), where
//!     the scenario is its name and the hash of its full config (k4n100 (3fa2c1d0)) --> repeats
//!     with the same results counted once (a note), repeats that differ refused --> one row per
//!     key = the mean over its evaluation episodes --> per_seed.csv --> mean ± 95% CI over seeds
//!     --> the tables (CIs of fewer than 3 seeds flagged and not compared with the paper)
//! every finished training run (manifest.json + episodes.csv + metrics.csv) --> keyed by
//!     (scenario, method, actors, seed), repeats merged or refused alike --> mean reward over
//!     actors per episode --> per scenario and method, mean and min-max band over seeds -->
//!     curves_*.svg and the "did it learn?" table; MM-DEGAT with 1 actor against N actors -->
//!     fig3_*.svg; each run's per-update losses, KL, entropy, explained variance and fusion gate
//!     --> diagnostics_*.svg
//! ```
//!
//! The paper's numbers ([`super::paper`]) sit in their own columns beside ours. Under each table
//! is the `mmdegat verify` command that re-checks the runs behind it ([`super::verify`]). Runs
//! are sorted by scenario, method and seed, no time is written, and the only paths are those
//! commands' directories, relative to the report's own directory when the runs lie under it
//! (as `reproduce` puts them), so the same run files give the same report bytes wherever the
//! tree lies. Pictures are named by the scenario's readable name, with its hash appended only
//! when two scenarios of the report share the name.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::env::ScenarioConfig;
use crate::rl::TrainConfig;

use super::claims;
use super::evaluation::{EvalResult, EvalSummary};
use super::layout::{is_eval_file, EPISODES, MANIFEST, METRICS};
use super::manifest::Manifest;
use super::paper::{self, TABLE_II};
use super::plot::{curves, small_multiples, Panel, Series};
use super::presets::{scenario_hash, scenario_name, Method};
use super::run_csv::{header, CsvTable, UPDATE};
use super::split::Split;
use super::stats::{t_975, Summary};
use super::{io_err, read_json, to_json, write_atomic, ExpError, Result};

/// The report's Markdown file.
pub const REPORT: &str = "REPORT.md";
/// One row per scenario, method and seed.
pub const PER_SEED: &str = "per_seed.csv";
/// The columns of [`PER_SEED`]: an evaluation's scenario, method and run seed, its number of
/// episodes, the means over them of the KPIs and the reward (the mean action), the KPIs' means
/// with sampled actions (empty for the rule-based policies), and the scenario's hash.
pub const PER_SEED_COLUMNS: &[&str] = &[
    "scenario",
    "method",
    "seed",
    "episodes",
    "fairness",
    "efficiency",
    "composite",
    "reward",
    "sampled_fairness",
    "sampled_efficiency",
    "sampled_composite",
    "scenario_hash",
];
/// The aggregated table as JSON.
pub const SUMMARY: &str = "summary.json";

/// The fewest seeds whose 95% CI the report takes at face value. With 2 seeds the interval is
/// t_{0.975,1} / 2 = 6.35 times the gap between them wide on either side: it says little, and
/// the report neither counts the paper's value "inside" it nor leaves it unflagged.
pub const MIN_SEEDS_FOR_CI: usize = 3;

/// One episode index of a learning curve: mean and band.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CurvePoint {
    /// Episode number per actor, from 1.
    pub episode: usize,
    /// Mean accumulated reward.
    pub mean: f64,
    /// Lower edge of the band.
    pub min: f64,
    /// Upper edge of the band.
    pub max: f64,
}

/// Reads `episodes.csv` into the mean, min and max reward over actors of each episode index,
/// from its `episode` and `reward` columns.
pub fn read_episode_curve(path: &Path) -> Result<Vec<CurvePoint>> {
    let table = CsvTable::read(path, "episodes CSV")?;
    let (episode, reward) = (table.column("episode")?, table.column("reward")?);
    let mut by_episode: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
    for row in &table.rows {
        let e: usize = table.number(row, episode)?;
        by_episode.entry(e + 1).or_default().push(table.number(row, reward)?);
    }
    Ok(by_episode.into_iter().map(|(episode, r)| band(episode, &r)).collect())
}

fn band(episode: usize, xs: &[f64]) -> CurvePoint {
    CurvePoint {
        episode,
        mean: xs.iter().sum::<f64>() / xs.len() as f64,
        min: xs.iter().copied().fold(f64::INFINITY, f64::min),
        max: xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    }
}

/// The panels of the training diagnostics: a title, and the `metrics.csv` columns of its lines
/// with their legend names. The fusion gate (graph and image weight) is MM-DEGAT's alone; the
/// other models leave its columns empty.
const DIAGNOSTICS: [(&str, &[(&str, &str)]); 6] = [
    ("policy loss", &[("policy_loss", "policy loss")]),
    ("value loss", &[("value_loss", "value loss")]),
    ("approx KL", &[("approx_kl", "approx KL")]),
    ("entropy", &[("entropy", "entropy")]),
    ("explained variance", &[("explained_variance", "explained variance")]),
    ("fusion gate", &[("gate_graph", "graph weight"), ("gate_image", "image weight")]),
];

/// A run's training diagnostics from its `metrics.csv`, by update.
#[derive(Debug, Clone, PartialEq)]
struct Diagnostics {
    /// One panel per metric of [`DIAGNOSTICS`] the file logs (a column with at least one value).
    panels: Vec<Panel>,
    /// The titles of the metrics it does not log.
    missing: Vec<&'static str>,
}

/// Reads the per-update metrics of `metrics.csv` that the diagnostics picture shows. Columns are
/// found by their header names, so a file of an older layout gives the panels it can; an empty
/// cell (no gate for this model) is no point, and a cell that is not a number is an error.
fn read_diagnostics(path: &Path) -> Result<Diagnostics> {
    let table = CsvTable::read(path, "metrics CSV")?;
    let update = table.column(UPDATE)?;
    let mut diagnostics = Diagnostics { panels: Vec::new(), missing: Vec::new() };
    for (title, columns) in DIAGNOSTICS {
        let mut series = Vec::new();
        for (name, legend) in columns {
            let Some(i) = table.find(name) else { continue };
            let mut points = Vec::new();
            for row in &table.rows {
                if table.cell(row, i)?.is_empty() {
                    continue;
                }
                points.push((table.number(row, update)?, table.number(row, i)?));
            }
            if !points.is_empty() {
                series.push((legend.to_string(), points));
            }
        }
        if series.is_empty() {
            diagnostics.missing.push(title);
        } else {
            diagnostics.panels.push(Panel { title: title.to_owned(), lines: series });
        }
    }
    Ok(diagnostics)
}

/// Sort key of a method: table position, name.
type MethodKey = (usize, String);

/// A scenario as the report tells scenarios apart: by its full config, through its hash, and
/// sorted by the paper's table order, K, N, then the hash.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct ScenarioId {
    /// Position in the paper's tables ([`scenario_key`]).
    order: usize,
    /// UAVs K.
    num_uavs: usize,
    /// Users N.
    num_users: usize,
    /// The readable name, `k{K}n{N}`.
    name: String,
    /// The [`scenario_hash`] of the full config.
    hash: String,
}

impl ScenarioId {
    fn of(config: &ScenarioConfig) -> Result<Self> {
        let (order, num_uavs, num_users) = scenario_key(config.num_uavs, config.num_users);
        Ok(ScenarioId { order, num_uavs, num_users, name: scenario_name(config), hash: scenario_hash(config)? })
    }

    /// `k4n100 (3fa2c1d0)`.
    fn label(&self) -> String {
        format!("{} ({})", self.name, self.hash)
    }
}

/// An evaluation found on disk.
#[derive(Debug, Clone)]
struct FoundEval {
    result: EvalResult,
    scenario: ScenarioId,
    /// The input directory it was found under (its number).
    input: usize,
    /// The evaluation file.
    file: PathBuf,
}

impl FoundEval {
    fn key(&self) -> (ScenarioId, MethodKey, u64) {
        (self.scenario.clone(), method_key(&self.result.method), self.result.seed)
    }

    /// The directory the evaluation lies in.
    fn dir(&self) -> &Path {
        self.file.parent().unwrap_or(Path::new("."))
    }

    /// What it is, for notes and errors: `greedy on k4n100 (3fa2c1d0), run seed 1`.
    fn describe(&self) -> String {
        format!("{} on {}, run seed {}", self.result.method, self.scenario.label(), self.result.seed)
    }

    /// The result without the fields that say how it was made (crate version, commit, kernels,
    /// threads): two evaluations with equal ones found the same.
    fn findings(&self) -> EvalResult {
        let mut r = self.result.clone();
        r.manifest.crate_version.clear();
        r.manifest.git_commit = None;
        r.manifest.isa = None;
        r.manifest.threads = 0;
        r
    }
}

/// A finished training run found on disk.
#[derive(Debug, Clone)]
struct TrainRun {
    config: TrainConfig,
    scenario: ScenarioId,
    /// The file hashes its manifest records (checkpoint, config, CSVs).
    sha256: Vec<(String, String)>,
    curve: Vec<CurvePoint>,
    diagnostics: Diagnostics,
    /// The input directory it was found under (its number).
    input: usize,
    dir: PathBuf,
}

impl TrainRun {
    fn method(&self) -> String {
        self.config.method_label()
    }

    fn single(&self) -> bool {
        self.config.ppo.actors == 1
    }

    fn key(&self) -> (ScenarioId, MethodKey, usize, u64) {
        (self.scenario.clone(), method_key(&self.method()), self.config.ppo.actors, self.config.seed)
    }

    fn describe(&self) -> String {
        format!(
            "the {} training on {} with {} actors, seed {}",
            self.method(),
            self.scenario.label(),
            self.config.ppo.actors,
            self.config.seed
        )
    }
}

/// Everything found under the input directories.
#[derive(Debug, Default)]
struct Found {
    /// Sorted by scenario, method and seed, one per key; all of one split.
    evals: Vec<FoundEval>,
    /// The split of every evaluation in the tables.
    split: Split,
    /// Sorted by scenario, method, actors and seed, one per key.
    trains: Vec<TrainRun>,
    /// The config of every scenario met.
    configs: BTreeMap<ScenarioId, ScenarioConfig>,
    /// The repeats merged, one line each.
    notes: Vec<String>,
}

impl Found {
    /// Every training run's input number and directory, for `mmdegat verify` commands.
    fn train_dirs(&self) -> impl Iterator<Item = (usize, &Path)> {
        self.trains.iter().map(|t| (t.input, t.dir.as_path()))
    }
}

/// Scans `dir`, which lies under input number `input`.
fn scan(dir: &Path, input: usize, found: &mut Found) -> Result<()> {
    let mut entries: Vec<PathBuf> =
        std::fs::read_dir(dir).map_err(io_err(dir))?.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            scan(&p, input, found)?;
        } else if p.file_name().and_then(|n| n.to_str()).is_some_and(is_eval_file) {
            let result: EvalResult = read_json(&p, "evaluation")?;
            let config = result.manifest.scenario.clone().ok_or_else(|| ExpError::Malformed {
                path: p.display().to_string(),
                what: "evaluation",
                message: "its manifest records no scenario, so it cannot be told from other scenarios of its size"
                    .into(),
            })?;
            let scenario = ScenarioId::of(&config)?;
            found.configs.entry(scenario.clone()).or_insert(config);
            found.evals.push(FoundEval { result, scenario, input, file: p });
        } else if p.file_name().is_some_and(|n| n == MANIFEST) {
            let m: Manifest = read_json(&p, "manifest")?;
            if let (true, Some(config)) = (m.command == "train", m.train_config) {
                let scenario = ScenarioId::of(&config.scenario)?;
                found.configs.entry(scenario.clone()).or_insert_with(|| config.scenario.clone());
                found.trains.push(TrainRun {
                    scenario,
                    sha256: m.sha256,
                    curve: read_episode_curve(&dir.join(EPISODES))?,
                    diagnostics: read_diagnostics(&dir.join(METRICS))?,
                    config,
                    input,
                    dir: dir.to_path_buf(),
                });
            }
        }
    }
    Ok(())
}

/// Sorts `items` by `key` (stably, so the first found comes first) and keeps one of each key:
/// a repeat that `same` finds equal to the kept one is dropped with a note, any other repeat is
/// a [`ExpError::Conflict`] naming both places.
fn merge_repeats<T, K: Ord>(
    items: &mut Vec<T>,
    key: impl Fn(&T) -> K,
    same: impl Fn(&T, &T) -> bool,
    place: impl Fn(&T) -> String,
    describe: impl Fn(&T) -> String,
    notes: &mut Vec<String>,
) -> Result<()> {
    items.sort_by_key(&key);
    let mut kept: Vec<T> = Vec::with_capacity(items.len());
    for item in items.drain(..) {
        match kept.last() {
            Some(last) if key(last) == key(&item) => {
                if !same(last, &item) {
                    return Err(ExpError::Conflict { first: place(last), second: place(&item), what: describe(&item) });
                }
                notes.push(format!(
                    "{} repeats {} ({}, same results): counted once",
                    place(&item),
                    place(last),
                    describe(&item)
                ));
            }
            _ => kept.push(item),
        }
    }
    *items = kept;
    Ok(())
}

/// How the report names directories in its `mmdegat verify` commands.
struct Places {
    /// The input directories, as given.
    inputs: Vec<PathBuf>,
    /// The directory paths are shown relative to (canonical), when it exists.
    base: Option<PathBuf>,
}

impl Places {
    /// `path` relative to the base when it lies under it (`.` for the base itself), else as
    /// given; quoted for a POSIX shell when it holds anything but letters, digits and `_.-/`.
    fn show(&self, path: &Path) -> String {
        let relative =
            self.base.as_ref().and_then(|b| Some(path.canonicalize().ok()?.strip_prefix(b).ok()?.to_path_buf()));
        let text = match relative {
            Some(r) if r.as_os_str().is_empty() => ".".to_owned(),
            Some(r) => r.display().to_string(),
            None => path.display().to_string(),
        };
        if text.chars().all(|c| c.is_ascii_alphanumeric() || "_.-/".contains(c)) {
            text
        } else {
            format!("'{}'", text.replace('\'', r"'\''"))
        }
    }

    /// `mmdegat verify` with, for each input, the deepest directory that holds all of `dirs`
    /// found under it (`dirs`: input number, directory).
    fn command<'a>(&self, dirs: impl Iterator<Item = (usize, &'a Path)>) -> String {
        let mut common: BTreeMap<usize, PathBuf> = BTreeMap::new();
        for (input, dir) in dirs {
            let shared = match common.get(&input) {
                Some(c) => c.components().zip(dir.components()).take_while(|(a, b)| a == b).map(|(a, _)| a).collect(),
                None => dir.to_path_buf(),
            };
            common.insert(input, shared);
        }
        let args: Vec<String> = common.values().map(|p| self.show(p)).collect();
        format!("mmdegat verify {}", args.join(" "))
    }

    /// Whether the report's only input is the `runs` directory beside it, the layout
    /// `reproduce` writes and `mmdegat verify` rebuilds the report from.
    fn is_reproduce_layout(&self) -> bool {
        match (&self.inputs[..], &self.base) {
            ([input], Some(base)) => input.canonicalize().is_ok_and(|i| i == base.join(super::plan::RUNS)),
            _ => false,
        }
    }
}

/// Scenario sort key: the paper's table order first (Table III, then IV), others after.
fn scenario_key(k: usize, n: usize) -> (usize, usize, usize) {
    let order = [(3, 100), (5, 100), (4, 100), (4, 150)];
    (order.iter().position(|&o| o == (k, n)).unwrap_or(order.len()), k, n)
}

/// The reference policies we evaluate beside the paper's methods, in table order. The paper has
/// no row for them, so their numbers are never set against the paper's.
const REFERENCES: [&str; 2] = ["random", "patrol"];

/// Method sort key: the paper's methods in table order, then [`REFERENCES`], then any other name.
fn method_key(name: &str) -> MethodKey {
    let reference = REFERENCES.iter().position(|&r| r == name).map(|i| Method::all().len() + i);
    (name.parse::<Method>().map(|m| m.order()).ok().or(reference).unwrap_or(usize::MAX), name.to_owned())
}

fn display_name(name: &str) -> String {
    match name {
        "random" => "Random (reference)".to_owned(),
        "patrol" => "Patrol (hand-written reference, not in the paper)".to_owned(),
        _ => name.parse::<Method>().map_or_else(|_| name.to_owned(), |m| m.paper_name().to_owned()),
    }
}

/// One (scenario, method) cell of the tables.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Scenario name, `k{K}n{N}`.
    pub scenario: String,
    /// The hash of the scenario's full config ([`scenario_hash`]): rows of one name and different
    /// hashes are different scenarios.
    pub scenario_hash: String,
    /// UAVs.
    pub num_uavs: usize,
    /// Users.
    pub num_users: usize,
    /// Method name.
    pub method: String,
    /// The layouts the evaluations were on (every row of a report has the same).
    pub split: Split,
    /// Run seeds, ascending.
    pub seeds: Vec<u64>,
    /// Fairness over seeds.
    pub fairness: Summary,
    /// Normalised efficiency over seeds.
    pub efficiency: Summary,
    /// Composite over seeds.
    pub composite: Summary,
    /// A learned method's (fairness, efficiency, composite) over seeds acting with sampled
    /// actions; `None` for the rule-based policies.
    pub sampled: Option<[Summary; 3]>,
    /// The paper's (fairness, efficiency, composite), if it reports this cell.
    pub paper: Option<[f64; 3]>,
}

impl Row {
    /// The scenario as the report shows it, `k4n100 (3fa2c1d0)`.
    pub fn label(&self) -> String {
        format!("{} ({})", self.scenario, self.scenario_hash)
    }
}

/// What `report` wrote.
#[derive(Debug, Clone)]
pub struct ReportOutcome {
    /// The table rows.
    pub rows: Vec<Row>,
    /// Files written, relative to the output directory.
    pub files: Vec<String>,
    /// One line per repeated evaluation or training run that was counted once (same results
    /// found twice), for the caller to print.
    pub notes: Vec<String>,
}

/// Aggregates every run under `inputs` into `out`, the evaluations of `split` (`None`: the one
/// split the inputs hold; inputs holding both are refused).
pub fn report(inputs: &[PathBuf], out: &Path, split: Option<Split>) -> Result<ReportOutcome> {
    build(inputs, out, out, split)
}

/// Aggregates every run under `inputs` into `out`, naming directories in the verify commands as
/// a report in `shown_from` would: `mmdegat verify` rebuilds a report elsewhere to compare it.
pub fn build(inputs: &[PathBuf], out: &Path, shown_from: &Path, split: Option<Split>) -> Result<ReportOutcome> {
    let mut found = Found::default();
    for (i, dir) in inputs.iter().enumerate() {
        scan(dir, i, &mut found)?;
    }
    let names = || inputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
    if found.evals.is_empty() {
        return Err(ExpError::NoRuns(names()));
    }
    found.split = keep_split(&mut found.evals, split, &names())?;
    let mut notes = Vec::new();
    merge_repeats(
        &mut found.evals,
        FoundEval::key,
        |a, b| a.findings() == b.findings(),
        |e| e.file.display().to_string(),
        FoundEval::describe,
        &mut notes,
    )?;
    // The same config trains to the same bytes, so equal configs with equal recorded hashes are
    // one run found twice; anything else under one key would pass for two seeds.
    merge_repeats(
        &mut found.trains,
        TrainRun::key,
        |a, b| a.config == b.config && a.sha256 == b.sha256,
        |t| t.dir.display().to_string(),
        TrainRun::describe,
        &mut notes,
    )?;
    found.notes = notes;
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    let mut files = Vec::new();

    write_atomic(&out.join(PER_SEED), per_seed_csv(&found.evals).as_bytes())?;
    files.push(PER_SEED.to_owned());

    let rows = table_rows(&found.evals);
    write_atomic(&out.join(SUMMARY), to_json(&rows)?.as_bytes())?;
    files.push(SUMMARY.to_owned());

    let stems = file_stems(&found);
    let pictures = draw_curves(&found, &stems, out)?;
    files.extend(pictures.iter().map(|(_, f)| f.clone()));
    let diagnostics = draw_diagnostics(&found, &stems, out)?;
    files.extend(diagnostics.iter().map(|d| d.file.clone()));
    let places = Places { inputs: inputs.to_vec(), base: shown_from.canonicalize().ok() };
    let md = markdown(&found, &rows, &pictures, &diagnostics, &places);
    write_atomic(&out.join(REPORT), md.as_bytes())?;
    files.push(REPORT.to_owned());
    Ok(ReportOutcome { rows, files, notes: found.notes })
}

/// Keeps the evaluations of one split: `split`, or the only one `evals` holds. Test and
/// validation numbers never share a table, so inputs holding both are refused unless a split is
/// named; a named split the inputs do not hold is refused too.
fn keep_split(evals: &mut Vec<FoundEval>, split: Option<Split>, inputs: &str) -> Result<Split> {
    let held: BTreeSet<Split> = evals.iter().map(|e| e.result.split).collect();
    let list = || held.iter().map(|s| s.name()).collect::<Vec<_>>().join(" and ");
    let split = match split {
        Some(s) if held.contains(&s) => s,
        Some(s) => {
            return Err(ExpError::Usage(format!("{inputs} hold no evaluation on the {s} split (only {})", list())))
        }
        None if held.len() == 1 => held.into_iter().next().unwrap_or_default(),
        None => {
            return Err(ExpError::Usage(format!(
                "{inputs} hold evaluations on the {} splits, which never share a table; give --split",
                list()
            )))
        }
    };
    evals.retain(|e| e.result.split == split);
    Ok(split)
}

/// The cells of an evaluation's [`PER_SEED`] row, one per [`PER_SEED_COLUMNS`] name.
fn per_seed_cells(f: &FoundEval) -> [String; PER_SEED_COLUMNS.len()] {
    let (e, s) = (&f.result, &f.result.summary);
    let sampled = |kpi: fn(&EvalSummary) -> &Summary| {
        e.sampled.as_ref().map_or_else(String::new, |x| kpi(&x.summary).mean.to_string())
    };
    [
        f.scenario.name.clone(),
        e.method.clone(),
        e.seed.to_string(),
        s.fairness.n.to_string(),
        s.fairness.mean.to_string(),
        s.efficiency.mean.to_string(),
        s.composite.mean.to_string(),
        s.reward.mean.to_string(),
        sampled(|x| &x.fairness),
        sampled(|x| &x.efficiency),
        sampled(|x| &x.composite),
        f.scenario.hash.clone(),
    ]
}

/// The contents of [`PER_SEED`]: its header and one row per evaluation, in the order given.
fn per_seed_csv(evals: &[FoundEval]) -> String {
    let mut csv = header(PER_SEED_COLUMNS);
    csv.push('\n');
    for f in evals {
        csv.push_str(&per_seed_cells(f).join(","));
        csv.push('\n');
    }
    csv
}

/// The part of a picture's file name that names each scenario: its readable name, with its hash
/// appended when another scenario of the report shares the name (so `curves_k4n100.svg` keeps its
/// name in the usual case and two configs of one size never write one file).
fn file_stems(found: &Found) -> BTreeMap<ScenarioId, String> {
    let mut by_name: BTreeMap<&str, usize> = BTreeMap::new();
    for id in found.configs.keys() {
        *by_name.entry(id.name.as_str()).or_default() += 1;
    }
    found
        .configs
        .keys()
        .map(|id| {
            let stem = if by_name[id.name.as_str()] > 1 { format!("{}_{}", id.name, id.hash) } else { id.name.clone() };
            (id.clone(), stem)
        })
        .collect()
}

/// The table rows of the (sorted, merged) evaluations: one per scenario and method.
fn table_rows(evals: &[FoundEval]) -> Vec<Row> {
    let mut rows = Vec::new();
    for group in evals.chunk_by(|a, b| a.scenario == b.scenario && a.result.method == b.result.method) {
        let (id, e) = (&group[0].scenario, &group[0].result);
        let runs: Vec<&EvalResult> = group.iter().map(|f| &f.result).collect();
        let of = |f: fn(&EvalResult) -> f64| Summary::of(&runs.iter().map(|e| f(e)).collect::<Vec<_>>());
        let sampled = runs.iter().all(|e| e.sampled.is_some()).then(|| {
            let of = |f: fn(&EvalSummary) -> f64| {
                Summary::of(&runs.iter().filter_map(|e| e.sampled.as_ref().map(|s| f(&s.summary))).collect::<Vec<_>>())
            };
            [of(|s| s.fairness.mean), of(|s| s.efficiency.mean), of(|s| s.composite.mean)]
        });
        rows.push(Row {
            scenario: id.name.clone(),
            scenario_hash: id.hash.clone(),
            num_uavs: e.num_uavs,
            num_users: e.num_users,
            method: e.method.clone(),
            split: e.split,
            seeds: runs.iter().map(|e| e.seed).collect(),
            fairness: of(|e| e.summary.fairness.mean),
            efficiency: of(|e| e.summary.efficiency.mean),
            composite: of(|e| e.summary.composite.mean),
            sampled,
            paper: paper::lookup(&id.name, &e.method).map(|p| [p.fairness, p.efficiency, p.composite]),
        });
    }
    rows
}

/// The moving-average window of the report's curves: a twentieth of the run, at least 1.
fn smoothing_window(len: usize) -> usize {
    (len / 20).max(1)
}

/// Trailing moving average of `xs` over `w` points (fewer at the start).
fn moving_average(xs: &[f64], w: usize) -> Vec<f64> {
    (0..xs.len())
        .map(|i| {
            let from = (i + 1).saturating_sub(w);
            xs[from..=i].iter().sum::<f64>() / (i + 1 - from) as f64
        })
        .collect()
}

/// Mean and min-max band over seeds of the curves, each first smoothed by a trailing moving
/// average, up to the shortest curve's length.
fn across_seeds(curves: &[&Vec<CurvePoint>]) -> Vec<CurvePoint> {
    let len = curves.iter().map(|c| c.len()).min().unwrap_or(0);
    let w = smoothing_window(len);
    let smooth: Vec<Vec<f64>> =
        curves.iter().map(|c| moving_average(&c[..len].iter().map(|p| p.mean).collect::<Vec<_>>(), w)).collect();
    (0..len)
        .map(|i| {
            let xs: Vec<f64> = smooth.iter().map(|c| c[i]).collect();
            band(curves[0][i].episode, &xs)
        })
        .collect()
}

/// `1 seed`, `2 seeds`.
fn seeds(n: usize) -> String {
    if n == 1 {
        "1 seed".to_owned()
    } else {
        format!("{n} seeds")
    }
}

/// Draws one curve picture per scenario and the Fig. 3 comparisons; returns (caption, file).
fn draw_curves(found: &Found, stems: &BTreeMap<ScenarioId, String>, out: &Path) -> Result<Vec<(String, String)>> {
    let mut by_scenario: BTreeMap<&ScenarioId, BTreeMap<MethodKey, Vec<&TrainRun>>> = BTreeMap::new();
    let mut single: BTreeMap<&ScenarioId, Vec<&TrainRun>> = BTreeMap::new();
    for t in &found.trains {
        if t.single() {
            if t.config.model.kind == crate::nn::ModelKind::MmDegat {
                single.entry(&t.scenario).or_default().push(t);
            }
        } else {
            by_scenario.entry(&t.scenario).or_default().entry(method_key(&t.method())).or_default().push(t);
        }
    }
    let mut pictures = Vec::new();
    for (id, methods) in &by_scenario {
        let (label, stem) = (id.label(), stems.get(*id).cloned().unwrap_or_else(|| id.name.clone()));
        let series: Vec<Series> = methods
            .iter()
            .map(|((_, m), runs)| Series {
                name: format!("{} ({})", display_name(m), seeds(runs.len())),
                points: across_seeds(&runs.iter().map(|r| &r.curve).collect::<Vec<_>>()),
            })
            .collect();
        // Dashed lines at the mean evaluation reward of the paper's rule-based baseline and of our
        // hand-written reference, where they were evaluated on this scenario.
        let refs: Vec<(String, f64)> = [("greedy", "Greedy"), ("patrol", "Patrol, not in the paper")]
            .into_iter()
            .filter_map(|(method, name)| {
                let rewards: Vec<f64> = found
                    .evals
                    .iter()
                    .filter(|e| e.result.method == method && e.scenario == **id)
                    .map(|e| e.result.summary.reward.mean)
                    .collect();
                (!rewards.is_empty())
                    .then(|| (format!("{name} (evaluation mean)"), rewards.iter().sum::<f64>() / rewards.len() as f64))
            })
            .collect();
        let file = format!("curves_{stem}.svg");
        let title = format!("{label}: training reward (moving average), mean over seeds, band min-max");
        curves(&series, &refs, &out.join(&file), &title)?;
        pictures.push((format!("Learning curves, {label}"), file));
        if let (Some(dist), Some(one)) = (methods.get(&method_key("mm-degat")), single.get(id)) {
            let actors = dist.first().map_or(0, |r| r.config.ppo.actors);
            let series = [
                Series {
                    name: format!("distributed, {actors} actors ({})", seeds(dist.len())),
                    points: across_seeds(&dist.iter().map(|r| &r.curve).collect::<Vec<_>>()),
                },
                Series {
                    name: format!("single environment ({})", seeds(one.len())),
                    points: across_seeds(&one.iter().map(|r| &r.curve).collect::<Vec<_>>()),
                },
            ];
            let file = format!("fig3_{stem}.svg");
            curves(&series, &[], &out.join(&file), &format!("{label}: MM-DEGAT, distributed vs single-env (Fig. 3)"))?;
            pictures.push((format!("Fig. 3 comparison, {label}"), file));
        }
    }
    Ok(pictures)
}

/// One training run's diagnostics picture.
#[derive(Debug, Clone)]
struct DiagnosticsPicture {
    scenario: ScenarioId,
    method: MethodKey,
    single: bool,
    seed: u64,
    file: String,
    /// The metrics the run does not log.
    missing: Vec<&'static str>,
}

/// The label of a training setup in file names and tables: the method, `-single` with one actor
/// (as `reproduce` names the Fig. 3 runs).
fn setup_name(method: &str, single: bool) -> String {
    if single {
        format!("{method}-single")
    } else {
        method.to_owned()
    }
}

/// Draws each training run's per-update diagnostics as small multiples,
/// `diagnostics_<scenario>_<method>_s<seed>.svg` (unique: the runs are one per key).
fn draw_diagnostics(
    found: &Found,
    stems: &BTreeMap<ScenarioId, String>,
    out: &Path,
) -> Result<Vec<DiagnosticsPicture>> {
    let mut pictures = Vec::new();
    for t in &found.trains {
        let stem = stems.get(&t.scenario).cloned().unwrap_or_else(|| t.scenario.name.clone());
        let name = setup_name(&t.method(), t.single());
        let file = format!("diagnostics_{stem}_{name}_s{}.svg", t.config.seed);
        let title = format!(
            "{} training on {}, seed {}, {}: per-update diagnostics",
            display_name(&t.method()),
            t.scenario.label(),
            t.config.seed,
            if t.single() { "1 actor".to_owned() } else { format!("{} actors", t.config.ppo.actors) }
        );
        small_multiples(&t.diagnostics.panels, &out.join(&file), &title, "update")?;
        pictures.push(DiagnosticsPicture {
            scenario: t.scenario.clone(),
            method: method_key(&t.method()),
            single: t.single(),
            seed: t.config.seed,
            file,
            missing: t.diagnostics.missing.clone(),
        });
    }
    Ok(pictures)
}

fn paper_cell(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "—".to_owned(), |x| format!("{x:.digits$}"))
}

/// Whether `paper` lies inside `ours`'s 95% CI.
fn inside(ours: &Summary, paper: f64) -> Option<bool> {
    ours.ci95.map(|ci| (ours.mean - paper).abs() <= ci)
}

/// How the scenarios that share a readable name differ: one line per name, listing for each of
/// its configs the fields whose values are not the same in all of them.
fn shared_names(configs: &BTreeMap<ScenarioId, ScenarioConfig>) -> Vec<String> {
    let mut by_name: BTreeMap<&str, Vec<(&ScenarioId, serde_json::Value)>> = BTreeMap::new();
    for (id, config) in configs {
        by_name.entry(id.name.as_str()).or_default().push((id, serde_json::to_value(config).unwrap_or_default()));
    }
    let mut lines = Vec::new();
    for (name, ids) in by_name.into_iter().filter(|(_, ids)| ids.len() > 1) {
        let fields: BTreeSet<&String> = ids
            .iter()
            .filter_map(|(_, v)| v.as_object())
            .flat_map(|o| o.keys())
            .filter(|k| ids.iter().any(|(_, v)| v.get(k.as_str()) != ids[0].1.get(k.as_str())))
            .collect();
        let each: Vec<String> = ids
            .iter()
            .map(|(id, v)| {
                let values: Vec<String> = fields
                    .iter()
                    .map(|f| format!("`{f}` {}", v.get(f.as_str()).map_or("-".to_owned(), |x| x.to_string())))
                    .collect();
                format!("{} has {}", id.label(), values.join(", "))
            })
            .collect();
        lines.push(format!("- {name}: {}.", each.join("; ")));
    }
    lines
}

fn markdown(
    found: &Found,
    rows: &[Row],
    pictures: &[(String, String)],
    diagnostics: &[DiagnosticsPicture],
    places: &Places,
) -> String {
    let mut md = String::from("# MM-DEGAT reproduction report\n\n");
    let _ = writeln!(
        md,
        "**Split: {}.** Every evaluation in this report is on {}. Validation numbers may have been looked \
         at to choose settings; test numbers are only reported (README, \"Splits\").\n",
        found.split,
        found.split.describe()
    );
    let _ = writeln!(
        md,
        "Built by `mmdegat report` from {} evaluations and {} finished training runs. Our numbers are \
         the mean ± 95% confidence interval (Student t) over run seeds of each seed's mean over its \
         evaluation episodes; the per-seed values are in `{PER_SEED}`. The paper's numbers (Tables III \
         and IV) are in their own columns, copied from the paper, never combined with ours. Random \
         (uniform random actions) and Patrol (each UAV circles a charging station) are reference \
         policies of ours: the paper has no rows for them.\n",
        found.evals.len(),
        found.trains.len()
    );
    let every = places.command(places.inputs.iter().enumerate().map(|(i, p)| (i, p.as_path())));
    let (command, rebuilds) = if places.is_reproduce_layout() {
        ("mmdegat verify .".to_owned(), ", run in this report's directory,")
    } else {
        (every, "")
    };
    let _ = writeln!(
        md,
        "**Verifying it.** `{command}`{rebuilds} re-runs every run behind this report from the config and \
         seed its manifest records, in a temporary directory, and compares every recorded SHA-256 \
         (checkpoints, configs, CSVs, evaluations){}; `--max-updates N` re-runs each training only up to \
         its last recorded checkpoint hash at or before update N. Under each table is the command for \
         the runs behind it.\n",
        if rebuilds.is_empty() { "" } else { ", then rebuilds this report and compares it too" }
    );
    // Every training table and picture is made of all the training runs.
    let trainings = places.command(found.train_dirs());
    let verify_trainings = |md: &mut String, before: &str| {
        if !found.trains.is_empty() {
            let _ = writeln!(md, "{before}Verify these training runs: `{trainings}`.");
        }
    };
    md.push_str("## Training budgets\n\n| Scenario | Method | Seeds | Actors | Episodes per actor | T_max (slots) | Network d_model | Image |\n|---|---|---|---|---|---|---|---|\n");
    let mut budgets: BTreeMap<(&ScenarioId, MethodKey, usize), (usize, &TrainConfig)> = BTreeMap::new();
    for t in &found.trains {
        let key = (&t.scenario, method_key(&t.method()), t.config.ppo.actors);
        budgets.entry(key).or_insert((0, &t.config)).0 += 1;
    }
    for ((id, (_, m), actors), (n, c)) in &budgets {
        let _ = writeln!(
            md,
            "| {} | {} | {n} | {actors} | {} | {} | {} | {}x{} |",
            id.label(),
            display_name(m),
            c.episodes,
            c.scenario.episode_slots,
            c.model.d_model,
            c.scenario.image_cells,
            c.scenario.image_cells
        );
    }
    verify_trainings(&mut md, "\n");
    let reduced = found.trains.iter().any(|t| {
        t.config.episodes < TABLE_II.episodes
            || t.config.ppo.actors < TABLE_II.actors && t.config.ppo.actors != 1
            || t.config.scenario.episode_slots < TABLE_II.episode_slots
            || t.config.model.d_model < TABLE_II.d_model
    });
    let _ = writeln!(
        md,
        "\nTable II trains for {} episodes with {} parallel environments, {}-slot episodes and the full networks.",
        TABLE_II.episodes, TABLE_II.actors, TABLE_II.episode_slots
    );
    if reduced {
        md.push_str(
            "**These runs used a smaller budget than Table II** (see the table above), so their numbers \
             are not expected to reach the paper's.\n",
        );
    }
    md.push_str(&departures_section(&found.trains));
    md.push_str(
        "\n## Results\n\nThe learned methods' main columns act with the Gaussian's **mean action** (the \
         deterministic policy), the same for every method. The `Comp. (sampled)` column evaluates the same checkpoints on \
         the same layouts with sampled actions, as the training episodes act; both are legitimate \
         readings of a stochastic policy, and `per_seed.csv` has all three KPIs of both.\n\n\
         A scenario is named by its size and the first 8 hex digits of the SHA-256 of its full config \
         (`k4n100 (3fa2c1d0)`): runs of one size with any other setting different (an altitude, an \
         episode length) are separate tables, never seeds of one row. The paper's columns go by size \
         alone.\n",
    );
    let shared = shared_names(&found.configs);
    if !shared.is_empty() {
        md.push_str("\nScenarios that share a name, and the settings in which they differ:\n\n");
        for line in shared {
            let _ = writeln!(md, "{line}");
        }
    }
    let spread = t_975(1) / 2.0;
    for table_rows in rows.chunk_by(|a, b| a.label() == b.label()) {
        let r = &table_rows[0];
        let table = paper::PAPER_ROWS
            .iter()
            .find(|p| p.scenario() == r.scenario)
            .map_or_else(|| "not in the paper".to_owned(), |p| format!("paper Table {}", p.table));
        let _ = writeln!(
            md,
            "\n### {} ({} UAVs, {} users; {table})\n\n| Method | Seeds | Fair. (ours) | Eff. (ours) | Comp. (ours) | Comp. (sampled) | Fair. (paper) | Eff. (paper) | Comp. (paper) |\n|---|---|---|---|---|---|---|---|---|",
            r.label(), r.num_uavs, r.num_users
        );
        for r in table_rows {
            let p = r.paper;
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                display_name(&r.method),
                r.seeds.len(),
                r.fairness.display(3),
                r.efficiency.display(4),
                r.composite.display(3),
                r.sampled.as_ref().map_or_else(|| "—".to_owned(), |x| x[2].display(3)),
                paper_cell(p.map(|v| v[0]), 3),
                paper_cell(p.map(|v| v[1]), 4),
                paper_cell(p.map(|v| v[2]), 3)
            );
        }
        if table_rows.iter().any(|r| r.seeds.len() < MIN_SEEDS_FOR_CI) {
            let _ = writeln!(
                md,
                "\n**Too few seeds for a CI to mean much** in the rows with fewer than {MIN_SEEDS_FOR_CI} seeds: \
                 with 2 the 95% CI reaches {spread:.2} times the gap between the two seeds to either side of \
                 their mean, with 1 there is none. Read those rows as the values of these runs, not as \
                 intervals that bound the method's."
            );
        }
        let evaluations = found.evals.iter().filter(|e| e.scenario.label() == r.label());
        let _ = writeln!(md, "\nVerify this table: `{}`.", places.command(evaluations.map(|e| (e.input, e.dir()))));
    }
    let learned = did_it_learn(found);
    if !learned.is_empty() {
        md.push_str(&learned);
        verify_trainings(&mut md, "\n");
    }
    let scores = claims::Scores::new(&seed_scores(&found.evals));
    md.push_str(&claims::markdown(&scores, fig3(found).as_ref()));
    md.push_str("\n## Where our numbers differ from the paper's\n\n");
    md.push_str(&differences(rows));
    md.push_str(
        "- The paper does not define E_max of eq. (19); we derive it from the config (one UAV hovering \
         and using all subchannels at the rate directly below it, `docs/PARAMETERS.md`), so our \
         normalised efficiency is on our scale, not necessarily the paper's.\n\n",
    );
    if !pictures.is_empty() {
        md.push_str(
            "## Learning curves\n\nAccumulated training reward per episode (the mean over actors), \
             smoothed by a trailing moving average over a twentieth of the run, averaged over seeds; \
             the band spans the seeds' minimum and maximum. Every method of one seed meets the same \
             sequence of layouts, so the curves share their ups and downs. The dashed lines are the \
             mean evaluation reward of Greedy and of the patrol reference, where evaluated. Fig. 3 of the paper \
             compares distributed training with single-environment training of MM-DEGAT.\n\n",
        );
        for (caption, file) in pictures {
            let _ = writeln!(md, "![{caption}]({file})\n");
        }
        verify_trainings(&mut md, "");
    }
    md.push_str(&diagnostics_section(diagnostics));
    md
}

/// The "Training diagnostics" section: what each picture shows, what some runs do not log, and
/// the links, one line per scenario and training setup.
fn diagnostics_section(pictures: &[DiagnosticsPicture]) -> String {
    if pictures.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "\n## Training diagnostics\n\nOne picture per training run, one panel per metric of `metrics.csv` \
         by PPO update: policy loss, value loss, approximate KL divergence between the policies before \
         and after the update, entropy of the action distribution, explained variance of the value \
         targets by the critic, and MM-DEGAT's fusion gate (the weights of the graph and the image).\n",
    );
    let mut missing: BTreeMap<(&'static str, String), usize> = BTreeMap::new();
    for p in pictures {
        for m in &p.missing {
            *missing.entry((m, display_name(&p.method.1))).or_default() += 1;
        }
    }
    if !missing.is_empty() {
        let listed: Vec<String> =
            missing.iter().map(|((m, method), n)| format!("{m} ({method}, {n} of its runs)")).collect();
        let gate = if missing.keys().any(|(m, _)| *m == "fusion gate") {
            " The fusion gate exists in MM-DEGAT alone; the other models leave its columns empty."
        } else {
            ""
        };
        let _ = writeln!(md, "\nNot logged, so not drawn: {}.{gate}", listed.join(", "));
    }
    md.push('\n');
    for group in pictures.chunk_by(|a, b| a.scenario == b.scenario && a.method == b.method && a.single == b.single) {
        let p = &group[0];
        let links: Vec<String> = group.iter().map(|p| format!("[seed {}]({})", p.seed, p.file)).collect();
        let _ = writeln!(
            md,
            "- {}, {}: {}",
            p.scenario.label(),
            display_name(&p.method.1) + if p.single { " (1 env)" } else { "" },
            links.join(", ")
        );
    }
    md
}

/// Every evaluation as a per-seed score for the paired contrasts ([`claims`]).
fn seed_scores(evals: &[FoundEval]) -> Vec<claims::SeedScore> {
    evals
        .iter()
        .map(|f| {
            let s = &f.result.summary;
            claims::SeedScore {
                scenario: f.scenario.label(),
                num_uavs: f.result.num_uavs,
                num_users: f.result.num_users,
                method: f.result.method.clone(),
                seed: f.result.seed,
                kpis: [s.fairness.mean, s.efficiency.mean, s.composite.mean],
            }
        })
        .collect()
}

/// The Fig. 3 runs as paired differences: per seed, the last tenth's training reward of MM-DEGAT
/// with several actors minus that with one, on the first scenario that has both.
fn fig3(found: &Found) -> Option<claims::Fig3> {
    let mm = |t: &&TrainRun| t.config.model.kind == crate::nn::ModelKind::MmDegat;
    let single = found.trains.iter().filter(mm).find(|t| t.single())?;
    let last = |t: &TrainRun| tenths(&t.curve).map(|(_, last)| last);
    let diffs: Vec<(u64, f64)> = found
        .trains
        .iter()
        .filter(mm)
        .filter(|t| t.single() && t.scenario == single.scenario)
        .filter_map(|s| {
            let d = found
                .trains
                .iter()
                .filter(mm)
                .find(|t| !t.single() && t.scenario == s.scenario && t.config.seed == s.config.seed)?;
            Some((s.config.seed, last(d)? - last(s)?))
        })
        .collect();
    (!diffs.is_empty()).then(|| claims::Fig3 { scenario: single.scenario.label(), diffs })
}

/// The mean reward of the first and of the last tenth of a training curve's episodes; `None`
/// under 10 episodes, where a tenth is less than one episode.
fn tenths(curve: &[CurvePoint]) -> Option<(f64, f64)> {
    let n = curve.len();
    let tenth = n / 10;
    let mean = |xs: &[CurvePoint]| xs.iter().map(|p| p.mean).sum::<f64>() / xs.len() as f64;
    (tenth > 0).then(|| (mean(&curve[..tenth]), mean(&curve[n - tenth..])))
}

/// A training setup's "did it learn?" numbers over its seeds.
#[derive(Debug, Clone, PartialEq)]
struct Learning {
    /// Seeds.
    seeds: usize,
    /// Mean over seeds of the first tenth's reward.
    first: f64,
    /// The seed band of the first tenth: its maximum minus its minimum over seeds.
    first_band: f64,
    /// Mean over seeds of the last tenth's reward.
    last: f64,
    /// Mean over seeds of each seed's last tenth minus its first.
    rise: f64,
    /// The seed band of the rise: its smallest and largest value over seeds.
    rise_band: (f64, f64),
    /// The verdict ([`learning`]).
    rose: bool,
}

/// The verdict on each seed's (first tenth, last tenth) of one training setup. It *rose* when
/// there are at least 2 seeds, every seed's last tenth lies above its first, and the mean rise
/// exceeds the seed band of the first tenth: a rise no larger than the spread between seeds where
/// they started could be that spread alone. One seed has no band, so it never rose clearly.
fn learning(pairs: &[(f64, f64)]) -> Learning {
    let n = pairs.len();
    let mean = |xs: &mut dyn Iterator<Item = f64>| xs.sum::<f64>() / n as f64;
    let lo_hi = |xs: &[f64]| {
        (xs.iter().copied().fold(f64::INFINITY, f64::min), xs.iter().copied().fold(f64::NEG_INFINITY, f64::max))
    };
    let firsts: Vec<f64> = pairs.iter().map(|p| p.0).collect();
    let rises: Vec<f64> = pairs.iter().map(|p| p.1 - p.0).collect();
    let (first_lo, first_hi) = lo_hi(&firsts);
    let rise_band = lo_hi(&rises);
    let rise = mean(&mut rises.iter().copied());
    let first_band = first_hi - first_lo;
    Learning {
        seeds: n,
        first: mean(&mut firsts.iter().copied()),
        first_band,
        last: mean(&mut pairs.iter().map(|p| p.1)),
        rise,
        rise_band,
        rose: n >= 2 && rise_band.0 > 0.0 && rise > first_band,
    }
}

/// The "did it learn?" table: per scenario and training setup, the training reward of the first
/// and the last tenth of each run's episodes, the rise and its seed band, and [`learning`]'s
/// verdict.
fn did_it_learn(found: &Found) -> String {
    // (scenario, method, single env) -> each seed's (first tenth, last tenth).
    type Setup<'a> = (&'a ScenarioId, MethodKey, bool);
    let mut groups: BTreeMap<Setup, Vec<(f64, f64)>> = BTreeMap::new();
    for t in &found.trains {
        if let Some(pair) = tenths(&t.curve) {
            groups.entry((&t.scenario, method_key(&t.method()), t.single())).or_default().push(pair);
        }
    }
    if groups.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "\n## Did it learn?\n\nTraining reward per episode (sampled actions, unscaled), mean over actors, \
         averaged over each run's first and last tenth of episodes, then over seeds. The seed band of \
         the first tenth is its maximum minus its minimum over seeds; the rise is each seed's last \
         tenth minus its first, with its smallest and largest value over seeds in brackets. The \
         verdict is *rose* when there are at least 2 seeds, every seed rose, and the mean rise exceeds \
         the seed band of the first tenth; otherwise *did not rise clearly* (always so with one seed, \
         which has no band).\n\n| Scenario | Method | Seeds | First tenth (seed band) | Last tenth | Rise [min, max over seeds] | Verdict |\n|---|---|---|---|---|---|---|\n",
    );
    for ((id, (_, method), single), pairs) in &groups {
        let l = learning(pairs);
        let _ = writeln!(
            md,
            "| {} | {}{} | {} | {:.2} ({:.2}) | {:.2} | {:+.2} [{:+.2}, {:+.2}] | {} |",
            id.label(),
            display_name(method),
            if *single { " (1 env)" } else { "" },
            l.seeds,
            l.first,
            l.first_band,
            l.last,
            l.rise,
            l.rise_band.0,
            l.rise_band.1,
            if l.rose { "rose" } else { "did not rise clearly" }
        );
    }
    md
}

/// The "settings that depart from the paper" section: every setting of `trains` that differs
/// from the paper's literal reading ([`paper::departures`]), with the methods whose runs use it
/// (empty without training runs).
fn departures_section(trains: &[TrainRun]) -> String {
    let mut seen: BTreeMap<(String, String, String), BTreeSet<MethodKey>> = BTreeMap::new();
    for t in trains {
        for d in paper::departures(&t.config) {
            seen.entry(d).or_default().insert(method_key(&t.method()));
        }
    }
    if trains.is_empty() {
        return String::new();
    }
    let all: BTreeSet<MethodKey> = trains.iter().map(|t| method_key(&t.method())).collect();
    let mut md = String::from(
        "\n## Settings that depart from the paper\n\nEvery setting of these training runs that has a literal \
         reading in the paper (Table II's PPO, the joint actor head with an unbounded mean, the team critic, \
         the running Jain index as the fairness reward, the paper's UAV node features) and differs from it, besides the budget \
         above. Each is a field of the runs' `config.json`; the README's \"Interpretations\" section says \
         why, with the measurements.\n\n",
    );
    if seen.is_empty() {
        md.push_str("None: these runs use the paper's literal settings.\n");
        return md;
    }
    md.push_str("| Setting | Paper | Ours | Methods |\n|---|---|---|---|\n");
    for ((field, paper, ours), methods) in &seen {
        let who = if *methods == all {
            "all".to_owned()
        } else {
            methods.iter().map(|(_, m)| display_name(m)).collect::<Vec<_>>().join(", ")
        };
        let _ = writeln!(md, "| `{field}` | {paper} | {ours} | {who} |");
    }
    md
}

/// Honest, computed statements of where ours and the paper's disagree. The ranking compares the
/// methods the paper has; the reference policies get a line of their own, set against our best
/// method only. The paper's values are counted against our CIs only in rows of at least
/// [`MIN_SEEDS_FOR_CI`] seeds.
fn differences(rows: &[Row]) -> String {
    let mut out = String::new();
    for group in rows.chunk_by(|a, b| a.label() == b.label()) {
        let s = group[0].label();
        let (references, these): (Vec<&Row>, Vec<&Row>) =
            group.iter().partition(|r| REFERENCES.contains(&r.method.as_str()));
        let best_ours = these.iter().max_by(|a, b| a.composite.mean.total_cmp(&b.composite.mean));
        let best_paper = these.iter().filter(|r| r.paper.is_some()).max_by(|a, b| {
            a.paper.map(|p| p[2]).partial_cmp(&b.paper.map(|p| p[2])).unwrap_or(std::cmp::Ordering::Equal)
        });
        if let Some(b) = best_ours {
            let _ = write!(
                out,
                "- {s}: our best composite among the paper's methods is {} ({:.3})",
                display_name(&b.method),
                b.composite.mean
            );
            match best_paper.and_then(|p| p.paper.map(|v| (p, v))) {
                Some((p, v)) if p.method == b.method => {
                    let _ = writeln!(out, "; the paper's best is the same method ({:.3}).", v[2]);
                }
                Some((p, v)) => {
                    let _ = writeln!(
                        out,
                        "; the paper's best is {} ({:.3}): **the ranking differs**.",
                        display_name(&p.method),
                        v[2]
                    );
                }
                None => {
                    let _ = writeln!(out, "; the paper reports no numbers for this scenario.");
                }
            }
        }
        let (mut within, mut outside, mut few) = (0, Vec::new(), 0);
        for r in &these {
            let Some(p) = r.paper else { continue };
            for (label, ours, theirs) in [
                ("fairness", &r.fairness, p[0]),
                ("efficiency", &r.efficiency, p[1]),
                ("composite", &r.composite, p[2]),
            ] {
                match inside(ours, theirs).filter(|_| r.seeds.len() >= MIN_SEEDS_FOR_CI) {
                    Some(true) => within += 1,
                    Some(false) => {
                        outside.push(format!("{} {label} {:+.3}", display_name(&r.method), ours.mean - theirs))
                    }
                    None => few += 1,
                }
            }
        }
        let counted = within + outside.len();
        if counted > 0 {
            let _ = write!(
                out,
                "  - The paper's value lies inside our 95% CI in {within} of {counted} cells with at least \
                 {MIN_SEEDS_FOR_CI} seeds"
            );
            if outside.is_empty() {
                out.push('.');
            } else {
                let _ = write!(out, "; outside it (ours minus paper): {}.", outside.join(", "));
            }
            if few > 0 {
                let _ = write!(out, " {few} cells of rows with fewer seeds are not counted.");
            }
            out.push('\n');
        } else if few > 0 {
            let _ = writeln!(
                out,
                "  - No CI comparison with the paper: each of our rows that the paper also reports has \
                 fewer than {MIN_SEEDS_FOR_CI} seeds, too few for our 95% CI to mean much."
            );
        }
        if best_ours.is_none() && !references.is_empty() {
            let _ = writeln!(out, "- {s}: no method of the paper was evaluated.");
        }
        if !references.is_empty() {
            let listed: Vec<String> = references
                .iter()
                .map(|r| {
                    let beside = match best_ours {
                        Some(b) if r.composite.mean > b.composite.mean => ", above our best method",
                        Some(_) => ", not above our best method",
                        None => "",
                    };
                    format!("{} {:.3}{beside}", display_name(&r.method), r.composite.mean)
                })
                .collect();
            let _ = writeln!(
                out,
                "  - Reference policies (the paper has no such rows, so they are not compared with its numbers), composite: {}.",
                listed.join("; ")
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::kpi::Kpis;
    use crate::experiment::evaluation::{EvalEpisode, SampledEval};
    use crate::experiment::run_csv::METRICS_COLUMNS;

    #[test]
    fn the_report_reads_every_diagnostic_and_the_curve_from_the_run_csvs_as_written() {
        let dir = std::env::temp_dir().join(format!("mmdegat-report-csvs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        crate::experiment::run_csv::tests::write_run_csvs(&dir);
        for (_, columns) in DIAGNOSTICS {
            for (name, _) in columns {
                assert!(METRICS_COLUMNS.contains(name), "{name} is not a column of {METRICS}");
            }
        }
        let d = read_diagnostics(&dir.join(METRICS)).unwrap();
        assert!(d.missing.is_empty(), "{:?}", d.missing);
        assert_eq!(d.panels.len(), DIAGNOSTICS.len());
        for (panel, (title, columns)) in d.panels.iter().zip(DIAGNOSTICS) {
            assert_eq!((panel.title.as_str(), panel.lines.len()), (title, columns.len()));
            for (_, points) in &panel.lines {
                assert_eq!(points.iter().map(|p| p.0).collect::<Vec<_>>(), [1.0, 2.0], "{title}: by update");
            }
        }
        // Each update finished one episode per actor, with rewards -3 and -1.
        let point = |episode| CurvePoint { episode, mean: -2.0, min: -3.0, max: -1.0 };
        assert_eq!(read_episode_curve(&dir.join(EPISODES)).unwrap(), [point(1), point(2)]);
        std::fs::write(dir.join(EPISODES), "update,actor,seed\n1,0,7\n").unwrap();
        let err = read_episode_curve(&dir.join(EPISODES)).unwrap_err().to_string();
        assert!(err.contains("episodes.csv") && err.contains("no `episode` column"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn per_seed_rows_have_a_cell_under_every_column_with_or_without_sampled_actions() {
        let scenario = ScenarioId::of(&ScenarioConfig::default()).unwrap();
        let kpis = Kpis { efficiency_bit_per_j: 900.0, efficiency_norm: 0.5, fairness: 0.75, composite: 0.625 };
        let episodes = vec![
            EvalEpisode { seed: 1, reward: -2.0, kpis, zone_blocked_moves: 0 },
            EvalEpisode { seed: 2, reward: -4.0, kpis, zone_blocked_moves: 0 },
        ];
        let summary = EvalSummary::of(&episodes);
        let rule = EvalResult {
            method: "greedy".into(),
            scenario: scenario.name.clone(),
            num_uavs: 4,
            num_users: 100,
            seed: 1,
            split: Split::Validation,
            episodes: episodes.clone(),
            summary,
            sampled: None,
            manifest: Manifest::new("eval", 1, 1),
        };
        // Test and validation evaluations never share a table.
        let test = EvalResult { split: Split::Test, ..rule.clone() };
        let both = || {
            [&rule, &test]
                .map(|r| FoundEval { result: r.clone(), scenario: scenario.clone(), input: 0, file: "e".into() })
                .to_vec()
        };
        let err = keep_split(&mut both(), None, "runs").unwrap_err().to_string();
        assert!(err.contains("validation and test") && err.contains("--split"), "{err}");
        let mut kept = both();
        assert_eq!(keep_split(&mut kept, Some(Split::Test), "runs").unwrap(), Split::Test);
        assert_eq!(kept.iter().map(|f| f.result.split).collect::<Vec<_>>(), [Split::Test]);
        let err = keep_split(&mut kept, Some(Split::Validation), "runs").unwrap_err().to_string();
        assert!(err.contains("no evaluation on the validation split (only test)"), "{err}");
        assert_eq!(keep_split(&mut kept, None, "runs").unwrap(), Split::Test, "the one split held");
        let learned =
            EvalResult { method: "mm-degat".into(), sampled: Some(SampledEval { episodes, summary }), ..rule.clone() };
        let found =
            |result| FoundEval { result, scenario: scenario.clone(), input: 0, file: PathBuf::from("eval.json") };
        let text = per_seed_csv(&[found(rule), found(learned)]);
        let table = CsvTable::parse(&text, Path::new(PER_SEED), "per-seed CSV");
        assert_eq!(table.header, PER_SEED_COLUMNS);
        assert_eq!(table.rows.len(), 2);
        for row in &table.rows {
            assert_eq!(row.len(), PER_SEED_COLUMNS.len(), "`{}`", row.join(","));
        }
        let cell = |row: usize, name: &str| table.rows[row][table.column(name).unwrap()].clone();
        assert_eq!((cell(0, "method"), cell(0, "sampled_composite")), ("greedy".into(), String::new()));
        assert_eq!((cell(1, "method"), cell(1, "sampled_composite")), ("mm-degat".into(), "0.625".into()));
        assert_eq!(
            (cell(1, "episodes"), cell(1, "reward"), cell(1, "scenario_hash")),
            ("2".into(), "-3".into(), scenario.hash)
        );
    }

    #[test]
    fn moving_average_is_trailing_and_shorter_at_the_start() {
        assert_eq!(moving_average(&[1.0, 3.0, 5.0, 7.0], 2), vec![1.0, 2.0, 4.0, 6.0]);
        assert_eq!(moving_average(&[2.0, 4.0], 1), vec![2.0, 4.0]);
        assert_eq!(smoothing_window(10), 1);
        assert_eq!(smoothing_window(120), 6);
    }

    #[test]
    fn verify_commands_name_the_deepest_shared_directory_per_input() {
        let places = Places { inputs: vec![PathBuf::from("a"), PathBuf::from("x")], base: None };
        let dirs = [(0, "a/k3n100/mm-degat/seed1"), (0, "a/k3n100/greedy/seed2"), (1, "x/k4n100/greedy/seed1")];
        let command = places.command(dirs.iter().map(|(i, d)| (*i, Path::new(d))));
        assert_eq!(command, "mmdegat verify a/k3n100 x/k4n100/greedy/seed1");
        // Outside the base, paths are shown as given, quoted when a shell would split them.
        assert_eq!(places.show(Path::new("my runs/it's")), r"'my runs/it'\''s'");
        assert_eq!(places.show(Path::new("/tmp/runs-1/k4_n.x")), "/tmp/runs-1/k4_n.x");
    }

    #[test]
    fn scenarios_sort_in_table_order_and_methods_as_in_the_paper() {
        let mut s = [(4, 150), (9, 9), (3, 100), (4, 100), (5, 100)];
        s.sort_by_key(|&(k, n)| scenario_key(k, n));
        assert_eq!(s, [(3, 100), (5, 100), (4, 100), (4, 150), (9, 9)]);
        let mut m = ["patrol", "other", "random", "greedy", "gcn-ppo", "mm-degat", "cnn-ppo", "degat-ppo"];
        m.sort_by_key(|n| method_key(n));
        assert_eq!(m, ["mm-degat", "degat-ppo", "cnn-ppo", "gcn-ppo", "greedy", "random", "patrol", "other"]);
    }

    /// A synthetic learning curve of `n` episodes: `f(episode)` plus a seed's `offset`.
    fn curve(n: usize, offset: f64, f: impl Fn(f64) -> f64) -> Vec<CurvePoint> {
        (1..=n)
            .map(|e| {
                let y = f(e as f64) + offset;
                CurvePoint { episode: e, mean: y, min: y, max: y }
            })
            .collect()
    }

    #[test]
    fn the_first_and_last_tenth_are_the_means_of_their_episodes() {
        // Rewards 1..=20: the first tenth is episodes 1-2 (mean 1.5), the last 19-20 (19.5).
        assert_eq!(tenths(&curve(20, 0.0, |e| e)), Some((1.5, 19.5)));
        assert_eq!(tenths(&curve(9, 0.0, |e| e)), None, "under 10 episodes a tenth is empty");
    }

    #[test]
    fn a_rise_counts_only_when_every_seed_rose_by_more_than_the_seeds_first_band() {
        let pairs = |curves: &[Vec<CurvePoint>]| curves.iter().map(|c| tenths(c).unwrap()).collect::<Vec<_>>();
        // Three seeds 1 apart at the start, each rising by 10 over 100 episodes (a tenth: 10 episodes).
        let rising: Vec<_> = [0.0, 0.5, 1.0].iter().map(|&o| curve(100, o, |e| e / 10.0)).collect();
        let l = learning(&pairs(&rising));
        // First tenth: episodes 1-10 of e/10, mean 0.55, plus the offsets' mean 0.5; last: 9.55 + 0.5.
        assert!((l.first - 1.05).abs() < 1e-12 && (l.last - 10.05).abs() < 1e-12, "{l:?}");
        assert!((l.first_band - 1.0).abs() < 1e-12 && (l.rise - 9.0).abs() < 1e-12, "{l:?}");
        assert!(l.rose, "{l:?}");
        // Flat curves rise by nothing: not a rise.
        let flat: Vec<_> = [0.0, 0.5, 1.0].iter().map(|&o| curve(100, o, |_| 3.0)).collect();
        assert!(!learning(&pairs(&flat)).rose);
        // Every seed rises by 0.9, but the seeds start 2 apart: within the band, not clear.
        let small: Vec<_> = [0.0, 2.0].iter().map(|&o| curve(100, o, |e| e / 100.0)).collect();
        let l = learning(&pairs(&small));
        assert!((l.rise - 0.9).abs() < 1e-12 && (l.first_band - 2.0).abs() < 1e-12, "{l:?}");
        assert!(!l.rose, "{l:?}");
        // One seed falling while the others rise a lot: not every seed rose.
        let mut mixed: Vec<_> = [0.0, 0.1].iter().map(|&o| curve(100, o, |e| e)).collect();
        mixed.push(curve(100, 0.0, |e| -e / 100.0));
        let l = learning(&pairs(&mixed));
        assert!(l.rise > l.first_band && l.rise_band.0 < 0.0 && !l.rose, "{l:?}");
        // One seed has no band: never a clear rise, however steep.
        assert!(!learning(&pairs(&rising[..1])).rose);
    }
}
