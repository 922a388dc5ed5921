//! The reproduction presets (`quick`, `study`, `paper`, `ablation`, `smoke`), the five compared
//! methods, and how one run's [`TrainConfig`] is built from a preset, a method, a scenario and a
//! seed.
//!
//! `paper` has Table II's PPO settings and budget. `quick` and `study` shrink the work to fit 2
//! CPU cores and use PPO settings that optimise within that budget, in the style of CleanRL's
//! continuous-action PPO: `quick` [`learning_ppo`] (lr 3e-4, 10 epochs, minibatches of 16,
//! gradient-norm clip 0.5, no entropy bonus, observation and reward normalisation, 50-step
//! rollout segments, a log-std decayed from 0 to -1), `study` [`study_ppo`] (the same but whole
//! 500-slot episodes per update, minibatches of 64, the log-std decayed to -1.5 and the learning
//! rate annealed to 0); `study` also gives each UAV node its last move
//! ([`PresetSpec::velocity_features`]), each UAV its own credit, a difference reward (with the
//! association re-solved without the UAV, [`PresetSpec::difference_reward`]) with a
//! per-UAV critic ([`PresetSpec::critic_head`]), and starts MM-DEGAT's fusion gate on the graph
//! ([`PresetSpec::gate_init`]):
//!
//! | preset | scenarios | seeds | actors | episodes | T_max | network | PPO |
//! |---|---|---|---|---|---|---|---|
//! | quick | k4n100 | 2 | 4 | see [`ReproPreset::spec`] | 50 | small, 16x16 image | learning |
//! | study | all four | 3 | 4 | see [`ReproPreset::spec`] | 500 | small, 16x16 image | learning |
//! | paper | all four | 10 | 15 | 2500 | 500 | spec | Table II |
//! | ablation | k4n100 | 3 | 4 | as study | 500 | as study | as study |
//! | smoke | k3n100 | 2 | 2 | 2 | 2 | small, 16x16 image | Table II, lr 1e-3 |
//!
//! `ablation` trains only MM-DEGAT: the study preset's run and one run per departure of the
//! study preset undone ([`ablation_variants`]), plus the paper-literal settings at the study's
//! budget and a frozen-gate probe. (`smoke` takes seconds and exists for the tests of the local and planned paths.)
//!
//! Every deviation is a field of [`PresetSpec`] (the PPO settings as a whole [`PpoConfig`]) and
//! ends up in each run's `config.json`.

use std::fmt;
use std::str::FromStr;

use crate::env::{DifferenceReward, FairnessReward, Preset, ScenarioConfig};
use crate::nn::conv::CnnConfig;
use crate::nn::{ActorHeadKind, CriticHeadKind, GateGradient, GateInit, ModelConfig, ModelKind};
use crate::rl::{PpoConfig, TrainConfig};

use super::paper::TABLE_II;
use super::ExpError;

/// A compared method: one of the four learned models or the Greedy baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// A PPO-trained network.
    Learned(ModelKind),
    /// The rule-based Greedy baseline.
    Greedy,
}

/// The learned models in the order of the paper's tables.
pub const TABLE_ORDER: [ModelKind; 4] = [ModelKind::MmDegat, ModelKind::DegatPpo, ModelKind::CnnPpo, ModelKind::GcnPpo];

impl Method {
    /// All five methods, in table order.
    pub fn all() -> Vec<Method> {
        TABLE_ORDER.into_iter().map(Method::Learned).chain([Method::Greedy]).collect()
    }

    /// The position in the paper's tables (Greedy last).
    pub fn order(self) -> usize {
        match self {
            Method::Learned(k) => TABLE_ORDER.iter().position(|&t| t == k).unwrap_or(0),
            Method::Greedy => TABLE_ORDER.len(),
        }
    }

    /// The CLI name (`mm-degat`, ..., `greedy`).
    pub fn name(self) -> &'static str {
        match self {
            Method::Learned(k) => k.name(),
            Method::Greedy => "greedy",
        }
    }

    /// The name as the paper prints it.
    pub fn paper_name(self) -> &'static str {
        match self {
            Method::Learned(k) => match k {
                ModelKind::MmDegat => "MM-DEGAT",
                ModelKind::DegatPpo => "DEGAT-PPO",
                ModelKind::CnnPpo => "CNN-PPO",
                ModelKind::GcnPpo => "GCN-PPO",
            },
            Method::Greedy => "Greedy",
        }
    }
}

impl FromStr for Method {
    type Err = ExpError;

    fn from_str(s: &str) -> Result<Self, ExpError> {
        Method::all().into_iter().find(|m| m.name() == s).ok_or_else(|| ExpError::Unknown {
            what: "method",
            name: s.into(),
            expected: Method::all().iter().map(|m| m.name()).collect::<Vec<_>>().join(", "),
        })
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Parses a model name, with the one-line error of this layer.
pub fn parse_model(s: &str) -> Result<ModelKind, ExpError> {
    s.parse().map_err(|_| ExpError::Unknown {
        what: "model",
        name: s.into(),
        expected: ModelKind::ALL.iter().map(|k| k.name()).collect::<Vec<_>>().join(", "),
    })
}

/// Parses a scenario preset name (`k3n100`, `k4n100`, `k5n100`, `k4n150`, `k4n100-wall`,
/// `k4n100-blocks`, `k4n100-wide-wall`).
pub fn parse_scenario(s: &str) -> Result<Preset, ExpError> {
    Preset::every().find(|p| p.name() == s).ok_or_else(|| ExpError::Unknown {
        what: "scenario",
        name: s.into(),
        expected: Preset::every().map(|p| p.name()).collect::<Vec<_>>().join(", "),
    })
}

/// The name of a scenario: by its size, `k{K}n{N}` (the preset names for the paper's four),
/// when it has no no-fly zones; with zones, the name of the zoned preset of that size and those
/// zones (`k4n100-wall`), else `k{K}n{N}-zones`. So a scenario with zones never takes a paper
/// scenario's name, nor its row of the paper's tables. Scenarios of one name can differ in any
/// other field; [`scenario_hash`] tells them apart.
pub fn scenario_name(config: &ScenarioConfig) -> String {
    let size = format!("k{}n{}", config.num_uavs, config.num_users);
    if config.no_fly_zones.is_empty() {
        return size;
    }
    Preset::ZONED
        .into_iter()
        .find(|p| {
            let c = p.config();
            (c.num_uavs, c.num_users, &c.no_fly_zones) == (config.num_uavs, config.num_users, &config.no_fly_zones)
        })
        .map_or_else(|| format!("{size}-zones"), |p| p.name().to_owned())
}

/// The canonical JSON of a scenario: compact, keys sorted (serde_json's `Value` keeps its object
/// keys in a sorted map), so it depends on the values alone, not on the order of the fields in
/// the struct or in the file it was read from.
///
/// `zone_graph` is left out: it changes what the graph shows, not the physics or the layouts, so
/// DEGAT-PPO on the zone-aware graph meets the same layouts as the blind methods and sits in
/// their table (as `degat-ppo/zone-graph`). Zone-free configs never carry the field.
pub fn canonical_json(config: &ScenarioConfig) -> Result<String, ExpError> {
    let mut value = serde_json::to_value(config).map_err(|e| ExpError::Serialise(format!("scenario: {e}")))?;
    if let Some(map) = value.as_object_mut() {
        map.remove("zone_graph");
    }
    Ok(value.to_string())
}

/// A short stable name of the full scenario config: the first 8 hex digits of the SHA-256 of
/// its [`canonical_json`]. Two configs that differ in any field (the altitude, the episode length)
/// get different hashes; 8 digits make an accidental clash among a report's few scenarios
/// negligible (about n^2 / 2^33).
pub fn scenario_hash(config: &ScenarioConfig) -> Result<String, ExpError> {
    let mut hash = super::sha256_hex(canonical_json(config)?.as_bytes());
    hash.truncate(8);
    Ok(hash)
}

/// The scenario as reports and titles show it: `k4n100 (3fa2c1d0)`, the readable name and the
/// [`scenario_hash`].
pub fn scenario_label(config: &ScenarioConfig) -> Result<String, ExpError> {
    Ok(format!("{} ({})", scenario_name(config), scenario_hash(config)?))
}

/// A reproduction size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReproPreset {
    /// A smoke run: minutes on 2 cores.
    Quick,
    /// Overnight on 2 cores.
    Study,
    /// Table II as written.
    Paper,
    /// MM-DEGAT on k4n100 with the study preset and with each of its departures undone.
    Ablation,
    /// A seconds-long grid for tests: two seeds, two-slot episodes, the small network.
    Smoke,
}

impl ReproPreset {
    /// Every preset.
    pub const ALL: [ReproPreset; 5] =
        [ReproPreset::Quick, ReproPreset::Study, ReproPreset::Paper, ReproPreset::Ablation, ReproPreset::Smoke];

    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            ReproPreset::Quick => "quick",
            ReproPreset::Study => "study",
            ReproPreset::Paper => "paper",
            ReproPreset::Ablation => "ablation",
            ReproPreset::Smoke => "smoke",
        }
    }

    /// The preset's sizes.
    pub fn spec(self) -> PresetSpec {
        match self {
            ReproPreset::Quick => PresetSpec {
                preset: self,
                scenarios: vec![Preset::K4N100],
                // Two seeds of 50 000 steps fit 10 minutes; three fit only 30 000 steps, where the
                // mean action had not learned yet (docs/EXPERIMENTS.md).
                seeds: vec![1, 2],
                episodes: 250,
                actors: 4,
                episode_slots: Some(50),
                tiny: true,
                velocity_features: false,
                critic_head: CriticHeadKind::Team,
                difference_reward: DifferenceReward::KeepLinks,
                gate_init: GateInit::Random,
                ppo: learning_ppo(),
                eval_episodes: 10,
                single_env_comparison: true,
                ablation: false,
            },
            ReproPreset::Study => PresetSpec {
                preset: self,
                scenarios: vec![Preset::K4N100, Preset::K3N100, Preset::K5N100, Preset::K4N150],
                seeds: vec![1, 2, 3],
                // 480 000 steps a run: with fewer the mean action had not learned to charge, or
                // its worst layouts lagged (docs/EXPERIMENTS.md); one scenario's 15 runs take
                // about 40 minutes on 2 cores.
                episodes: 240,
                actors: 4,
                episode_slots: None,
                tiny: true,
                velocity_features: true,
                critic_head: CriticHeadKind::PerUav,
                difference_reward: DifferenceReward::Reassociate,
                gate_init: GateInit::Graph,
                ppo: study_ppo(),
                eval_episodes: 10,
                single_env_comparison: true,
                ablation: false,
            },
            ReproPreset::Ablation => PresetSpec {
                preset: self,
                scenarios: vec![Preset::K4N100],
                single_env_comparison: false,
                ablation: true,
                ..ReproPreset::Study.spec()
            },
            ReproPreset::Smoke => PresetSpec {
                preset: self,
                scenarios: vec![Preset::K3N100],
                seeds: vec![1, 2],
                episodes: 2,
                actors: 2,
                episode_slots: Some(2),
                tiny: true,
                velocity_features: true,
                critic_head: CriticHeadKind::Team,
                difference_reward: DifferenceReward::KeepLinks,
                gate_init: GateInit::Random,
                ppo: PpoConfig { learning_rate: 1e-3, ..PpoConfig::default() },
                eval_episodes: 2,
                single_env_comparison: true,
                ablation: false,
            },
            ReproPreset::Paper => PresetSpec {
                preset: self,
                scenarios: vec![Preset::K3N100, Preset::K5N100, Preset::K4N100, Preset::K4N150],
                seeds: (1..=10).collect(),
                episodes: TABLE_II.episodes,
                actors: TABLE_II.actors,
                episode_slots: None,
                tiny: false,
                velocity_features: false,
                critic_head: CriticHeadKind::Team,
                difference_reward: DifferenceReward::KeepLinks,
                gate_init: GateInit::Random,
                ppo: PpoConfig::default(),
                eval_episodes: 10,
                single_env_comparison: true,
                ablation: false,
            },
        }
    }
}

impl FromStr for ReproPreset {
    type Err = ExpError;

    fn from_str(s: &str) -> Result<Self, ExpError> {
        ReproPreset::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| ExpError::Unknown {
            what: "preset",
            name: s.into(),
            expected: "quick, study, paper, ablation, smoke".into(),
        })
    }
}

/// What a reproduction preset trains and evaluates.
#[derive(Debug, Clone, PartialEq)]
pub struct PresetSpec {
    /// Which preset.
    pub preset: ReproPreset,
    /// The scenarios (Table III: k3n100, k5n100; Table IV: k4n100, k4n150).
    pub scenarios: Vec<Preset>,
    /// Run seeds.
    pub seeds: Vec<u64>,
    /// Episodes per actor (Table II: 2500).
    pub episodes: usize,
    /// Parallel actors (Table II: 15).
    pub actors: usize,
    /// Shortened episode length T_max (Table I: 500 slots), `None` keeps it.
    pub episode_slots: Option<usize>,
    /// Use the small network ([`tiny_model`]) on a 16x16 image instead of the spec's sizes.
    pub tiny: bool,
    /// Give each UAV node its last move (`uav_velocity_features` of the scenario; not in the
    /// paper): on in `study`, where it lifted DEGAT-PPO on the validation layouts. `quick` does not
    /// set it: it was not measured with 50-slot episodes (measurements: docs/EXPERIMENTS.md, "The
    /// measurements behind each preset setting").
    pub velocity_features: bool,
    /// The critic (`model.critic_head`): `per-uav` in `study`, where each UAV learns from its own
    /// difference reward (not in the paper): with the team critic the mean action barely moved and
    /// did not charge. The other presets keep the paper's team critic: `quick` was not measured
    /// with it (measurements: docs/EXPERIMENTS.md, "The measurements behind each preset setting").
    pub critic_head: CriticHeadKind,
    /// What "without UAV k" means in each UAV's difference reward (`scenario.difference_reward`,
    /// read by the per-UAV critic): `reassociate` in `study`, where the users k served go to the
    /// other UAVs in range when k is taken out, so a UAV that only duplicates another's service
    /// earns nothing. With the links kept, UAVs over the same users each earned credit for their
    /// share, and MM-DEGAT's UAVs stayed together (measurements: docs/EXPERIMENTS.md, "The
    /// measurements behind each preset setting"). The other presets use the team critic, which does
    /// not read it.
    pub difference_reward: DifferenceReward,
    /// Where MM-DEGAT's fusion gate starts (`model.gate_init`; the baselines have no gate): `graph`
    /// in `study`, graph weight 0.953 in every state (not in the paper, which does not say). With
    /// the orthogonal draw (`random`) the starting gate depended on the seed, and on the two seeds
    /// where it started near one half Adam shut the graph out and the UAVs flew at full speed
    /// (measurements: docs/EXPERIMENTS.md, "The measurements behind each preset setting"). The
    /// other presets keep `random`: they were not measured with it.
    pub gate_init: GateInit,
    /// PPO settings (`actors` is set per run): Table II for `paper`, [`learning_ppo`] for the
    /// presets that must learn within a 2-core budget.
    pub ppo: PpoConfig,
    /// Evaluation episodes per run.
    pub eval_episodes: usize,
    /// Also train MM-DEGAT with one actor in the first scenario (the Fig. 3 comparison).
    pub single_env_comparison: bool,
    /// Train only MM-DEGAT, as the preset has it and as each of [`ablation_variants`] has it;
    /// evaluate no rule-based policy.
    pub ablation: bool,
}

impl PresetSpec {
    /// The scenario config of `scenario` under this preset.
    pub fn scenario(&self, scenario: Preset) -> ScenarioConfig {
        let mut config = scenario.config();
        if let Some(slots) = self.episode_slots {
            config.episode_slots = slots;
        }
        if self.tiny {
            config.image_cells = TINY_IMAGE;
        }
        config.uav_velocity_features = self.velocity_features;
        config.difference_reward = self.difference_reward;
        config
    }

    /// The network of `kind` for `scenario` under this preset: [`model_config`] with the
    /// preset's critic and, for MM-DEGAT, its gate init.
    pub fn model_config(&self, kind: ModelKind, scenario: &ScenarioConfig) -> ModelConfig {
        let gate_init = if kind == ModelKind::MmDegat { self.gate_init } else { GateInit::Random };
        ModelConfig { critic_head: self.critic_head, gate_init, ..model_config(kind, scenario, self.tiny) }
    }

    /// The PPO settings of one run with `actors` actors.
    pub fn ppo_config(&self, actors: usize) -> PpoConfig {
        PpoConfig { actors, ..self.ppo.clone() }
    }

    /// The training config of one run.
    pub fn train_config(&self, kind: ModelKind, scenario: Preset, seed: u64, actors: usize) -> TrainConfig {
        let scenario = self.scenario(scenario);
        let model = self.model_config(kind, &scenario);
        let ppo = self.ppo_config(actors);
        TrainConfig { scenario, model, ppo, seed, episodes: self.episodes, fixed_scenario_seed: None, variant: None }
    }
}

/// The ablation rows of `base` (a study-preset run): one departure from the paper undone at a
/// time, every setting with a literal reading set to it ([`super::paper::literal`]) at the
/// same budget, and one probe that is not a departure undone: `frozen-gate`, the fusion gate held
/// at its initial graph weight (about 0.95) instead of learned by eq. 26. On the validation
/// layouts the learned gate drifted towards the image and MM-DEGAT trailed DEGAT-PPO, while the
/// frozen gate scored level with it (docs/EXPERIMENTS.md); the row measures that on the test
/// split, as a report, not as a choice. Each carries its name as the run's `variant`.
pub fn ablation_variants(base: &TrainConfig) -> Vec<TrainConfig> {
    let v = |name: &str, change: &dyn Fn(&mut TrainConfig)| {
        let mut c = base.clone();
        change(&mut c);
        c.model.node_dim = crate::env::observation::node_features(&c.scenario);
        c.variant = Some(name.to_owned());
        c
    };
    vec![
        v("team-reward", &|c| c.model.critic_head = CriticHeadKind::Team),
        v("keep-links", &|c| c.scenario.difference_reward = DifferenceReward::KeepLinks),
        v("running-fairness", &|c| c.scenario.fairness_reward = FairnessReward::Running),
        v("joint-actor", &|c| c.model.actor_head = ActorHeadKind::Joint),
        v("no-index", &|c| c.model.uav_identity = false),
        v("learned-sigma", &|c| c.ppo.final_log_std = None),
        v("no-velocity", &|c| c.scenario.uav_velocity_features = false),
        v("random-gate", &|c| c.model.gate_init = GateInit::Random),
        v("paper-literal", &|c| *c = super::paper::literal(c)),
        v("frozen-gate", &|c| c.model.gate_gradient = GateGradient::Frozen),
    ]
}

/// PPO settings that optimise within the `quick` and `study` budgets (50k-480k environment steps),
/// in the style of CleanRL's `ppo_continuous_action.py`. Each departs from Table II for a measured
/// reason (measurements: docs/EXPERIMENTS.md, "The measurements behind each preset setting"): with
/// Table II's 64-sample minibatches, 3 epochs and whole 500-slot episodes an update takes 3 Adam
/// steps, too few to learn in this budget; the gradient clip of 250 never binds; reward
/// normalisation puts the value targets on unit scale.
pub fn learning_ppo() -> PpoConfig {
    PpoConfig {
        learning_rate: 3e-4,
        minibatch_size: 16,
        epochs: 10,
        max_grad_norm: 0.5,
        entropy_coef: 0.0,
        rollout_steps: Some(50),
        normalize_obs: true,
        normalize_reward: true,
        // sigma 1 -> 0.37 over the run, not learned: the report's main column acts with the
        // mean, and a policy trained at sigma near 1 throughout relies on its noise to spread
        // and to find the stations.
        final_log_std: Some(-1.0),
        ..PpoConfig::default()
    }
}

/// [`learning_ppo`] for 500-slot episodes (the `study` preset): an update per whole episode (4
/// actors x 500 slots = 2 000 samples, near CleanRL's 2 048) in minibatches of 64, and sigma
/// falling to e^-1.5 = 0.22; 50-slot segments made the training composite fall with large KLs.
///
/// The learning rate falls linearly to 0 over the run (`anneal_lr`, CleanRL's default): as sigma
/// shrinks, the same step moves the policy further, and without annealing MM-DEGAT's last updates
/// took large steps (KL 0.02, clip fraction 0.25) while its training composite fell.
///
/// The log-std decays over the whole run: holding it after 0.6 of the run helped on one split and
/// not on the other, and CNN-PPO's training reward then fell (measurements: docs/EXPERIMENTS.md,
/// "The measurements behind each preset setting").
pub fn study_ppo() -> PpoConfig {
    PpoConfig { rollout_steps: None, minibatch_size: 64, final_log_std: Some(-1.5), anneal_lr: true, ..learning_ppo() }
}

/// Image side of the small network, cells.
pub const TINY_IMAGE: usize = 16;

/// A small network of `kind` for `uavs` UAVs on a 16x16 image: for smoke runs and tests.
pub fn tiny_model(kind: ModelKind, uavs: usize) -> ModelConfig {
    ModelConfig {
        kind,
        num_uavs: uavs,
        node_dim: 8,
        edge_dim: 3,
        graph_hidden: 16,
        graph_heads: 2,
        d_model: 32,
        attn_heads: 2,
        head_hidden: 32,
        cnn: CnnConfig { in_channels: 2, image_size: TINY_IMAGE, channels: [4, 8, 8], out_dim: 32 },
        actor_head: ActorHeadKind::PerUav,
        bounded_mean: true,
        uav_identity: true,
        critic_head: CriticHeadKind::Team,
        gate_init: GateInit::Random,
        gate_gradient: GateGradient::All,
    }
}

/// The spec's network (or the small one) of `kind` for `scenario`: its number of UAVs and the
/// node features its observations carry.
pub fn model_config(kind: ModelKind, scenario: &ScenarioConfig, tiny: bool) -> ModelConfig {
    let uavs = scenario.num_uavs;
    let model = if tiny { tiny_model(kind, uavs) } else { ModelConfig { num_uavs: uavs, ..ModelConfig::spec(kind) } };
    ModelConfig { node_dim: crate::env::observation::node_features(scenario), ..model }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_ablation_row_is_a_valid_run_that_differs_from_the_preset_in_its_one_setting() {
        let spec = ReproPreset::Ablation.spec();
        let base = spec.train_config(ModelKind::MmDegat, Preset::K4N100, 1, spec.actors);
        let variants = ablation_variants(&base);
        assert_eq!(variants.len(), 10);
        let fields = |c: &TrainConfig| -> std::collections::BTreeMap<String, String> {
            let mut out = std::collections::BTreeMap::new();
            let v = serde_json::to_value(c).unwrap();
            for (section, map) in v.as_object().unwrap() {
                for (k, x) in map.as_object().into_iter().flatten() {
                    out.insert(format!("{section}.{k}"), x.to_string());
                }
            }
            out
        };
        let b = fields(&base);
        for c in &variants {
            crate::rl::Trainer::new(c.clone()).unwrap_or_else(|e| panic!("{:?}: {e}", c.variant));
            let f = fields(c);
            // Over both configs' fields: a setting back at its default is left out of the JSON.
            let keys: std::collections::BTreeSet<&String> = b.keys().chain(f.keys()).collect();
            let changed: Vec<&String> =
                keys.into_iter().filter(|k| b.get(*k) != f.get(*k) && *k != "model.node_dim").collect();
            match c.variant.as_deref() {
                Some("paper-literal") => assert!(changed.len() > 3, "{changed:?}"),
                Some(name) => assert_eq!(changed.len(), 1, "{name}: {changed:?}"),
                None => panic!("a variant without a name"),
            }
        }
    }

    #[test]
    fn scenario_hashes_tell_every_setting_apart_and_ignore_the_order_of_fields() {
        let base = ScenarioConfig::default();
        let low = ScenarioConfig { uav_altitude_m: 60.0, ..base.clone() };
        let (h, h_low) = (scenario_hash(&base).unwrap(), scenario_hash(&low).unwrap());
        assert_eq!(h.len(), 8);
        assert!(h.chars().all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase()), "{h}");
        assert_ne!(h, h_low, "one altitude apart");
        assert_eq!(scenario_name(&base), scenario_name(&low), "the readable name alone cannot tell them apart");
        // The same values read in two field orders are one scenario.
        let a = ScenarioConfig::from_json_str(r#"{"num_uavs": 3, "uav_altitude_m": 80}"#).unwrap();
        let b = ScenarioConfig::from_json_str(r#"{"uav_altitude_m": 80, "num_uavs": 3}"#).unwrap();
        assert_eq!(scenario_hash(&a).unwrap(), scenario_hash(&b).unwrap());
        assert_eq!(scenario_label(&a).unwrap(), format!("k3n100 ({})", scenario_hash(&a).unwrap()));
    }
}
