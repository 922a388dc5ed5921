//! The paper's reported numbers (Tables III and IV, Section V-B), as data: shown beside ours in
//! reports, never mixed with them; and its literal settings ([`literal`]), against which a report
//! lists every setting of ours that departs from them ([`departures`]).

use std::collections::BTreeMap;

use crate::env::{DifferenceReward, FairnessReward};
use crate::nn::{ActorHeadKind, CriticHeadKind, GateGradient, GateInit};
use crate::rl::{PpoConfig, TrainConfig};

/// A training budget, in the terms Table II states it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrainingBudget {
    /// Episodes per actor.
    pub episodes: usize,
    /// Parallel environments (actors).
    pub actors: usize,
    /// Episode length T_max, slots (Table I).
    pub episode_slots: usize,
    /// Width of the networks' fused features (the spec's `d_model`).
    pub d_model: usize,
}

/// Table II's budget: the `paper` preset trains with it, and a report flags runs below it.
pub const TABLE_II: TrainingBudget = TrainingBudget { episodes: 2500, actors: 15, episode_slots: 500, d_model: 256 };

/// `config` with every setting that has a literal reading of the paper set to it: Table II's PPO
/// ([`PpoConfig::default`]), the joint actor head on the fused feature with an unbounded mean and
/// no UAV index, the team critic, the gate's random init and learned gate (eq. 26), the running Jain index as r_F and the paper's UAV node features. The budget and
/// the network's sizes (which a report's budget table shows), the seed and the physics (the
/// scenario's own values) are kept.
pub fn literal(config: &TrainConfig) -> TrainConfig {
    let mut paper = config.clone();
    paper.ppo = PpoConfig { actors: config.ppo.actors, ..PpoConfig::default() };
    paper.model.actor_head = ActorHeadKind::Joint;
    paper.model.bounded_mean = false;
    paper.model.uav_identity = false;
    paper.model.critic_head = CriticHeadKind::Team;
    paper.model.gate_init = GateInit::Random;
    paper.model.gate_gradient = GateGradient::All;
    paper.scenario.fairness_reward = FairnessReward::Running;
    paper.scenario.uav_velocity_features = false;
    paper.scenario.difference_reward = DifferenceReward::KeepLinks;
    paper.model.node_dim = crate::env::observation::node_features(&paper.scenario);
    paper
}

/// The settings of `config` that depart from [`literal`]'s, as (dotted field, the paper's value,
/// ours), sorted by field. `model.node_dim` is left out: it follows `scenario.uav_velocity_features`.
pub fn departures(config: &TrainConfig) -> Vec<(String, String, String)> {
    fn flatten(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, String)>) {
        match v {
            serde_json::Value::Object(map) => {
                for (k, v) in map {
                    flatten(&if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }, v, out);
                }
            }
            other => out.push((prefix.to_owned(), other.as_str().map_or_else(|| other.to_string(), str::to_owned))),
        }
    }
    let fields = |c: &TrainConfig| {
        let mut out = Vec::new();
        flatten("", &serde_json::to_value(c).unwrap_or_default(), &mut out);
        out
    };
    let paper: BTreeMap<String, String> = fields(&literal(config)).into_iter().collect();
    fields(config)
        .into_iter()
        .filter(|(k, _)| k != "model.node_dim")
        .filter_map(|(k, ours)| match paper.get(&k) {
            Some(p) if *p != ours => Some((k, p.clone(), ours)),
            // A flag the JSON leaves out when false (`uav_velocity_features`) is false there.
            None if ours == "true" => Some((k, "false".into(), ours)),
            None => Some((k, "-".into(), ours)),
            _ => None,
        })
        .collect()
}

/// One row of the paper's tables.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperRow {
    /// UAVs K.
    pub num_uavs: usize,
    /// Users N.
    pub num_users: usize,
    /// Method name as the CLI spells it (`mm-degat`, ..., `greedy`).
    pub method: &'static str,
    /// Jain's fairness.
    pub fairness: f64,
    /// Normalised efficiency.
    pub efficiency: f64,
    /// Composite score.
    pub composite: f64,
    /// Which table it is from.
    pub table: &'static str,
}

impl PaperRow {
    /// The scenario's name, `k{K}n{N}`, as [`super::presets::scenario_name`] spells a zone-free
    /// scenario of this size (a scenario with no-fly zones has another name and no paper row).
    pub fn scenario(&self) -> String {
        format!("k{}n{}", self.num_uavs, self.num_users)
    }
}

const fn row(
    table: &'static str,
    k: usize,
    n: usize,
    method: &'static str,
    fairness: f64,
    efficiency: f64,
    composite: f64,
) -> PaperRow {
    PaperRow { num_uavs: k, num_users: n, method, fairness, efficiency, composite, table }
}

/// Every row of Tables III (100 users; 3 and 5 UAVs) and IV (4 UAVs; 100 and 150 users).
pub const PAPER_ROWS: [PaperRow; 20] = [
    row("III", 3, 100, "mm-degat", 0.840, 0.5035, 0.672),
    row("III", 3, 100, "degat-ppo", 0.792, 0.4892, 0.641),
    row("III", 3, 100, "cnn-ppo", 0.599, 0.5439, 0.571),
    row("III", 3, 100, "gcn-ppo", 0.259, 0.3757, 0.317),
    row("III", 3, 100, "greedy", 0.188, 0.2421, 0.215),
    row("III", 5, 100, "mm-degat", 0.907, 0.4925, 0.700),
    row("III", 5, 100, "degat-ppo", 0.884, 0.4545, 0.669),
    row("III", 5, 100, "cnn-ppo", 0.892, 0.5031, 0.698),
    row("III", 5, 100, "gcn-ppo", 0.371, 0.3135, 0.342),
    row("III", 5, 100, "greedy", 0.192, 0.1500, 0.171),
    row("IV", 4, 100, "mm-degat", 0.912, 0.4911, 0.702),
    row("IV", 4, 100, "degat-ppo", 0.780, 0.4726, 0.626),
    row("IV", 4, 100, "cnn-ppo", 0.849, 0.4857, 0.667),
    row("IV", 4, 100, "gcn-ppo", 0.224, 0.2355, 0.230),
    row("IV", 4, 100, "greedy", 0.190, 0.1846, 0.187),
    row("IV", 4, 150, "mm-degat", 0.867, 0.5403, 0.704),
    row("IV", 4, 150, "degat-ppo", 0.714, 0.5210, 0.618),
    row("IV", 4, 150, "cnn-ppo", 0.828, 0.5095, 0.669),
    row("IV", 4, 150, "gcn-ppo", 0.246, 0.4068, 0.326),
    row("IV", 4, 150, "greedy", 0.206, 0.2842, 0.245),
];

/// The paper's row for `method` with K UAVs and N users, if it reports one.
pub fn lookup(scenario: &str, method: &str) -> Option<&'static PaperRow> {
    PAPER_ROWS.iter().find(|r| r.scenario() == scenario && r.method == method)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::Preset;
    use crate::experiment::presets::ReproPreset;
    use crate::nn::ModelKind;

    #[test]
    fn the_literal_reading_has_no_departures_and_the_presets_list_theirs() {
        let study = ReproPreset::Study.spec().train_config(ModelKind::MmDegat, Preset::K4N100, 1, 4);
        assert!(departures(&literal(&study)).is_empty());
        let found = departures(&study);
        let has =
            |field: &str, paper: &str, ours: &str| found.iter().any(|(f, p, o)| f == field && p == paper && o == ours);
        assert!(has("scenario.fairness_reward", "running", "increment"), "{found:?}");
        assert!(has("scenario.uav_velocity_features", "false", "true"), "{found:?}");
        // The paper has no difference reward: its field is left out of the literal reading.
        assert!(has("scenario.difference_reward", "-", "reassociate"), "{found:?}");
        assert!(has("model.actor_head", "joint", "per-uav"), "{found:?}");
        assert!(has("model.critic_head", "team", "per-uav"), "{found:?}");
        assert!(has("model.gate_init", "random", "graph"), "{found:?}");
        assert!(has("ppo.learning_rate", "0.0001", "0.0003"), "{found:?}");
        assert!(has("ppo.epochs", "3", "10"), "{found:?}");
        assert!(has("ppo.anneal_lr", "false", "true"), "{found:?}");
        // The budget, the seed, the sizes and the physics are never listed.
        for (field, _, _) in &found {
            for kept in ["episodes", "seed", "ppo.actors", "model.d_model", "model.node_dim", "scenario.episode_slots"]
            {
                assert_ne!(field, kept);
            }
        }
        // The paper preset keeps Table II's PPO: none of its departures is a PPO field.
        let paper = ReproPreset::Paper.spec().train_config(ModelKind::MmDegat, Preset::K4N100, 1, 15);
        let found = departures(&paper);
        assert!(found.iter().all(|(f, _, _)| !f.starts_with("ppo.")), "{found:?}");
        assert!(found.iter().any(|(f, _, _)| f == "model.bounded_mean"), "{found:?}");
    }
}
