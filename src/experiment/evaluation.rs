//! Evaluation: a policy (a checkpoint's network, or a rule) run over fixed layouts, and the
//! per-episode KPIs with their summaries.
//!
//! ```text
//! EvalJob --eval--> the policy: a checkpoint (load_checkpoint, its network refused on a scenario
//!     whose observations it cannot read) or a rule (greedy, random, patrol)
//!   --> the episode seeds: given by hand (validation), or the split's seeds of the run seed
//!     ([`Split::seeds`]), layouts no training run meets
//!   --evaluate (episodes in parallel, results in seed order; run_episode, the one episode loop
//!     of every policy)--> EvalEpisode per seed --> EvalSummary (mean and 95% CI)
//!   a learned policy again with sampled actions, on the same layouts --> SampledEval
//!   --> EvalResult with its split and Manifest --> eval.json or eval_<scenario>_<hash>.json in
//!       --out, `eval_test...` on the test split ([`super::layout::eval_file`])
//! ```
//!
//! An evaluation writes its manifest, the per-episode KPIs and their summaries into its output
//! directory: `eval.json` for a rule-based policy and for a checkpoint on its own training
//! scenario (what `reproduce` and `verify` use), and `eval_<scenario>_<hash>.json` for a
//! checkpoint on another scenario, so that evaluations of one checkpoint on several scenarios lie
//! side by side. A rule-based policy's evaluation needs a directory that holds no run; `eval` has
//! no `--resume`, so an existing file is refused unless `--force`. Before anything runs, a
//! checkpoint is refused on a scenario whose observations its network cannot read (another K,
//! another image size), with one line naming both.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::env::kpi::Kpis;
use crate::env::{Env, Greedy, Patrol, Policy, RandomPolicy, ScenarioConfig};
use crate::rl::{ActionMode, LearnedPolicy};

use super::layout::{eval_file, existing_run_file, is_eval_file, CHECKPOINT};
use super::manifest::Manifest;
use super::run::load_checkpoint;
use super::split::{self, Split};
use super::stats::Summary;
use super::{io_err, pool, sha256_hex, to_json, write_atomic, ExpError, Result};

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
    /// UAV moves a no-fly zone stopped during the episode (summed over UAVs and slots); left out
    /// of the JSON when 0, so zone-free evaluations keep their bytes.
    #[serde(default, skip_serializing_if = "crate::env::sim::is_zero")]
    pub zone_blocked_moves: usize,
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
    /// Which layouts ([`Split`]); files written before splits existed were all validation.
    #[serde(default)]
    pub split: Split,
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
    /// The episode seeds: `None` takes the split's seeds of the run seed ([`Split::seeds`]).
    /// Given seeds must lie in the test range on the test split and outside it on validation.
    pub seeds: Option<Vec<u64>>,
    /// Episodes when `seeds` is `None`.
    pub episodes: usize,
    /// Which layouts: validation (hand runs) or test (final tables).
    pub split: Split,
    /// The run seed (a checkpoint's own seed when `None`).
    pub seed: Option<u64>,
    /// Rayon threads (episodes run in parallel; results do not depend on it).
    pub threads: usize,
    /// Write the evaluation file ([`eval_file`]) into this directory.
    pub out: Option<PathBuf>,
    /// Overwrite a previous evaluation file of the same name.
    pub force: bool,
}

/// Refuses to evaluate the checkpoint `path`, whose network is `model`, on `scenario` when the
/// network cannot read that scenario's observations: another number of UAVs K (the actor head
/// has K outputs) or, for the models with an image, another image size. Without this the
/// network's first forward pass fails with a low-level batch error.
fn check_fits(path: &Path, model: &crate::nn::ModelConfig, scenario: &ScenarioConfig) -> Result<()> {
    let refuse = |trained: String, given: String, hint: String| ExpError::ScenarioShape {
        path: path.display().to_string(),
        trained,
        given,
        hint,
    };
    if model.num_uavs != scenario.num_uavs {
        // A network's actor has one output pair per UAV: no config changes that.
        return Err(refuse(format!("K={} UAVs", model.num_uavs), format!("K={}", scenario.num_uavs), String::new()));
    }
    if model.kind.uses_image() && model.cnn.image_size != scenario.image_cells {
        return Err(refuse(
            format!("{0}x{0} images", model.cnn.image_size),
            format!("image_cells={}", scenario.image_cells),
            format!(
                "; to evaluate it on this scenario, give --config with the scenario's fields and \"image_cells\": {}",
                model.cnn.image_size
            ),
        ));
    }
    Ok(())
}

/// The layout seeds of an evaluation: `given` ones, checked against the split (hand seeds are
/// validation and must avoid the test range; on the test split they must lie in it), or the
/// split's own seeds of run seed `seed` ([`Split::seeds`]), which every method of the run seed
/// meets alike.
pub fn episode_seeds(split: Split, given: Option<&[u64]>, seed: u64, episodes: usize) -> Result<Vec<u64>> {
    let seeds = match given {
        None => split.seeds(seed, episodes)?,
        Some(given) => {
            match split {
                Split::Test => {
                    if let Some(s) = given.iter().find(|&&s| !split::in_test_range(s)) {
                        return Err(ExpError::Usage(format!("layout seed {s} is not a test layout (--split test)")));
                    }
                }
                Split::Validation => split::check_hand_seeds(given)?,
                Split::Train => split.seeds(seed, 0).map(|_| ())?,
            }
            given.to_vec()
        }
    };
    if seeds.is_empty() {
        return Err(ExpError::Usage("no evaluation episodes (give --episodes >= 1 or --seeds)".into()));
    }
    Ok(seeds)
}

/// Runs one episode of `policy` on layout `seed`: the one evaluation path of every method.
pub fn run_episode(env: &mut Env, policy: &mut dyn Policy, seed: u64) -> Result<EvalEpisode> {
    let mut obs = env.reset(seed);
    policy.reset(env);
    let (mut reward, mut zone_blocked_moves) = (0.0, 0);
    loop {
        let action = policy.act(env, &obs);
        let step = env.step(&action)?;
        reward += step.reward;
        zone_blocked_moves += step.info.violations.zone;
        obs = step.obs;
        if step.done {
            return Ok(EvalEpisode { seed, reward, kpis: env.kpis(), zone_blocked_moves });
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
            let method = c.config.method_label();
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
        // Which node features and nodes the observation carries belongs to the network, not the
        // layout.
        scenario.uav_velocity_features = c.scenario.uav_velocity_features;
        scenario.zone_graph = c.scenario.zone_graph;
    }
    scenario.validate()?;
    if let (PolicyChoice::Checkpoint(path), Some(c)) = (&job.policy, &train_config) {
        check_fits(path, &c.model, &scenario)?;
    }
    let file = eval_file(&scenario, train_config.as_ref().map(|c| &c.scenario), job.split)?;
    if let Some(dir) = &job.out {
        // A checkpoint's evaluations belong beside its training run, one file per scenario; a
        // rule-based policy's evaluation needs a directory of its own.
        let taken = match job.policy {
            PolicyChoice::Checkpoint(_) => dir.join(&file).exists().then(|| file.clone()),
            _ => match dir.join(&file).exists() {
                true => Some(file.clone()),
                // The other split's evaluation of the same policy may lie beside it.
                false => existing_run_file(dir).filter(|f| !is_eval_file(f)).map(|f| format!("a run ({f})")),
            },
        };
        if let (Some(what), false) = (taken, job.force) {
            return Err(ExpError::EvalExists { dir: dir.display().to_string(), what });
        }
    }
    let seed = job.seed.or(train_config.as_ref().map(|c| c.seed)).unwrap_or(1);
    let seeds = episode_seeds(job.split, job.seeds.as_deref(), seed, job.episodes)?;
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
        split: job.split,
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
    fn hand_seeds_are_checked_against_the_split() {
        let test = Split::Test.seeds(1, 2).unwrap();
        assert_eq!(episode_seeds(Split::Validation, None, 2, 2).unwrap(), vec![1_002_000, 1_002_001]);
        assert_eq!(episode_seeds(Split::Test, None, 1, 2).unwrap(), test);
        assert_eq!(episode_seeds(Split::Validation, Some(&[9_000_001]), 1, 5).unwrap(), vec![9_000_001]);
        assert_eq!(episode_seeds(Split::Test, Some(&test), 1, 5).unwrap(), test, "verify re-runs a test evaluation");
        assert!(episode_seeds(Split::Validation, Some(&test), 1, 5).is_err(), "test layouts under the validation name");
        assert!(episode_seeds(Split::Test, Some(&[9_000_001]), 1, 5).is_err(), "validation layouts called test");
        assert!(episode_seeds(Split::Train, Some(&[9_000_001]), 1, 5).is_err());
        assert!(episode_seeds(Split::Validation, None, 1, 0)
            .unwrap_err()
            .to_string()
            .contains("no evaluation episodes"));
    }
}
