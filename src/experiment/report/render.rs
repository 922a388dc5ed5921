//! The report's third stage: the found runs and the aggregated data written out. `REPORT.md`
//! (the tables, the claims, the differences from the paper, the verify commands under each
//! table), the learning-curve and Fig. 3 SVGs, and one diagnostics SVG per training run.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::aggregate::{across_seeds, fig3, inside, learning, seed_scores, tenths, Row};
use super::discover::{method_key, Found, MethodKey, ScenarioId, TrainRun, REFERENCES};
use super::{MIN_SEEDS_FOR_CI, PER_SEED};
use crate::env::ScenarioConfig;
use crate::experiment::claims;
use crate::experiment::paper::{self, TABLE_II};
use crate::experiment::plot::{curves, small_multiples, Series};
use crate::experiment::presets::Method;
use crate::experiment::stats::t_975;
use crate::experiment::Result;
use crate::rl::TrainConfig;

/// The report's prose, kept apart from the code that fills in the numbers (see its first lines).
const PROSE: &str = include_str!("prose.md");

/// Section `name` of [`PROSE`] with each `{key}` of `fields` filled: its paragraphs, the lines of
/// each joined by single spaces, separated by blank lines, without a trailing newline.
///
/// # Panics
/// If the section does not exist (a mistake in this file, caught by the report tests).
fn prose(name: &str, fields: &[(&str, &str)]) -> String {
    let marker = format!("\n@@ {name}\n");
    let start = PROSE.find(&marker).unwrap_or_else(|| panic!("prose.md has no section `{name}`")) + marker.len();
    let body = &PROSE[start..];
    let body = &body[..body.find("\n@@ ").unwrap_or(body.len())];
    let text = body
        .trim()
        .split("\n\n")
        .map(|paragraph| paragraph.lines().map(str::trim).collect::<Vec<_>>().join(" "))
        .collect::<Vec<_>>()
        .join("\n\n");
    fields.iter().fold(text, |text, (key, value)| text.replace(&format!("{{{key}}}"), value))
}

/// How the report names directories in its `mmdegat verify` commands.
pub(super) struct Places {
    /// The input directories, as given.
    pub(super) inputs: Vec<PathBuf>,
    /// The directory paths are shown relative to (canonical), when it exists.
    pub(super) base: Option<PathBuf>,
}

impl Places {
    /// `path` relative to the base when it lies under it (`.` for the base itself), else as
    /// given; quoted for a POSIX shell when it holds anything but letters, digits and `_.-/`.
    pub(super) fn show(&self, path: &Path) -> String {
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
    pub(super) fn command<'a>(&self, dirs: impl Iterator<Item = (usize, &'a Path)>) -> String {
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
    pub(super) fn is_reproduce_layout(&self) -> bool {
        match (&self.inputs[..], &self.base) {
            ([input], Some(base)) => input.canonicalize().is_ok_and(|i| i == base.join(crate::experiment::plan::RUNS)),
            _ => false,
        }
    }
}

pub(super) fn display_name(name: &str) -> String {
    match name {
        "random" => "Random (reference)".to_owned(),
        "patrol" => "Patrol (hand-written reference, not in the paper)".to_owned(),
        _ => name.parse::<Method>().map_or_else(|_| name.to_owned(), |m| m.paper_name().to_owned()),
    }
}

/// The part of a picture's file name that names each scenario: its readable name, with its hash
/// appended when another scenario of the report shares the name (so `curves_k4n100.svg` keeps its
/// name in the usual case and two configs of one size never write one file).
pub(super) fn file_stems(found: &Found) -> BTreeMap<ScenarioId, String> {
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

/// `1 seed`, `2 seeds`.
pub(super) fn seeds(n: usize) -> String {
    if n == 1 {
        "1 seed".to_owned()
    } else {
        format!("{n} seeds")
    }
}

/// Draws one curve picture per scenario and the Fig. 3 comparisons; returns (caption, file).
pub(super) fn draw_curves(
    found: &Found,
    stems: &BTreeMap<ScenarioId, String>,
    out: &Path,
) -> Result<Vec<(String, String)>> {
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
pub(super) struct DiagnosticsPicture {
    pub(super) scenario: ScenarioId,
    pub(super) method: MethodKey,
    pub(super) single: bool,
    pub(super) seed: u64,
    pub(super) file: String,
    /// The metrics the run does not log.
    pub(super) missing: Vec<&'static str>,
}

/// The label of a training setup in file names, as `reproduce` names its run directories: the
/// method with a variant's `/` spelled `-` (`mm-degat/no-index` -> `mm-degat-no-index`: a `/`
/// would be a directory), and `-single` with one actor (the Fig. 3 runs).
pub(super) fn setup_name(method: &str, single: bool) -> String {
    let method = method.replace('/', "-");
    if single {
        format!("{method}-single")
    } else {
        method
    }
}

/// Draws each training run's per-update diagnostics as small multiples,
/// `diagnostics_<scenario>_<method>_s<seed>.svg` (unique: the runs are one per key).
pub(super) fn draw_diagnostics(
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

pub(super) fn paper_cell(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "—".to_owned(), |x| format!("{x:.digits$}"))
}

/// How the scenarios that share a readable name differ: one line per name, listing for each of
/// its configs the fields whose values are not the same in all of them.
pub(super) fn shared_names(configs: &BTreeMap<ScenarioId, ScenarioConfig>) -> Vec<String> {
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

pub(super) fn markdown(
    found: &Found,
    rows: &[Row],
    pictures: &[(String, String)],
    diagnostics: &[DiagnosticsPicture],
    places: &Places,
) -> String {
    let mut md = String::from("# MM-DEGAT reproduction report\n\n");
    let (split, layouts) = (found.split.to_string(), found.split.describe().to_string());
    let _ = writeln!(md, "{}\n", prose("split", &[("split", &split), ("layouts", &layouts)]));
    let (evaluations, trainings) = (found.evals.len().to_string(), found.trains.len().to_string());
    let counts = [("evaluations", evaluations.as_str()), ("trainings", &trainings), ("per_seed", PER_SEED)];
    let _ = writeln!(md, "{}\n", prose("built", &counts));
    let every = places.command(places.inputs.iter().enumerate().map(|(i, p)| (i, p.as_path())));
    let (command, rebuilds) = if places.is_reproduce_layout() {
        ("mmdegat verify .".to_owned(), ", run in this report's directory,")
    } else {
        (every, "")
    };
    let and_report = if rebuilds.is_empty() { "" } else { ", then rebuilds this report and compares it too" };
    let fields = [("command", command.as_str()), ("run_here", rebuilds), ("and_report", and_report)];
    let _ = writeln!(md, "{}\n", prose("verifying", &fields));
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
    let table_ii = [TABLE_II.episodes, TABLE_II.actors, TABLE_II.episode_slots].map(|n| n.to_string());
    let fields = [("episodes", table_ii[0].as_str()), ("actors", &table_ii[1]), ("slots", &table_ii[2])];
    let _ = writeln!(md, "\n{}", prose("table_ii", &fields));
    if reduced {
        let _ = writeln!(md, "{}", prose("reduced", &[]));
    }
    md.push_str(&departures_section(&found.trains));
    let _ = writeln!(md, "\n{}", prose("results", &[]));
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
            let (min_seeds, spread) = (MIN_SEEDS_FOR_CI.to_string(), format!("{spread:.2}"));
            let _ = writeln!(md, "\n{}", prose("few_seeds", &[("min_seeds", &min_seeds), ("spread", &spread)]));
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
    let _ = writeln!(md, "{}\n", prose("e_max", &[]));
    if !pictures.is_empty() {
        let _ = writeln!(md, "{}\n", prose("curves", &[]));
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
pub(super) fn diagnostics_section(pictures: &[DiagnosticsPicture]) -> String {
    if pictures.is_empty() {
        return String::new();
    }
    let mut md = format!("\n{}\n", prose("diagnostics", &[]));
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

/// The "did it learn?" table: per scenario and training setup, the training reward of the first
/// and the last tenth of each run's episodes, the rise and its seed band, and [`learning`]'s
/// verdict.
pub(super) fn did_it_learn(found: &Found) -> String {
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
    let mut md = format!(
        "\n{}\n\n| Scenario | Method | Seeds | First tenth (seed band) | Last tenth | Rise [min, max over seeds] | Verdict |\n|---|---|---|---|---|---|---|\n",
        prose("learned", &[])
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
pub(super) fn departures_section(trains: &[TrainRun]) -> String {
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
    let mut md = format!("\n{}\n\n", prose("departures", &[]));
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
pub(super) fn differences(rows: &[Row]) -> String {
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

    #[test]
    fn prose_sections_join_their_lines_and_fill_every_field() {
        let text = prose("split", &[("split", "test"), ("layouts", "L")]);
        assert!(
            text.starts_with("**Split: test.** Every evaluation in this report is on L. Validation numbers"),
            "{text}"
        );
        assert!(!text.contains('\n') && !text.contains('{'), "{text}");
        // A heading and two paragraphs, each paragraph one line.
        let results = prose("results", &[]);
        assert_eq!(results.split("\n\n").count(), 3, "{results}");
        assert!(results.starts_with("## Results\n\nThe learned methods' main columns"), "{results}");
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
}
