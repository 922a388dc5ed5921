//! The verdict: paired contrasts between methods, their aggregate over scenarios, and each claim
//! of the paper judged by them.
//!
//! ```text
//! per-seed scores (scenario, method, run seed: the mean KPIs over that seed's evaluation
//!   episodes; every method of a seed met the same layouts)
//!   --pair by seed--> d_s = score_A(s) - score_B(s) --> mean ± 95% CI over seeds (Student t),
//!     the relative difference mean(d) / mean(score_B) beside the paper's (A - B) / B
//!   --mean over scenarios, each weighted alike--> the aggregate, with a stratified bootstrap
//!     interval (seeds resampled within each scenario)
//!   --each claim's contrasts--> reproduced (every CI excludes 0 in the paper's direction),
//!     contradicted (one excludes 0 the other way) or inconclusive
//! ```
//!
//! **Why the aggregate is a mean of paired differences.** rliable recommends the interquartile
//! mean of normalised scores over many runs and tasks, to be robust to outlying runs. Here every
//! scenario's composite is already on the same 0-1 scale, and a scenario has 3-5 seeds: the
//! interquartile mean of 3 values is their median, which throws away most of the data. The mean
//! of the per-scenario mean paired differences keeps every seed, weighs the four scenarios alike
//! whatever their seed counts, and the stratified bootstrap (as rliable does it: resampling runs
//! within each task) gives its interval without assuming normality.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::paper;
use super::report::MIN_SEEDS_FOR_CI;
use super::stats::Summary;

/// The learned methods, in the paper's table order.
const LEARNED: [&str; 4] = ["mm-degat", "degat-ppo", "cnn-ppo", "gcn-ppo"];

/// DEGAT-PPO trained on the zone-aware graph (`scenario.zone_graph`), as the report names it.
const ZONE_GRAPH: &str = "degat-ppo/zone-graph";

/// The contrasts that answer the image's case on a scenario with no-fly zones: does the image
/// help MM-DEGAT where the blind graph cannot see the walls; does telling the graph about the
/// zones help DEGAT-PPO (the information, not the architecture); and does the image do as well as
/// being told.
const ZONE_CONTRASTS: [(&str, &str); 3] =
    [("mm-degat", "degat-ppo"), (ZONE_GRAPH, "degat-ppo"), ("mm-degat", ZONE_GRAPH)];

/// Bootstrap resamples of the aggregate (fixed, as is the stream's seed: the report is a
/// function of its inputs).
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;

/// One method's result on one run seed of one scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedScore {
    /// The scenario as the report shows it, `k4n100 (3fa2c1d0)`.
    pub scenario: String,
    /// UAVs K (to find the paper's row).
    pub num_uavs: usize,
    /// Users N.
    pub num_users: usize,
    /// Whether the scenario has no-fly zones (the paper ran none: its claims are judged on the
    /// zone-free scenarios; the zoned ones answer the image's case in the report's zone section).
    pub zoned: bool,
    /// The method's CLI name.
    pub method: String,
    /// The run seed.
    pub seed: u64,
    /// Mean fairness, normalised efficiency and composite over the seed's evaluation episodes.
    pub kpis: [f64; 3],
    /// Mean over the same episodes of the UAV moves a no-fly zone stopped (0 without zones): what
    /// the zones did to the policy, beside what it scored.
    pub zone_blocked_moves: f64,
}

/// Which KPI a contrast is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Kpi {
    /// Jain's fairness.
    Fairness,
    /// Normalised efficiency.
    Efficiency,
    /// The composite score.
    Composite,
}

impl Kpi {
    fn index(self) -> usize {
        match self {
            Kpi::Fairness => 0,
            Kpi::Efficiency => 1,
            Kpi::Composite => 2,
        }
    }

    fn paper(self, row: &paper::PaperRow) -> f64 {
        [row.fairness, row.efficiency, row.composite][self.index()]
    }
}

/// A paired difference `a - b` on one scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Contrast {
    /// The scenario label.
    pub scenario: String,
    /// The method whose score comes first.
    pub a: String,
    /// The method subtracted.
    pub b: String,
    /// Which KPI.
    pub kpi: Kpi,
    /// The seeds both methods have, ascending.
    pub seeds: Vec<u64>,
    /// `a - b` per seed, in seed order.
    pub diffs: Vec<f64>,
    /// Mean and 95% CI of the differences over seeds.
    pub diff: Summary,
    /// `mean(d) / mean(b)` in %.
    pub relative_pct: f64,
    /// The paper's `(a - b) / b` in %, where it reports both cells.
    pub paper_relative_pct: Option<f64>,
}

/// How a figure stands to a claim.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// The 95% CI excludes 0 in the paper's direction.
    Reproduced,
    /// The 95% CI excludes 0 the other way.
    Contradicted,
    /// The CI holds 0, or there are too few seeds for one.
    Inconclusive,
}

impl Verdict {
    /// The word the tables print.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Reproduced => "reproduced",
            Verdict::Contradicted => "contradicted",
            Verdict::Inconclusive => "inconclusive",
        }
    }

    /// The plain reading of a verdict on "A > B": A is **above** B, **below** it, or the two are
    /// not apart (the CI spans 0, or there are too few seeds for one).
    pub fn plain(self, seeds: usize) -> &'static str {
        match self {
            Verdict::Reproduced => "**above**",
            Verdict::Contradicted => "**below**",
            Verdict::Inconclusive if seeds < MIN_SEEDS_FOR_CI => "too few seeds",
            Verdict::Inconclusive => "not apart (CI spans 0)",
        }
    }

    /// The verdict of "a > b" from the contrast `a - b`: only with at least
    /// [`MIN_SEEDS_FOR_CI`] seeds.
    pub fn of(c: &Contrast) -> Verdict {
        match c.diff.ci95 {
            Some(ci) if c.diff.n >= MIN_SEEDS_FOR_CI && c.diff.mean - ci > 0.0 => Verdict::Reproduced,
            Some(ci) if c.diff.n >= MIN_SEEDS_FOR_CI && c.diff.mean + ci < 0.0 => Verdict::Contradicted,
            _ => Verdict::Inconclusive,
        }
    }

    /// The verdict of a claim made of several "a > b" parts that must all hold: contradicted when
    /// one part is, reproduced when all are, otherwise inconclusive (also with no parts).
    pub fn all(parts: impl IntoIterator<Item = Verdict>) -> Verdict {
        let parts: Vec<Verdict> = parts.into_iter().collect();
        if parts.contains(&Verdict::Contradicted) {
            Verdict::Contradicted
        } else if !parts.is_empty() && parts.iter().all(|&v| v == Verdict::Reproduced) {
            Verdict::Reproduced
        } else {
            Verdict::Inconclusive
        }
    }
}

/// The scores, indexed for pairing.
pub struct Scores {
    /// (scenario, method) -> seed -> KPIs.
    by_cell: BTreeMap<(String, String), BTreeMap<u64, [f64; 3]>>,
    /// (scenario, method) -> seed -> moves a zone stopped per episode, for the zoned scenarios.
    blocked: BTreeMap<(String, String), BTreeMap<u64, f64>>,
    /// Scenario label -> (K, N), in the order first met.
    scenarios: Vec<(String, usize, usize)>,
    /// The labels of the scenarios with no-fly zones.
    zoned: BTreeSet<String>,
}

impl Scores {
    /// Indexes `scores` (the report's per-seed rows, in its scenario order).
    pub fn new(scores: &[SeedScore]) -> Self {
        let mut by_cell: BTreeMap<(String, String), BTreeMap<u64, [f64; 3]>> = BTreeMap::new();
        let mut scenarios: Vec<(String, usize, usize)> = Vec::new();
        let mut zoned = BTreeSet::new();
        let mut blocked: BTreeMap<(String, String), BTreeMap<u64, f64>> = BTreeMap::new();
        for s in scores {
            if s.zoned {
                zoned.insert(s.scenario.clone());
                blocked.entry((s.scenario.clone(), s.method.clone())).or_default().insert(s.seed, s.zone_blocked_moves);
            }
            by_cell.entry((s.scenario.clone(), s.method.clone())).or_default().insert(s.seed, s.kpis);
            if !scenarios.iter().any(|(l, _, _)| *l == s.scenario) {
                scenarios.push((s.scenario.clone(), s.num_uavs, s.num_users));
            }
        }
        Scores { by_cell, blocked, scenarios, zoned }
    }

    /// The scenarios with no-fly zones (`zoned`) or without, in the report's order.
    fn scenarios_with(&self, zoned: bool) -> Vec<&str> {
        self.scenarios.iter().map(|(s, _, _)| s.as_str()).filter(|s| self.zoned.contains(*s) == zoned).collect()
    }

    /// Whether `method` was evaluated on `scenario`.
    fn has(&self, scenario: &str, method: &str) -> bool {
        self.by_cell.contains_key(&(scenario.to_owned(), method.to_owned()))
    }

    /// The paired difference `a - b` of the moves a zone stopped per episode on the zoned
    /// `scenario`, over the seeds both have (`None` when they share none).
    fn blocked_contrast(&self, scenario: &str, a: &str, b: &str) -> Option<Summary> {
        let cell = |m: &str| self.blocked.get(&(scenario.to_owned(), m.to_owned()));
        let (sa, sb) = (cell(a)?, cell(b)?);
        let diffs: Vec<f64> = sa.iter().filter_map(|(s, x)| sb.get(s).map(|y| x - y)).collect();
        (!diffs.is_empty()).then(|| Summary::of(&diffs))
    }

    /// The paired contrast `a - b` of `kpi` on `scenario`, over the seeds both have (`None` when
    /// they share none).
    pub fn contrast(&self, scenario: &str, a: &str, b: &str, kpi: Kpi) -> Option<Contrast> {
        let cell = |m: &str| self.by_cell.get(&(scenario.to_owned(), m.to_owned()));
        let (sa, sb) = (cell(a)?, cell(b)?);
        let seeds: Vec<u64> = sa.keys().filter(|s| sb.contains_key(s)).copied().collect();
        if seeds.is_empty() {
            return None;
        }
        let k = kpi.index();
        let diffs: Vec<f64> = seeds.iter().map(|s| sa[s][k] - sb[s][k]).collect();
        let base = seeds.iter().map(|s| sb[s][k]).sum::<f64>() / seeds.len() as f64;
        let diff = Summary::of(&diffs);
        self.scenarios.iter().find(|(l, _, _)| l == scenario)?;
        let paper_relative_pct = match (paper::lookup(short(scenario), a), paper::lookup(short(scenario), b)) {
            (Some(pa), Some(pb)) => Some(100.0 * (kpi.paper(pa) - kpi.paper(pb)) / kpi.paper(pb)),
            _ => None,
        };
        Some(Contrast {
            scenario: scenario.to_owned(),
            a: a.to_owned(),
            b: b.to_owned(),
            kpi,
            seeds,
            diffs,
            relative_pct: 100.0 * diff.mean / base,
            diff,
            paper_relative_pct,
        })
    }

    /// The report's composite contrasts, scenario by scenario: MM-DEGAT against each other learned
    /// method, DEGAT-PPO against GCN-PPO, DEGAT-PPO on the zone-aware graph against both (where it
    /// was run), and every learned method against Greedy, Random and Patrol.
    pub fn table(&self) -> Vec<Contrast> {
        let mut pairs: Vec<(&str, &str)> =
            vec![("mm-degat", "degat-ppo"), ("mm-degat", "cnn-ppo"), ("mm-degat", "gcn-ppo")];
        pairs.push(("degat-ppo", "gcn-ppo"));
        pairs.extend(&ZONE_CONTRASTS[1..]);
        for reference in ["greedy", "random", "patrol"] {
            pairs.extend(LEARNED.iter().chain([&ZONE_GRAPH]).map(|&m| (m, reference)));
        }
        self.scenarios
            .iter()
            .flat_map(|(s, _, _)| pairs.iter().filter_map(move |(a, b)| self.contrast(s, a, b, Kpi::Composite)))
            .collect()
    }
}

/// A contrast's mean over scenarios with its bootstrap interval.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Aggregate {
    /// The method whose score comes first.
    pub a: String,
    /// The method subtracted.
    pub b: String,
    /// Scenarios it is over (each with at least 2 paired seeds).
    pub scenarios: usize,
    /// The mean over scenarios of the mean paired difference.
    pub mean: f64,
    /// The 2.5 % and 97.5 % points of the stratified bootstrap.
    pub interval: [f64; 2],
}

impl Aggregate {
    /// "a > b" across scenarios: by the bootstrap interval.
    pub fn verdict(&self) -> Verdict {
        match self.interval {
            [lo, _] if lo > 0.0 => Verdict::Reproduced,
            [_, hi] if hi < 0.0 => Verdict::Contradicted,
            _ => Verdict::Inconclusive,
        }
    }
}

/// The aggregate of `contrasts` (one pair, one contrast per scenario): the mean over scenarios of
/// each scenario's mean difference, and its stratified bootstrap interval (every scenario's seeds
/// resampled with replacement, [`BOOTSTRAP_RESAMPLES`] times, from a fixed stream). Scenarios with
/// fewer than 2 seeds are left out; `None` when none is left.
pub fn aggregate(contrasts: &[&Contrast]) -> Option<Aggregate> {
    let strata: Vec<&[f64]> = contrasts.iter().map(|c| c.diffs.as_slice()).filter(|d| d.len() >= 2).collect();
    let first = contrasts.first()?;
    if strata.is_empty() {
        return None;
    }
    let mean_of_means = |means: &mut dyn Iterator<Item = f64>| means.sum::<f64>() / strata.len() as f64;
    let mean = mean_of_means(&mut strata.iter().map(|d| d.iter().sum::<f64>() / d.len() as f64));
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut boot: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            mean_of_means(
                &mut strata
                    .iter()
                    .map(|d| (0..d.len()).map(|_| d[rng.random_range(0..d.len())]).sum::<f64>() / d.len() as f64),
            )
        })
        .collect();
    boot.sort_by(f64::total_cmp);
    let at = |q: f64| boot[((q * (boot.len() - 1) as f64).round() as usize).min(boot.len() - 1)];
    Some(Aggregate {
        a: first.a.clone(),
        b: first.b.clone(),
        scenarios: strata.len(),
        mean,
        interval: [at(0.025), at(0.975)],
    })
}

/// One claim of the paper with our figure and the verdict.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Claim {
    /// The claim, in the paper's terms, with where it is made.
    pub claim: String,
    /// Our figure, in one line.
    pub figure: String,
    /// How the figure stands to the claim.
    pub verdict: Verdict,
}

/// `mean ± ci` of a contrast, `+0.012 ± 0.020`.
fn signed(c: &Contrast) -> String {
    signed_summary(&c.diff, 3)
}

/// `mean ± ci` of a difference with its sign and `digits` decimals (`+0.012 (n=1)` without an
/// interval).
fn signed_summary(d: &Summary, digits: usize) -> String {
    match d.ci95 {
        Some(ci) => format!("{:+.digits$} ± {ci:.digits$}", d.mean),
        None => format!("{:+.digits$} (n={})", d.mean, d.n),
    }
}

/// The scenario's name without its hash, `k4n100`.
fn short(label: &str) -> &str {
    label.split(' ').next().unwrap_or(label)
}

/// The Fig. 3 comparison: per seed, the training reward of the last tenth of MM-DEGAT's episodes
/// with N actors minus that with one actor, on the scenario it was run on.
#[derive(Debug, Clone, PartialEq)]
pub struct Fig3 {
    /// The scenario label.
    pub scenario: String,
    /// (seed, distributed - single), seeds ascending.
    pub diffs: Vec<(u64, f64)>,
}

/// Judges the paper's claims by `scores` (and the Fig. 3 runs, if any). The claims of its tables
/// are judged on the zone-free scenarios (the paper ran no zones); its argument for the image, on
/// the scenarios with no-fly zones.
pub fn claims(scores: &Scores, fig3: Option<&Fig3>) -> Vec<Claim> {
    let mut out = Vec::new();
    let scenarios = scores.scenarios_with(false);
    let c = |s: &str, a: &str, b: &str, kpi| scores.contrast(s, a, b, kpi);

    // 1. MM-DEGAT best in every scenario.
    let mut per_scenario = Vec::new();
    let mut parts = Vec::new();
    for &s in &scenarios {
        let rivals: Vec<Contrast> = ["degat-ppo", "cnn-ppo", "gcn-ppo", "greedy"]
            .iter()
            .filter_map(|b| c(s, "mm-degat", b, Kpi::Composite))
            .collect();
        if let Some(worst) = rivals.iter().min_by(|x, y| x.diff.mean.total_cmp(&y.diff.mean)) {
            let v = Verdict::all(rivals.iter().map(Verdict::of));
            per_scenario.push(format!("{}: {} vs {} ({})", short(s), signed(worst), worst.b, v.name()));
            parts.push(v);
        }
    }
    if !parts.is_empty() {
        out.push(Claim {
            claim: "MM-DEGAT has the best composite score in every scenario (Tables III, IV)".into(),
            figure: format!("closest rival, MM-DEGAT minus it: {}", per_scenario.join("; ")),
            verdict: Verdict::all(parts),
        });
    }

    // 2. Fusion adds 12.1 % over DEGAT-PPO on k4n100.
    if let Some(k4) = scenarios.iter().find(|s| short(s) == "k4n100") {
        if let Some(x) = c(k4, "mm-degat", "degat-ppo", Kpi::Composite) {
            out.push(Claim {
                claim: "Adding the image improves the composite score by 12.1 % over DEGAT-PPO on k4n100 (Section V-B)"
                    .into(),
                figure: format!("MM-DEGAT - DEGAT-PPO {} ({:+.1} %)", signed(&x), x.relative_pct),
                verdict: Verdict::of(&x),
            });
        }
    }

    // 3. DEGAT-PPO beats GCN-PPO.
    let versus =
        |a: &str, b: &str| -> Vec<Contrast> { scenarios.iter().filter_map(|s| c(s, a, b, Kpi::Composite)).collect() };
    let listed =
        |cs: &[Contrast]| cs.iter().map(|x| format!("{} {}", short(&x.scenario), signed(x))).collect::<Vec<_>>();
    let degat_gcn = versus("degat-ppo", "gcn-ppo");
    if !degat_gcn.is_empty() {
        out.push(Claim {
            claim: "DEGAT-PPO consistently outperforms GCN-PPO (Section V-B)".into(),
            figure: format!("DEGAT-PPO - GCN-PPO: {}", listed(&degat_gcn).join("; ")),
            verdict: Verdict::all(degat_gcn.iter().map(Verdict::of)),
        });
    }

    // 4. Every learned method beats Greedy.
    let greedy: Vec<Contrast> = LEARNED.iter().flat_map(|m| versus(m, "greedy")).collect();
    if !greedy.is_empty() {
        let worst = greedy.iter().min_by(|x, y| x.diff.mean.total_cmp(&y.diff.mean));
        let figure = worst.map_or(String::new(), |w| {
            format!(
                "{} of {} method-scenario pairs above Greedy with CIs apart; smallest margin {} {} {}",
                greedy.iter().filter(|x| Verdict::of(x) == Verdict::Reproduced).count(),
                greedy.len(),
                w.a,
                short(&w.scenario),
                signed(w)
            )
        });
        out.push(Claim {
            claim: "Every DRL method beats the Greedy baseline (Tables III, IV)".into(),
            figure,
            verdict: Verdict::all(greedy.iter().map(Verdict::of)),
        });
    }

    // 5. The paper's ranking, scenario by scenario.
    for &s in &scenarios {
        let mut order: Vec<&paper::PaperRow> =
            paper::PAPER_ROWS.iter().filter(|r| r.scenario() == short(s) && scores.has(s, r.method)).collect();
        if order.len() < 2 {
            continue;
        }
        order.sort_by(|x, y| y.composite.total_cmp(&x.composite));
        let steps: Vec<Contrast> =
            order.windows(2).filter_map(|w| c(s, w[0].method, w[1].method, Kpi::Composite)).collect();
        let names: Vec<&str> = order.iter().map(|r| r.method).collect();
        out.push(Claim {
            claim: format!("The ranking on {} (Table {}): {}", short(s), order[0].table, names.join(" > ")),
            figure: steps.iter().map(|x| format!("{} - {} {}", x.a, x.b, signed(x))).collect::<Vec<_>>().join("; "),
            verdict: Verdict::all(steps.iter().map(Verdict::of)),
        });
    }

    // 6. Fig. 3.
    if let Some(f) = fig3 {
        let d: Vec<f64> = f.diffs.iter().map(|(_, d)| *d).collect();
        let x = Contrast {
            scenario: f.scenario.clone(),
            a: "distributed".into(),
            b: "single".into(),
            kpi: Kpi::Composite,
            seeds: f.diffs.iter().map(|(s, _)| *s).collect(),
            diff: Summary::of(&d),
            diffs: d,
            relative_pct: f64::NAN,
            paper_relative_pct: None,
        };
        out.push(Claim {
            claim: "Distributed training reaches a higher training reward than one environment (Fig. 3)".into(),
            figure: format!(
                "{}: last tenth of the episodes, MM-DEGAT with all actors minus one actor, {} (training reward; \"sooner\" is not judged)",
                short(&f.scenario),
                match x.diff.ci95 {
                    Some(ci) => format!("{:+.1} ± {:.1}", x.diff.mean, ci),
                    None => format!("{:+.1} (n={})", x.diff.mean, x.diff.n),
                }
            ),
            verdict: Verdict::of(&x),
        });
    }

    // 7. Fairness and efficiency in the paper's direction.
    let mut cells = Vec::new();
    for &s in &scenarios {
        for b in ["degat-ppo", "cnn-ppo", "gcn-ppo", "greedy"] {
            for kpi in [Kpi::Fairness, Kpi::Efficiency] {
                let (Some(pa), Some(pb)) = (paper::lookup(short(s), "mm-degat"), paper::lookup(short(s), b)) else {
                    continue;
                };
                let Some(x) = c(s, "mm-degat", b, kpi) else { continue };
                let v = Verdict::of(&x);
                // The paper's direction: where it has MM-DEGAT below, "reproduced" is ours below.
                let v = match (kpi.paper(pa) >= kpi.paper(pb), v) {
                    (true, v) => v,
                    (false, Verdict::Reproduced) => Verdict::Contradicted,
                    (false, Verdict::Contradicted) => Verdict::Reproduced,
                    (false, v) => v,
                };
                cells.push(v);
            }
        }
    }
    if !cells.is_empty() {
        let count = |v: Verdict| cells.iter().filter(|&&x| x == v).count();
        out.push(Claim {
            claim: "MM-DEGAT's fairness and efficiency stand to each method's as in Tables III, IV".into(),
            figure: format!(
                "of {} cells (scenario, rival, KPI): {} reproduced, {} contradicted, {} inconclusive",
                cells.len(),
                count(Verdict::Reproduced),
                count(Verdict::Contradicted),
                count(Verdict::Inconclusive)
            ),
            verdict: Verdict::all(cells.iter().copied()),
        });
    }

    // 8. The image's case: where there are walls the graph cannot see, the image helps.
    let zoned: Vec<Contrast> =
        scores.scenarios_with(true).iter().filter_map(|s| c(s, "mm-degat", "degat-ppo", Kpi::Composite)).collect();
    if !zoned.is_empty() {
        out.push(Claim {
            claim: "Fusing the image helps where the graph is blind to geometry, such as a wall (Section I; the paper \
                    ran no zones)"
                .into(),
            figure: format!("MM-DEGAT - DEGAT-PPO with no-fly zones: {}", listed(&zoned).join("; ")),
            verdict: Verdict::all(zoned.iter().map(Verdict::of)),
        });
    }
    out
}

/// The report's sections: the claims table, the paired contrasts and their aggregates.
pub fn markdown(scores: &Scores, fig3: Option<&Fig3>) -> String {
    let mut md = String::from(
        "\n## The paper's claims\n\nEach claim judged by paired differences over run seeds (every method of a seed met \
         the same layouts): **reproduced** when every 95% CI excludes 0 in the paper's direction, **contradicted** \
         when one excludes 0 the other way, **inconclusive** otherwise (and with fewer than 3 seeds).\n\n\
         | claim | our figure | verdict |\n|---|---|---|\n",
    );
    for c in claims(scores, fig3) {
        let _ = writeln!(md, "| {} | {} | **{}** |", c.claim, c.figure, c.verdict.name());
    }
    md.push_str(&ablation(scores));
    md.push_str(&zones(scores));
    let table = scores.table();
    md.push_str(
        "\n## Paired contrasts (composite)\n\nMean over seeds of the per-seed difference, with its 95% CI (Student t), \
         and the relative difference mean(A - B) / mean(B) beside the paper's (A - B) / B. The last column says \
         in plain words whether A scored above B (the CI lies above 0), below it, or neither.\n\n\
         | scenario | A - B | seeds | difference | relative | paper's relative | A against B |\n|---|---|---|---|---|---|---|\n",
    );
    for x in &table {
        let _ = writeln!(
            md,
            "| {} | {} - {} | {} | {} | {:+.1} % | {} | {} |",
            x.scenario,
            x.a,
            x.b,
            x.diff.n,
            signed(x),
            x.relative_pct,
            x.paper_relative_pct.map_or("—".to_owned(), |p| format!("{p:+.1} %")),
            Verdict::of(x).plain(x.diff.n)
        );
    }
    let mut pairs: Vec<(String, String)> = Vec::new();
    for x in &table {
        if !pairs.contains(&(x.a.clone(), x.b.clone())) {
            pairs.push((x.a.clone(), x.b.clone()));
        }
    }
    let aggregates: Vec<Aggregate> = pairs
        .iter()
        .filter_map(|(a, b)| aggregate(&table.iter().filter(|x| x.a == *a && x.b == *b).collect::<Vec<_>>()))
        .filter(|g| g.scenarios >= 2)
        .collect();
    if !aggregates.is_empty() {
        let _ = write!(
            md,
            "\n## Across scenarios\n\nThe mean over scenarios (each weighted alike) of the mean paired composite \
             difference, with the 2.5-97.5 % interval of a stratified bootstrap ({BOOTSTRAP_RESAMPLES} resamples of \
             each scenario's seeds, a fixed stream). A mean of paired differences rather than rliable's \
             interquartile mean: the composite is on one 0-1 scale in every scenario, and with 3-5 seeds a \
             scenario's interquartile mean would be little more than its median.\n\n\
             | A - B | scenarios | mean difference | 95% bootstrap interval | verdict A > B |\n|---|---|---|---|---|\n"
        );
        for g in &aggregates {
            let _ = writeln!(
                md,
                "| {} - {} | {} | {:+.3} | [{:+.3}, {:+.3}] | {} |",
                g.a,
                g.b,
                g.scenarios,
                g.mean,
                g.interval[0],
                g.interval[1],
                g.verdict().name()
            );
        }
    }
    md
}

/// The ablation table, where the scores hold variants of MM-DEGAT (`mm-degat/{variant}`): each
/// variant's composite over seeds and its paired difference to MM-DEGAT as the preset has it.
fn ablation(scores: &Scores) -> String {
    let mut rows = Vec::new();
    for ((scenario, method), seeds) in &scores.by_cell {
        if !method.starts_with("mm-degat/") {
            continue;
        }
        let composite = Summary::of(&seeds.values().map(|k| k[Kpi::Composite.index()]).collect::<Vec<_>>());
        if let Some(x) = scores.contrast(scenario, method, "mm-degat", Kpi::Composite) {
            rows.push(format!(
                "| {scenario} | {} | {} | {} | {} | {:+.1} % |",
                method.trim_start_matches("mm-degat/"),
                x.diff.n,
                composite.display(3),
                signed(&x),
                x.relative_pct
            ));
        }
    }
    if rows.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "\n## Ablation: the preset's departures from the paper, one undone at a time\n\nMM-DEGAT as the preset \
         has it against the same preset with one setting put back as the paper has it (`paper-literal`: every \
         such setting at once, at the same budget); the difference is paired by seed. Reported, never used to \
         choose a setting.\n\n| scenario | variant | seeds | composite | variant - preset | relative |\n|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(md, "{r}");
    }
    md
}

/// The zone section, for the scenarios with no-fly zones: the [`ZONE_CONTRASTS`] with their CIs
/// and a plain reading, and what the zones did to each policy (the moves they stopped).
fn zones(scores: &Scores) -> String {
    let (mut rows, mut moves) = (Vec::new(), Vec::new());
    for s in scores.scenarios_with(true) {
        for (a, b) in ZONE_CONTRASTS {
            if let Some(x) = scores.contrast(s, a, b, Kpi::Composite) {
                let stopped = scores.blocked_contrast(s, a, b).map_or_else(String::new, |d| signed_summary(&d, 0));
                rows.push(format!(
                    "| {s} | {a} - {b} | {} | {} | {:+.1} % | {} | {stopped} |",
                    x.diff.n,
                    signed(&x),
                    x.relative_pct,
                    Verdict::of(&x).plain(x.diff.n)
                ));
            }
        }
        for ((scenario, method), seeds) in scores.blocked.iter().filter(|((sc, _), _)| sc == s) {
            let per_seed: Vec<f64> = seeds.values().copied().collect();
            let composite: Vec<f64> = scores.by_cell[&(scenario.clone(), method.clone())]
                .values()
                .map(|k| k[Kpi::Composite.index()])
                .collect();
            moves.push(format!(
                "| {s} | {method} | {} | {} | {} |",
                per_seed.len(),
                Summary::of(&composite).display(3),
                Summary::of(&per_seed).display(0)
            ));
        }
    }
    if rows.is_empty() {
        return String::new();
    }
    let mut md = String::from(
        "\n## No-fly zones: does the image help where the graph cannot see the walls?\n\nUAVs cannot fly into \
         the zones. MM-DEGAT sees them in its image (channel 1); DEGAT-PPO's graph does not show them; \
         `degat-ppo/zone-graph` is DEGAT-PPO on a graph that is told the zones (one node per zone). The first row \
         asks whether the image helps where the paper says it should, the second whether the information helps \
         the graph-only method, the third whether the image does as well as being told. Composite, paired by \
         seed, 95% CI (Student t); the last column is the paired difference of the UAV moves a zone stopped per \
         evaluation episode (mean action).\n\n| scenario | A - B | seeds | difference | relative | A against B | \
         moves stopped, A - B |\n|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(md, "{r}");
    }
    md.push_str(
        "\nWhat the zones did to each policy: the UAV moves a zone stopped per evaluation episode (summed over \
         the UAVs and slots, mean action; an episode has K x T_max moves), mean ± 95% CI over seeds, beside the \
         composite.\n\n| scenario | method | seeds | composite | moves stopped per episode |\n|---|---|---|---|---|\n",
    );
    for r in moves {
        let _ = writeln!(md, "{r}");
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(scenario: &str, method: &str, seed: u64, composite: f64) -> SeedScore {
        let (k, n) = if scenario.starts_with("k3") { (3, 100) } else { (4, 100) };
        SeedScore {
            scenario: scenario.into(),
            num_uavs: k,
            num_users: n,
            zoned: scenario.contains("-wall"),
            method: method.into(),
            seed,
            kpis: [composite + 0.1, composite - 0.1, composite],
            zone_blocked_moves: 0.0,
        }
    }

    #[test]
    fn a_contrast_pairs_seeds_and_its_verdict_needs_three_of_them() {
        let s = "k4n100 (00000000)";
        let mut rows: Vec<SeedScore> = Vec::new();
        for (seed, a, b) in [(1, 0.80, 0.70), (2, 0.82, 0.71), (3, 0.79, 0.72), (4, 0.9, 0.0)] {
            rows.push(score(s, "mm-degat", seed, a));
            if seed < 4 {
                rows.push(score(s, "degat-ppo", seed, b));
            }
        }
        let scores = Scores::new(&rows);
        let x = scores.contrast(s, "mm-degat", "degat-ppo", Kpi::Composite).unwrap();
        assert_eq!(x.seeds, [1, 2, 3], "seed 4 has no partner");
        let d = [0.10, 0.11, 0.07];
        assert!((x.diff.mean - d.iter().sum::<f64>() / 3.0).abs() < 1e-12);
        assert!((x.relative_pct - 100.0 * x.diff.mean / 0.71).abs() < 1e-9);
        // The paper's k4n100 composites: MM-DEGAT 0.702, DEGAT-PPO 0.626.
        assert!((x.paper_relative_pct.unwrap() - 100.0 * (0.702 - 0.626) / 0.626).abs() < 1e-9);
        assert_eq!(Verdict::of(&x), Verdict::Reproduced);
        let y = scores.contrast(s, "degat-ppo", "mm-degat", Kpi::Composite).unwrap();
        assert_eq!(Verdict::of(&y), Verdict::Contradicted);
        // Two seeds are never enough, however far apart.
        let two = Scores::new(&rows.iter().filter(|r| r.seed <= 2).cloned().collect::<Vec<_>>());
        let z = two.contrast(s, "mm-degat", "degat-ppo", Kpi::Composite).unwrap();
        assert_eq!(Verdict::of(&z), Verdict::Inconclusive);
        assert!(scores.contrast(s, "mm-degat", "cnn-ppo", Kpi::Composite).is_none());
        // The contrast table says it in plain words.
        assert_eq!(Verdict::of(&x).plain(x.diff.n), "**above**");
        assert_eq!(Verdict::of(&y).plain(y.diff.n), "**below**");
        assert_eq!(Verdict::of(&z).plain(z.diff.n), "too few seeds");
        // A scenario with no-fly zones has the size of k4n100 but none of the paper's numbers.
        let wall = "k4n100-wall (00000000)";
        let zoned: Vec<SeedScore> =
            rows.iter().map(|r| SeedScore { scenario: wall.into(), zoned: true, ..r.clone() }).collect();
        let w = Scores::new(&zoned).contrast(wall, "mm-degat", "degat-ppo", Kpi::Composite).unwrap();
        assert_eq!((w.diff.mean, w.paper_relative_pct), (x.diff.mean, None));
    }

    #[test]
    fn verdicts_combine_as_all_must_hold() {
        use Verdict::*;
        assert_eq!(Verdict::all([Reproduced, Reproduced]), Reproduced);
        assert_eq!(Verdict::all([Reproduced, Inconclusive]), Inconclusive);
        assert_eq!(Verdict::all([Reproduced, Contradicted, Inconclusive]), Contradicted);
        assert_eq!(Verdict::all([]), Inconclusive);
    }

    #[test]
    fn the_aggregate_weighs_scenarios_alike_and_its_interval_brackets_the_mean() {
        let rows: Vec<SeedScore> =
            [("k3n100 (a)", &[0.1, 0.2, 0.3][..]), ("k4n100 (b)", &[-0.1, 0.0, 0.1, 0.0, 0.0][..])]
                .iter()
                .flat_map(|(s, d)| {
                    d.iter().enumerate().flat_map(move |(i, &x)| {
                        [score(s, "mm-degat", i as u64 + 1, 0.5 + x), score(s, "degat-ppo", i as u64 + 1, 0.5)]
                    })
                })
                .collect();
        let scores = Scores::new(&rows);
        let cs: Vec<Contrast> = ["k3n100 (a)", "k4n100 (b)"]
            .iter()
            .filter_map(|s| scores.contrast(s, "mm-degat", "degat-ppo", Kpi::Composite))
            .collect();
        let g = aggregate(&cs.iter().collect::<Vec<_>>()).unwrap();
        // (0.2 + 0.0) / 2, though the second scenario has more seeds.
        assert!((g.mean - 0.1).abs() < 1e-12, "{g:?}");
        assert!(g.interval[0] <= g.mean && g.mean <= g.interval[1], "{g:?}");
        // The bootstrap of k3n100's seeds spans 0.1..0.3 and k4n100's -0.1..0.1: the interval
        // lies within the means' extremes, (0.1 - 0.1) / 2 = 0 and (0.3 + 0.1) / 2 = 0.2.
        assert!(g.interval[0] >= 0.0 - 1e-12 && g.interval[1] <= 0.2 + 1e-12, "{g:?}");
        assert_eq!(aggregate(&cs.iter().collect::<Vec<_>>()), Some(g), "a fixed stream: the same interval");
    }

    #[test]
    fn the_claims_table_judges_each_claim_from_the_contrasts() {
        let s = "k4n100 (00000000)";
        let mut rows = Vec::new();
        for seed in 1..=3u64 {
            let e = seed as f64 * 0.005;
            // DEGAT-PPO above MM-DEGAT; every learned method far above Greedy.
            for (m, c) in
                [("mm-degat", 0.80), ("degat-ppo", 0.83), ("cnn-ppo", 0.68), ("gcn-ppo", 0.69), ("greedy", 0.5)]
            {
                rows.push(score(s, m, seed, c + e * if m == "cnn-ppo" { -1.0 } else { 1.0 }));
            }
        }
        let scores = Scores::new(&rows);
        let fig3 = Fig3 { scenario: s.into(), diffs: vec![(1, 10.0), (2, 12.0), (3, 11.0)] };
        let claims = claims(&scores, Some(&fig3));
        let verdict = |start: &str| claims.iter().find(|c| c.claim.starts_with(start)).map(|c| c.verdict);
        assert_eq!(verdict("MM-DEGAT has the best"), Some(Verdict::Contradicted));
        assert_eq!(verdict("Adding the image"), Some(Verdict::Contradicted));
        assert_eq!(verdict("DEGAT-PPO consistently"), Some(Verdict::Reproduced));
        assert_eq!(verdict("Every DRL method beats"), Some(Verdict::Reproduced));
        assert_eq!(verdict("The ranking on k4n100"), Some(Verdict::Contradicted), "{claims:?}");
        assert_eq!(verdict("Distributed training"), Some(Verdict::Reproduced));
        let md = markdown(&scores, Some(&fig3));
        assert!(md.contains("| k4n100 (00000000) | mm-degat - degat-ppo | 3 | -0.030 ± 0.000 |"), "{md}");
        assert!(!md.contains("## Ablation"), "no variants, no ablation table");
        assert!(!md.contains("No-fly zones") && !md.contains("zone-graph"), "no zones, no zone section");
        // A variant of MM-DEGAT is set against the preset's MM-DEGAT, seed by seed.
        let mut with_variant = rows.clone();
        with_variant.extend((1..=3).map(|seed| score(s, "mm-degat/no-index", seed, 0.75 + seed as f64 * 0.005)));
        let md = markdown(&Scores::new(&with_variant), None);
        assert!(md.contains("| k4n100 (00000000) | no-index | 3 | 0.760 ± 0.012 | -0.050 ± 0.000 |"), "{md}");
    }

    #[test]
    fn a_zoned_scenario_judges_the_images_case_and_stays_out_of_the_papers_claims() {
        let (free, wall) = ("k4n100 (00000000)", "k4n100-wall (11111111)");
        let mut rows = Vec::new();
        for seed in 1..=3u64 {
            let s = seed as f64;
            for (m, c) in [("mm-degat", 0.80), ("degat-ppo", 0.83), ("greedy", 0.5)] {
                rows.push(score(free, m, seed, c + 0.005 * s));
            }
            // With walls: MM-DEGAT above both DEGAT-PPOs, and Greedy above every learned method.
            // The zones stop MM-DEGAT's UAVs less often than the blind DEGAT-PPO's.
            for (m, c, stopped) in [
                ("mm-degat", 0.70 + 0.01 * s, 100.0 + 10.0 * s),
                ("degat-ppo", 0.60, 200.0),
                (ZONE_GRAPH, 0.65 + 0.005 * s * s, 150.0),
                ("greedy", 0.9, 50.0),
            ] {
                rows.push(SeedScore { zone_blocked_moves: stopped, ..score(wall, m, seed, c) });
            }
        }
        let scores = Scores::new(&rows);
        let claims = claims(&scores, None);
        let claim = |start: &str| claims.iter().find(|c| c.claim.starts_with(start)).unwrap();
        assert_eq!(claim("Fusing the image helps").verdict, Verdict::Reproduced);
        assert!(claim("Fusing the image helps").figure.contains("k4n100-wall +0.120 ± 0.025"), "{claims:?}");
        // The paper's claims are judged where the paper ran: Greedy's lead with walls is not counted.
        assert_eq!(claim("Every DRL method beats").verdict, Verdict::Reproduced);
        assert!(!claim("MM-DEGAT has the best").figure.contains("wall"), "{claims:?}");
        let md = markdown(&scores, None);
        assert!(md.contains("## No-fly zones"), "{md}");
        // Zone graph - blind graph per seed: 0.055, 0.070, 0.095.
        let row = md.lines().find(|l| l.starts_with("| k4n100-wall (11111111) | degat-ppo/zone-graph - degat-ppo |"));
        assert!(row.is_some_and(|r| r.contains("| 3 | +0.073 ±") && r.ends_with("| **above** | -50 ± 0 |")), "{md}");
        assert!(md.contains("| k4n100-wall (11111111) | mm-degat - degat-ppo/zone-graph | 3 | +0.047 ±"), "{md}");
        // Moves stopped, MM-DEGAT - DEGAT-PPO per seed: -90, -80, -70 (t_{0.975,2} 10 / sqrt 3 = 24.8).
        assert!(md.contains("| k4n100-wall (11111111) | mm-degat - degat-ppo | 3 | +0.120 ± 0.025 | +20.0 % | **above** | -80 ± 25 |"), "{md}");
        assert!(md.contains("| k4n100-wall (11111111) | mm-degat | 3 | 0.720 ± 0.025 | 120 ± 25 |"), "{md}");
        assert!(md.contains("| k4n100-wall (11111111) | greedy | 3 | 0.900 ± 0.000 | 50 ± 0 |"), "{md}");
        // The zone-free scenario has no such rows.
        assert!(!md.contains("| k4n100 (00000000) | mm-degat | 3 |"), "{md}");
        // The zone-aware DEGAT-PPO meets the references in the contrast table.
        assert!(md.contains("| k4n100-wall (11111111) | degat-ppo/zone-graph - greedy | 3 |"), "{md}");
        assert!(!md.contains("| k4n100 (00000000) | degat-ppo/zone-graph"), "{md}");
    }
}
