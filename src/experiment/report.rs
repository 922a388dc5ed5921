//! Aggregates finished run directories into `REPORT.md`, `per_seed.csv`, `summary.json` and
//! learning-curve SVGs.
//!
//! ```text
//! every eval.json under the inputs --> one row per (scenario, method, seed) = the mean over
//!     its evaluation episodes --> per_seed.csv --> mean ± 95% CI over seeds --> the tables
//! every finished training run (manifest.json + episodes.csv) --> mean reward over actors per
//!     episode --> per scenario and method, mean and min-max band over seeds --> curves_*.svg;
//!     MM-DEGAT with 1 actor against N actors --> fig3_*.svg
//! ```
//!
//! The paper's numbers ([`super::paper`]) sit in their own columns beside ours. Under each table
//! is the `mmdegat verify` command that re-checks the runs behind it ([`super::verify`]). Runs
//! are sorted by scenario, method and seed, no time is written, and the only paths are those
//! commands' directories, relative to the report's own directory when the runs lie under it
//! (as `reproduce` puts them), so the same run files give the same report bytes wherever the
//! tree lies.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::rl::TrainConfig;

use super::paper;
use super::plot::{curves, Series};
use super::presets::{scenario_name, Method};
use super::run::{EvalResult, EvalSummary, Manifest, EPISODES, EVAL, MANIFEST};
use super::stats::Summary;
use super::{io_err, read_json, read_text, to_json, write_atomic, ExpError, Result};

/// The report's Markdown file.
pub const REPORT: &str = "REPORT.md";
/// One row per scenario, method and seed.
pub const PER_SEED: &str = "per_seed.csv";
/// The aggregated table as JSON.
pub const SUMMARY: &str = "summary.json";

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

/// Reads `episodes.csv` into the mean, min and max reward over actors of each episode index.
pub fn read_episode_curve(path: &Path) -> Result<Vec<CurvePoint>> {
    let text = read_text(path)?;
    let bad = |line: &str| ExpError::Malformed {
        path: path.display().to_string(),
        what: "episodes CSV",
        message: format!("bad row `{line}`"),
    };
    let mut by_episode: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let episode: usize = f.get(2).and_then(|s| s.parse().ok()).ok_or_else(|| bad(line))?;
        let reward: f64 = f.get(4).and_then(|s| s.parse().ok()).ok_or_else(|| bad(line))?;
        by_episode.entry(episode + 1).or_default().push(reward);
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

/// A finished training run found on disk.
#[derive(Debug, Clone)]
struct TrainRun {
    config: TrainConfig,
    curve: Vec<CurvePoint>,
}

/// Sort key of a scenario: table position, K, N.
type ScenarioKey = (usize, usize, usize);
/// Sort key of a method: table position, name.
type MethodKey = (usize, String);

/// Everything found under the input directories.
#[derive(Debug, Default)]
struct Found {
    evals: Vec<EvalResult>,
    trains: Vec<TrainRun>,
    /// Where each evaluation lies: its scenario's name, the input it was found under, its
    /// directory (in scan order, not the sorted order of `evals`).
    eval_dirs: Vec<(String, usize, PathBuf)>,
    /// Where each training run lies: the input it was found under, its directory.
    train_dirs: Vec<(usize, PathBuf)>,
}

/// Scans `dir`, which lies under input number `input`.
fn scan(dir: &Path, input: usize, found: &mut Found) -> Result<()> {
    let mut entries: Vec<PathBuf> =
        std::fs::read_dir(dir).map_err(io_err(dir))?.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            scan(&p, input, found)?;
        } else if p.file_name().is_some_and(|n| n == EVAL) {
            let e: EvalResult = read_json(&p, "evaluation")?;
            found.eval_dirs.push((e.scenario.clone(), input, dir.to_path_buf()));
            found.evals.push(e);
        } else if p.file_name().is_some_and(|n| n == MANIFEST) {
            let m: Manifest = read_json(&p, "manifest")?;
            if let (true, Some(config)) = (m.command == "train", m.train_config) {
                let curve = read_episode_curve(&dir.join(EPISODES))?;
                found.trains.push(TrainRun { config, curve });
                found.train_dirs.push((input, dir.to_path_buf()));
            }
        }
    }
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
fn scenario_key(k: usize, n: usize) -> ScenarioKey {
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
    /// Scenario name.
    pub scenario: String,
    /// UAVs.
    pub num_uavs: usize,
    /// Users.
    pub num_users: usize,
    /// Method name.
    pub method: String,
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

/// What `report` wrote.
#[derive(Debug, Clone)]
pub struct ReportOutcome {
    /// The table rows.
    pub rows: Vec<Row>,
    /// Files written, relative to the output directory.
    pub files: Vec<String>,
}

/// Aggregates every run under `inputs` into `out`.
pub fn report(inputs: &[PathBuf], out: &Path) -> Result<ReportOutcome> {
    build(inputs, out, out)
}

/// Aggregates every run under `inputs` into `out`, naming directories in the verify commands as
/// a report in `shown_from` would: `mmdegat verify` rebuilds a report elsewhere to compare it.
pub fn build(inputs: &[PathBuf], out: &Path, shown_from: &Path) -> Result<ReportOutcome> {
    let mut found = Found::default();
    for (i, dir) in inputs.iter().enumerate() {
        scan(dir, i, &mut found)?;
    }
    if found.evals.is_empty() {
        let names: Vec<String> = inputs.iter().map(|p| p.display().to_string()).collect();
        return Err(ExpError::NoRuns(names.join(", ")));
    }
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    found.evals.sort_by(|a, b| {
        (scenario_key(a.num_uavs, a.num_users), method_key(&a.method), a.seed).cmp(&(
            scenario_key(b.num_uavs, b.num_users),
            method_key(&b.method),
            b.seed,
        ))
    });
    let mut files = Vec::new();

    let mut csv = String::from(
        "scenario,method,seed,episodes,fairness,efficiency,composite,reward,\
         sampled_fairness,sampled_efficiency,sampled_composite\n",
    );
    for e in &found.evals {
        let s = &e.summary;
        let sampled = e.sampled.as_ref().map_or_else(
            || ",,".to_owned(),
            |x| format!("{},{},{}", x.summary.fairness.mean, x.summary.efficiency.mean, x.summary.composite.mean),
        );
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{sampled}",
            e.scenario,
            e.method,
            e.seed,
            s.fairness.n,
            s.fairness.mean,
            s.efficiency.mean,
            s.composite.mean,
            s.reward.mean
        );
    }
    write_atomic(&out.join(PER_SEED), csv.as_bytes())?;
    files.push(PER_SEED.to_owned());

    let rows = table_rows(&found.evals);
    write_atomic(&out.join(SUMMARY), to_json(&rows)?.as_bytes())?;
    files.push(SUMMARY.to_owned());

    let pictures = draw_curves(&found, out)?;
    files.extend(pictures.iter().map(|(_, f)| f.clone()));
    let places = Places { inputs: inputs.to_vec(), base: shown_from.canonicalize().ok() };
    let md = markdown(&found, &rows, &pictures, &places);
    write_atomic(&out.join(REPORT), md.as_bytes())?;
    files.push(REPORT.to_owned());
    Ok(ReportOutcome { rows, files })
}

fn table_rows(evals: &[EvalResult]) -> Vec<Row> {
    let mut rows: Vec<Row> = Vec::new();
    for e in evals {
        let same = rows.last().is_some_and(|r| r.scenario == e.scenario && r.method == e.method);
        if !same {
            rows.push(Row {
                scenario: e.scenario.clone(),
                num_uavs: e.num_uavs,
                num_users: e.num_users,
                method: e.method.clone(),
                seeds: Vec::new(),
                fairness: Summary::of(&[]),
                efficiency: Summary::of(&[]),
                composite: Summary::of(&[]),
                sampled: None,
                paper: paper::lookup(e.num_uavs, e.num_users, &e.method)
                    .map(|p| [p.fairness, p.efficiency, p.composite]),
            });
        }
        if let Some(r) = rows.last_mut() {
            r.seeds.push(e.seed);
        }
    }
    for r in &mut rows {
        let of = |f: fn(&EvalResult) -> f64| {
            let xs: Vec<f64> =
                evals.iter().filter(|e| e.scenario == r.scenario && e.method == r.method).map(f).collect();
            Summary::of(&xs)
        };
        r.fairness = of(|e| e.summary.fairness.mean);
        r.efficiency = of(|e| e.summary.efficiency.mean);
        r.composite = of(|e| e.summary.composite.mean);
        let runs: Vec<&EvalResult> =
            evals.iter().filter(|e| e.scenario == r.scenario && e.method == r.method).collect();
        if runs.iter().all(|e| e.sampled.is_some()) {
            let of = |f: fn(&EvalSummary) -> f64| {
                Summary::of(&runs.iter().filter_map(|e| e.sampled.as_ref().map(|s| f(&s.summary))).collect::<Vec<_>>())
            };
            r.sampled = Some([of(|s| s.fairness.mean), of(|s| s.efficiency.mean), of(|s| s.composite.mean)]);
        }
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

/// Draws one curve picture per scenario and the Fig. 3 comparisons; returns (caption, file).
fn draw_curves(found: &Found, out: &Path) -> Result<Vec<(String, String)>> {
    let mut by_scenario: BTreeMap<ScenarioKey, BTreeMap<MethodKey, Vec<&TrainRun>>> = BTreeMap::new();
    let mut single: BTreeMap<ScenarioKey, Vec<&TrainRun>> = BTreeMap::new();
    for t in &found.trains {
        let s = &t.config.scenario;
        let key = scenario_key(s.num_uavs, s.num_users);
        if t.config.ppo.actors == 1 {
            if t.config.model.kind == crate::nn::ModelKind::MmDegat {
                single.entry(key).or_default().push(t);
            }
        } else {
            by_scenario.entry(key).or_default().entry(method_key(t.config.model.kind.name())).or_default().push(t);
        }
    }
    let mut pictures = Vec::new();
    for (key, methods) in &by_scenario {
        let name = format!("k{}n{}", key.1, key.2);
        let series: Vec<Series> = methods
            .iter()
            .map(|((_, m), runs)| Series {
                name: format!("{} ({} seeds)", display_name(m), runs.len()),
                points: across_seeds(&runs.iter().map(|r| &r.curve).collect::<Vec<_>>()),
            })
            .collect();
        // Dashed lines at the mean evaluation reward of the paper's rule-based baseline and of our
        // hand-written ceiling, where they were evaluated on this scenario.
        let refs: Vec<(String, f64)> = [("greedy", "Greedy"), ("patrol", "Patrol, not in the paper")]
            .into_iter()
            .filter_map(|(method, label)| {
                let rewards: Vec<f64> = found
                    .evals
                    .iter()
                    .filter(|e| e.method == method && e.scenario == name)
                    .map(|e| e.summary.reward.mean)
                    .collect();
                (!rewards.is_empty())
                    .then(|| (format!("{label} (evaluation mean)"), rewards.iter().sum::<f64>() / rewards.len() as f64))
            })
            .collect();
        let file = format!("curves_{name}.svg");
        let title = format!("{name}: training reward (moving average), mean over seeds, band min-max");
        curves(&series, &refs, &out.join(&file), &title)?;
        pictures.push((format!("Learning curves, {name}"), file));
        if let (Some(dist), Some(one)) = (methods.get(&method_key("mm-degat")), single.get(key)) {
            let actors = dist.first().map_or(0, |r| r.config.ppo.actors);
            let series = [
                Series {
                    name: format!("distributed, {actors} actors ({} seeds)", dist.len()),
                    points: across_seeds(&dist.iter().map(|r| &r.curve).collect::<Vec<_>>()),
                },
                Series {
                    name: format!("single environment ({} seeds)", one.len()),
                    points: across_seeds(&one.iter().map(|r| &r.curve).collect::<Vec<_>>()),
                },
            ];
            let file = format!("fig3_{name}.svg");
            curves(&series, &[], &out.join(&file), &format!("{name}: MM-DEGAT, distributed vs single-env (Fig. 3)"))?;
            pictures.push((format!("Fig. 3 comparison, {name}"), file));
        }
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

fn markdown(found: &Found, rows: &[Row], pictures: &[(String, String)], places: &Places) -> String {
    let mut md = String::from("# MM-DEGAT reproduction report\n\n");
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
    let trainings = places.command(found.train_dirs.iter().map(|(i, d)| (*i, d.as_path())));
    let verify_trainings = |md: &mut String, before: &str| {
        if !found.train_dirs.is_empty() {
            let _ = writeln!(md, "{before}Verify these training runs: `{trainings}`.");
        }
    };
    md.push_str("## Training budgets\n\n| Scenario | Method | Seeds | Actors | Episodes per actor | T_max (slots) | Network d_model | Image |\n|---|---|---|---|---|---|---|---|\n");
    let mut budgets: BTreeMap<(ScenarioKey, MethodKey, usize), (usize, &TrainConfig)> = BTreeMap::new();
    for t in &found.trains {
        let s = &t.config.scenario;
        let key = (scenario_key(s.num_uavs, s.num_users), method_key(t.config.model.kind.name()), t.config.ppo.actors);
        budgets.entry(key).or_insert((0, &t.config)).0 += 1;
    }
    for ((_, (_, m), actors), (n, c)) in &budgets {
        let _ = writeln!(
            md,
            "| {} | {} | {n} | {actors} | {} | {} | {} | {}x{} |",
            scenario_name(&c.scenario),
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
        t.config.episodes < 2500
            || t.config.ppo.actors < 15 && t.config.ppo.actors != 1
            || t.config.scenario.episode_slots < 500
            || t.config.model.d_model < 256
    });
    md.push_str(
        "\nTable II trains for 2500 episodes with 15 parallel environments, 500-slot episodes and the full networks.\n",
    );
    if reduced {
        md.push_str(
            "**These runs used a smaller budget than Table II** (see the table above), so their numbers \
             are not expected to reach the paper's.\n",
        );
    }
    md.push_str(
        "\n## Results\n\nThe learned methods' main columns act with the Gaussian's **mean action** (the \
         deterministic policy). That choice was fixed before any run of this version was evaluated, and it \
         is the same for every method. The `Comp. (sampled)` column evaluates the same checkpoints on \
         the same layouts with sampled actions, as the training episodes act; both are legitimate \
         readings of a stochastic policy, and `per_seed.csv` has all three KPIs of both.\n",
    );
    for table_rows in rows.chunk_by(|a, b| a.scenario == b.scenario) {
        let r = &table_rows[0];
        let table = paper::PAPER_ROWS
            .iter()
            .find(|p| p.num_uavs == r.num_uavs && p.num_users == r.num_users)
            .map_or_else(|| "not in the paper".to_owned(), |p| format!("paper Table {}", p.table));
        let _ = writeln!(
            md,
            "\n### {} ({} UAVs, {} users; {table})\n\n| Method | Seeds | Fair. (ours) | Eff. (ours) | Comp. (ours) | Comp. (sampled) | Fair. (paper) | Eff. (paper) | Comp. (paper) |\n|---|---|---|---|---|---|---|---|---|",
            r.scenario, r.num_uavs, r.num_users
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
        let evaluations = found.eval_dirs.iter().filter(|(s, _, _)| *s == r.scenario);
        let _ =
            writeln!(md, "\nVerify this table: `{}`.", places.command(evaluations.map(|(_, i, d)| (*i, d.as_path()))));
    }
    let learned = did_it_learn(found);
    if !learned.is_empty() {
        md.push_str(&learned);
        verify_trainings(&mut md, "\n");
    }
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
    md
}

/// The mean of the curve's episode means over `range` (episode indices).
fn mean_over(curve: &[CurvePoint], range: std::ops::Range<usize>) -> f64 {
    let xs = &curve[range];
    xs.iter().map(|p| p.mean).sum::<f64>() / xs.len().max(1) as f64
}

/// The "did it learn?" table: per training setup, the training reward of the first and the last
/// tenth of each run's episodes, over seeds. It rose when every seed's last tenth lies above its
/// first tenth and the mean rise exceeds the seeds' band of the first tenth (max minus min), so a
/// rise within the spread between seeds does not count.
fn did_it_learn(found: &Found) -> String {
    // (scenario, method, single env) -> (row label, each seed's (first tenth, last tenth)).
    type Group = (String, Vec<(f64, f64)>);
    let mut groups: BTreeMap<(ScenarioKey, MethodKey, bool), Group> = BTreeMap::new();
    for t in &found.trains {
        let (s, n) = (&t.config.scenario, t.curve.len());
        if n < 10 {
            continue;
        }
        let tenth = n / 10;
        let single = t.config.ppo.actors == 1;
        let name = t.config.model.kind.name();
        let label = format!("| {} | {}{} ", scenario_name(s), display_name(name), if single { " (1 env)" } else { "" });
        let key = (scenario_key(s.num_uavs, s.num_users), method_key(name), single);
        let entry = groups.entry(key).or_insert((label, Vec::new()));
        entry.1.push((mean_over(&t.curve, 0..tenth), mean_over(&t.curve, n - tenth..n)));
    }
    if groups.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "\n## Did it learn?\n\nTraining reward per episode (sampled actions, unscaled), mean over actors, \
         averaged over each run's first and last tenth of episodes; mean ± 95% CI over seeds. *Rose* \
         means every seed's last tenth is above its first and the mean rise exceeds the seeds' band \
         (max - min) of the first tenth.\n\n| Scenario | Method | Seeds | First tenth | Last tenth | Rise | Rose? |\n|---|---|---|---|---|---|---|\n",
    );
    for (label, pairs) in groups.values() {
        let first: Vec<f64> = pairs.iter().map(|p| p.0).collect();
        let last: Vec<f64> = pairs.iter().map(|p| p.1).collect();
        let rise: Vec<f64> = pairs.iter().map(|p| p.1 - p.0).collect();
        let band = first.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - first.iter().copied().fold(f64::INFINITY, f64::min);
        let mean_rise = rise.iter().sum::<f64>() / rise.len() as f64;
        let rose = rise.iter().all(|&r| r > 0.0) && mean_rise > band;
        let _ = writeln!(
            md,
            "{label}| {} | {} | {} | {} | {} |",
            pairs.len(),
            Summary::of(&first).display(2),
            Summary::of(&last).display(2),
            Summary::of(&rise).display(2),
            if rose { "yes" } else { "no" }
        );
    }
    md
}

/// Honest, computed statements of where ours and the paper's disagree. The ranking compares the
/// methods the paper has; the reference policies get a line of their own, set against our best
/// method only.
fn differences(rows: &[Row]) -> String {
    let mut out = String::new();
    let mut scenarios: Vec<&str> = rows.iter().map(|r| r.scenario.as_str()).collect();
    scenarios.dedup();
    for s in scenarios {
        let (references, these): (Vec<&Row>, Vec<&Row>) =
            rows.iter().filter(|r| r.scenario == s).partition(|r| REFERENCES.contains(&r.method.as_str()));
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
        let (mut within, mut outside, mut no_ci) = (0, Vec::new(), 0);
        for r in &these {
            let Some(p) = r.paper else { continue };
            for (label, ours, theirs) in [
                ("fairness", &r.fairness, p[0]),
                ("efficiency", &r.efficiency, p[1]),
                ("composite", &r.composite, p[2]),
            ] {
                match inside(ours, theirs) {
                    Some(true) => within += 1,
                    Some(false) => {
                        outside.push(format!("{} {label} {:+.3}", display_name(&r.method), ours.mean - theirs))
                    }
                    None => no_ci += 1,
                }
            }
        }
        if within + outside.len() + no_ci > 0 {
            let _ = write!(
                out,
                "  - The paper's value lies inside our 95% CI in {within} of {} cells",
                within + outside.len() + no_ci
            );
            if no_ci > 0 {
                let _ = write!(out, " ({no_ci} without a CI: one seed)");
            }
            if outside.is_empty() {
                out.push_str(".\n");
            } else {
                let _ = writeln!(out, "; outside it (ours minus paper): {}.", outside.join(", "));
            }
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
}
