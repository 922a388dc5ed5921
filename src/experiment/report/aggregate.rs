//! The report's second stage: what [`super::discover`] found, as pure data. Per evaluation, a
//! row of `per_seed.csv`; per scenario and method, a table [`Row`] with each KPI's mean and 95%
//! CI over seeds (and the paper's numbers beside it); per training setup, the "did it learn?"
//! verdict from its curves; the per-seed scores the paired contrasts of [`super::super::claims`]
//! are taken from. Nothing here reads or writes a file.

use serde::Serialize;

use super::discover::{band, CurvePoint, Found, FoundEval, TrainRun};
use crate::experiment::claims;
use crate::experiment::evaluation::{EvalResult, EvalSummary};
use crate::experiment::paper;
use crate::experiment::run_csv::header;
use crate::experiment::split::Split;
use crate::experiment::stats::Summary;

/// The columns of [`super::PER_SEED`]: an evaluation's scenario, method and run seed, its number of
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

/// One (scenario, method) cell of the tables.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Scenario name, `k{K}n{N}`.
    pub scenario: String,
    /// The hash of the scenario's full config ([`crate::experiment::presets::scenario_hash`]): rows of one name and different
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

/// The cells of an evaluation's [`super::PER_SEED`] row, one per [`PER_SEED_COLUMNS`] name.
pub(super) fn per_seed_cells(f: &FoundEval) -> [String; PER_SEED_COLUMNS.len()] {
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

/// The contents of [`super::PER_SEED`]: its header and one row per evaluation, in the order given.
pub(super) fn per_seed_csv(evals: &[FoundEval]) -> String {
    let mut csv = header(PER_SEED_COLUMNS);
    csv.push('\n');
    for f in evals {
        csv.push_str(&per_seed_cells(f).join(","));
        csv.push('\n');
    }
    csv
}

/// The table rows of the (sorted, merged) evaluations: one per scenario and method.
pub(super) fn table_rows(evals: &[FoundEval]) -> Vec<Row> {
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
pub(super) fn smoothing_window(len: usize) -> usize {
    (len / 20).max(1)
}

/// Trailing moving average of `xs` over `w` points (fewer at the start).
pub(super) fn moving_average(xs: &[f64], w: usize) -> Vec<f64> {
    (0..xs.len())
        .map(|i| {
            let from = (i + 1).saturating_sub(w);
            xs[from..=i].iter().sum::<f64>() / (i + 1 - from) as f64
        })
        .collect()
}

/// Mean and min-max band over seeds of the curves, each first smoothed by a trailing moving
/// average, up to the shortest curve's length.
pub(super) fn across_seeds(curves: &[&Vec<CurvePoint>]) -> Vec<CurvePoint> {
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

/// Whether `paper` lies inside `ours`'s 95% CI.
pub(super) fn inside(ours: &Summary, paper: f64) -> Option<bool> {
    ours.ci95.map(|ci| (ours.mean - paper).abs() <= ci)
}

/// Every evaluation as a per-seed score for the paired contrasts ([`claims`]).
pub(super) fn seed_scores(evals: &[FoundEval]) -> Vec<claims::SeedScore> {
    evals
        .iter()
        .map(|f| {
            let s = &f.result.summary;
            claims::SeedScore {
                scenario: f.scenario.label(),
                num_uavs: f.result.num_uavs,
                num_users: f.result.num_users,
                zoned: f.scenario.zoned,
                method: f.result.method.clone(),
                seed: f.result.seed,
                kpis: [s.fairness.mean, s.efficiency.mean, s.composite.mean],
                zone_blocked_moves: mean_blocked_moves(&f.result),
            }
        })
        .collect()
}

/// The mean over an evaluation's (mean-action) episodes of the UAV moves a no-fly zone stopped.
fn mean_blocked_moves(e: &EvalResult) -> f64 {
    let total: usize = e.episodes.iter().map(|x| x.zone_blocked_moves).sum();
    total as f64 / e.episodes.len().max(1) as f64
}

/// The Fig. 3 runs as paired differences: per seed, the last tenth's training reward of MM-DEGAT
/// with several actors minus that with one, on the first scenario that has both.
pub(super) fn fig3(found: &Found) -> Option<claims::Fig3> {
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
pub(super) fn tenths(curve: &[CurvePoint]) -> Option<(f64, f64)> {
    let n = curve.len();
    let tenth = n / 10;
    let mean = |xs: &[CurvePoint]| xs.iter().map(|p| p.mean).sum::<f64>() / xs.len() as f64;
    (tenth > 0).then(|| (mean(&curve[..tenth]), mean(&curve[n - tenth..])))
}

/// A training setup's "did it learn?" numbers over its seeds.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Learning {
    /// Seeds.
    pub(super) seeds: usize,
    /// Mean over seeds of the first tenth's reward.
    pub(super) first: f64,
    /// The seed band of the first tenth: its maximum minus its minimum over seeds.
    pub(super) first_band: f64,
    /// Mean over seeds of the last tenth's reward.
    pub(super) last: f64,
    /// Mean over seeds of each seed's last tenth minus its first.
    pub(super) rise: f64,
    /// The seed band of the rise: its smallest and largest value over seeds.
    pub(super) rise_band: (f64, f64),
    /// The verdict ([`learning`]).
    pub(super) rose: bool,
}

/// The verdict on each seed's (first tenth, last tenth) of one training setup. It *rose* when
/// there are at least 2 seeds, every seed's last tenth lies above its first, and the mean rise
/// exceeds the seed band of the first tenth: a rise no larger than the spread between seeds where
/// they started could be that spread alone. One seed has no band, so it never rose clearly.
pub(super) fn learning(pairs: &[(f64, f64)]) -> Learning {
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

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    use super::*;
    use crate::env::kpi::Kpis;
    use crate::env::ScenarioConfig;
    use crate::experiment::evaluation::{EvalEpisode, SampledEval};
    use crate::experiment::manifest::Manifest;
    use crate::experiment::report::discover::{keep_split, ScenarioId};
    use crate::experiment::report::PER_SEED;
    use crate::experiment::run_csv::CsvTable;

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
