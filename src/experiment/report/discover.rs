//! The report's first stage: finding the runs. Every `eval.json` / `eval_*.json` and every
//! finished training run (its `manifest.json`, `episodes.csv` and `metrics.csv`) under the input
//! directories, in sorted order; the evaluations of one split kept; repeats merged (the same
//! results found twice count once, with a note) or refused (two different results under one
//! key).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::env::ScenarioConfig;
use crate::experiment::evaluation::EvalResult;
use crate::experiment::layout::{is_eval_file, EPISODES, MANIFEST, METRICS};
use crate::experiment::manifest::Manifest;
use crate::experiment::plot::Panel;
use crate::experiment::presets::{scenario_hash, scenario_name, Method};
use crate::experiment::run_csv::{CsvTable, UPDATE};
use crate::experiment::split::Split;
use crate::experiment::{io_err, read_json, ExpError, Result};
use crate::rl::TrainConfig;

/// Finds every evaluation and finished training run under `inputs`, keeps the evaluations of
/// `split` (`None`: the one split they hold) and merges repeats.
pub(super) fn discover(inputs: &[PathBuf], split: Option<Split>) -> Result<Found> {
    let mut found = Found::default();
    for (i, dir) in inputs.iter().enumerate() {
        scan(dir, i, &mut found)?;
    }
    let names = || inputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
    if found.evals.is_empty() {
        return Err(ExpError::NoRuns(names()));
    }
    found.split = keep_split(&mut found.evals, split, &names())?;
    attach_variants(&mut found);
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
    Ok(found)
}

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

pub(super) fn band(episode: usize, xs: &[f64]) -> CurvePoint {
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
pub(super) const DIAGNOSTICS: [(&str, &[(&str, &str)]); 6] = [
    ("policy loss", &[("policy_loss", "policy loss")]),
    ("value loss", &[("value_loss", "value loss")]),
    ("approx KL", &[("approx_kl", "approx KL")]),
    ("entropy", &[("entropy", "entropy")]),
    ("explained variance", &[("explained_variance", "explained variance")]),
    ("fusion gate", &[("gate_graph", "graph weight"), ("gate_image", "image weight")]),
];

/// A run's training diagnostics from its `metrics.csv`, by update.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Diagnostics {
    /// One panel per metric of [`DIAGNOSTICS`] the file logs (a column with at least one value).
    pub(super) panels: Vec<Panel>,
    /// The titles of the metrics it does not log.
    pub(super) missing: Vec<&'static str>,
}

/// Reads the per-update metrics of `metrics.csv` that the diagnostics picture shows. Columns are
/// found by their header names, so a file of an older layout gives the panels it can; an empty
/// cell (no gate for this model) is no point, and a cell that is not a number is an error.
pub(super) fn read_diagnostics(path: &Path) -> Result<Diagnostics> {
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
pub(super) type MethodKey = (usize, String);

/// A scenario as the report tells scenarios apart: by its full config, through its hash, and
/// sorted by the paper's table order, K, N, then the hash.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub(super) struct ScenarioId {
    /// Position in the paper's tables ([`scenario_key`]).
    pub(super) order: usize,
    /// UAVs K.
    pub(super) num_uavs: usize,
    /// Users N.
    pub(super) num_users: usize,
    /// The readable name, `k{K}n{N}`.
    pub(super) name: String,
    /// The [`scenario_hash`] of the full config.
    pub(super) hash: String,
    /// Whether it has no-fly zones: the paper's claims are judged on zone-free scenarios only,
    /// and zoned ones get the report's zone section ([`claims`](super::super::claims)).
    pub(super) zoned: bool,
}

impl ScenarioId {
    pub(super) fn of(config: &ScenarioConfig) -> Result<Self> {
        let (order, num_uavs, num_users) = scenario_key(config.num_uavs, config.num_users);
        Ok(ScenarioId {
            order,
            num_uavs,
            num_users,
            name: scenario_name(config),
            hash: scenario_hash(config)?,
            zoned: !config.no_fly_zones.is_empty(),
        })
    }

    /// `k4n100 (3fa2c1d0)`.
    pub(super) fn label(&self) -> String {
        format!("{} ({})", self.name, self.hash)
    }
}

/// An evaluation found on disk.
#[derive(Debug, Clone)]
pub(super) struct FoundEval {
    pub(super) result: EvalResult,
    pub(super) scenario: ScenarioId,
    /// The input directory it was found under (its number).
    pub(super) input: usize,
    /// The evaluation file.
    pub(super) file: PathBuf,
}

impl FoundEval {
    pub(super) fn key(&self) -> (ScenarioId, MethodKey, u64) {
        (self.scenario.clone(), method_key(&self.result.method), self.result.seed)
    }

    /// The directory the evaluation lies in.
    pub(super) fn dir(&self) -> &Path {
        self.file.parent().unwrap_or(Path::new("."))
    }

    /// What it is, for notes and errors: `greedy on k4n100 (3fa2c1d0), run seed 1`.
    pub(super) fn describe(&self) -> String {
        format!("{} on {}, run seed {}", self.result.method, self.scenario.label(), self.result.seed)
    }

    /// The result without the fields that say how it was made (crate version, commit, kernels,
    /// threads): two evaluations with equal ones found the same.
    pub(super) fn findings(&self) -> EvalResult {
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
pub(super) struct TrainRun {
    pub(super) config: TrainConfig,
    pub(super) scenario: ScenarioId,
    /// The file hashes its manifest records (checkpoint, config, CSVs).
    pub(super) sha256: Vec<(String, String)>,
    pub(super) curve: Vec<CurvePoint>,
    pub(super) diagnostics: Diagnostics,
    /// The input directory it was found under (its number).
    pub(super) input: usize,
    pub(super) dir: PathBuf,
}

impl TrainRun {
    pub(super) fn method(&self) -> String {
        self.config.method_label()
    }

    pub(super) fn single(&self) -> bool {
        self.config.ppo.actors == 1
    }

    pub(super) fn key(&self) -> (ScenarioId, MethodKey, usize, u64) {
        (self.scenario.clone(), method_key(&self.method()), self.config.ppo.actors, self.config.seed)
    }

    pub(super) fn describe(&self) -> String {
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
pub(super) struct Found {
    /// Sorted by scenario, method and seed, one per key; all of one split.
    pub(super) evals: Vec<FoundEval>,
    /// The split of every evaluation in the tables.
    pub(super) split: Split,
    /// Sorted by scenario, method, actors and seed, one per key.
    pub(super) trains: Vec<TrainRun>,
    /// The config of every scenario met.
    pub(super) configs: BTreeMap<ScenarioId, ScenarioConfig>,
    /// The repeats merged, one line each.
    pub(super) notes: Vec<String>,
}

impl Found {
    /// Every training run's input number and directory, for `mmdegat verify` commands.
    pub(super) fn train_dirs(&self) -> impl Iterator<Item = (usize, &Path)> {
        self.trains.iter().map(|t| (t.input, t.dir.as_path()))
    }
}

/// Scans `dir`, which lies under input number `input`.
pub(super) fn scan(dir: &Path, input: usize, found: &mut Found) -> Result<()> {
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

/// Whether two scenarios set the same task: equal in every field but those that shape only what
/// a policy is trained on or observes (the fairness reward, the difference reward, the velocity
/// features), which leave the physics, the layouts and the KPIs as they are.
fn same_task(a: &ScenarioConfig, b: &ScenarioConfig) -> bool {
    let a_as_b = ScenarioConfig {
        fairness_reward: b.fairness_reward,
        difference_reward: b.difference_reward,
        uav_velocity_features: b.uav_velocity_features,
        ..a.clone()
    };
    a_as_b == *b
}

/// Where each scenario met only by variants belongs: an ablation variant that undoes a reward or
/// observation setting of its preset (keep-links, running-fairness, no-velocity, paper-literal)
/// gets another [`scenario_hash`], yet meets its preset's layouts and KPIs, so it is reported in
/// the one scenario of `presets` (those with a method's plain run) that sets the same task.
/// Scenarios with no such home, or with two, stay as they are.
fn variant_homes(
    configs: &BTreeMap<ScenarioId, ScenarioConfig>,
    presets: &BTreeSet<ScenarioId>,
) -> BTreeMap<ScenarioId, ScenarioId> {
    let mut homes = BTreeMap::new();
    for (id, config) in configs.iter().filter(|(id, _)| !presets.contains(*id)) {
        let mut home = presets.iter().filter(|p| configs.get(*p).is_some_and(|c| same_task(config, c)));
        if let (Some(p), None) = (home.next(), home.next()) {
            homes.insert(id.clone(), p.clone());
        }
    }
    homes
}

/// Moves the runs of variants into their preset's scenario ([`variant_homes`]).
fn attach_variants(found: &mut Found) {
    let presets: BTreeSet<ScenarioId> =
        found.evals.iter().filter(|e| !e.result.method.contains('/')).map(|e| e.scenario.clone()).collect();
    let homes = variant_homes(&found.configs, &presets);
    for e in &mut found.evals {
        if let Some(home) = homes.get(&e.scenario) {
            e.scenario = home.clone();
        }
    }
    for t in &mut found.trains {
        if let Some(home) = homes.get(&t.scenario) {
            t.scenario = home.clone();
        }
    }
    found.configs.retain(|id, _| !homes.contains_key(id));
}

/// Sorts `items` by `key` (stably, so the first found comes first) and keeps one of each key:
/// a repeat that `same` finds equal to the kept one is dropped with a note, any other repeat is
/// a [`ExpError::Conflict`] naming both places.
pub(super) fn merge_repeats<T, K: Ord>(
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

/// Scenario sort key: the paper's table order first (Table III, then IV), others after.
pub(super) fn scenario_key(k: usize, n: usize) -> (usize, usize, usize) {
    let order = [(3, 100), (5, 100), (4, 100), (4, 150)];
    (order.iter().position(|&o| o == (k, n)).unwrap_or(order.len()), k, n)
}

/// The reference policies we evaluate beside the paper's methods, in table order. The paper has
/// no row for them, so their numbers are never set against the paper's.
pub(super) const REFERENCES: [&str; 2] = ["random", "patrol"];

/// Method sort key: the paper's methods in table order, then [`REFERENCES`], then any other name.
pub(super) fn method_key(name: &str) -> MethodKey {
    let reference = REFERENCES.iter().position(|&r| r == name).map(|i| Method::all().len() + i);
    (name.parse::<Method>().map(|m| m.order()).ok().or(reference).unwrap_or(usize::MAX), name.to_owned())
}

/// Keeps the evaluations of one split: `split`, or the only one `evals` holds. Test and
/// validation numbers never share a table, so inputs holding both are refused unless a split is
/// named; a named split the inputs do not hold is refused too.
pub(super) fn keep_split(evals: &mut Vec<FoundEval>, split: Option<Split>, inputs: &str) -> Result<Split> {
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

#[cfg(test)]
mod tests {
    use super::*;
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
    fn a_variant_that_changes_only_a_reward_or_observation_field_is_reported_in_its_presets_scenario() {
        use crate::env::{DifferenceReward, FairnessReward};
        let preset = ScenarioConfig {
            difference_reward: DifferenceReward::Reassociate,
            uav_velocity_features: true,
            ..ScenarioConfig::default()
        };
        let keep_links = ScenarioConfig { difference_reward: DifferenceReward::KeepLinks, ..preset.clone() };
        let literal = ScenarioConfig {
            fairness_reward: FairnessReward::Running,
            uav_velocity_features: false,
            ..keep_links.clone()
        };
        let higher = ScenarioConfig { uav_altitude_m: preset.uav_altitude_m + 20.0, ..keep_links.clone() };
        let id = |c: &ScenarioConfig| ScenarioId::of(c).unwrap();
        let configs: BTreeMap<ScenarioId, ScenarioConfig> =
            [&preset, &keep_links, &literal, &higher].into_iter().map(|c| (id(c), c.clone())).collect();
        assert_eq!(configs.len(), 4, "four hashes");
        let homes = variant_homes(&configs, &BTreeSet::from([id(&preset)]));
        assert_eq!(homes.get(&id(&keep_links)), Some(&id(&preset)));
        assert_eq!(homes.get(&id(&literal)), Some(&id(&preset)));
        assert_eq!(homes.get(&id(&higher)), None, "another altitude is another task");
        assert_eq!(homes.len(), 2);
        // With two scenarios that could be its home, a variant keeps its own.
        let twin = ScenarioConfig { fairness_reward: FairnessReward::Running, ..preset.clone() };
        let both = BTreeSet::from([id(&preset), id(&twin)]);
        let mut with_twin = configs.clone();
        with_twin.insert(id(&twin), twin);
        assert_eq!(variant_homes(&with_twin, &both).get(&id(&keep_links)), None);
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
}
