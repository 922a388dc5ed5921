//! PPO and actor-learner hyper-parameters. Defaults are Table II of the paper where it gives a
//! value; the others are stated here with the reason for the choice.

use serde::{Deserialize, Serialize};

/// How the actors' gradients become parameter updates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DistMode {
    /// DD-PPO style: all actors roll out with the same weights; at every minibatch step each actor
    /// computes the gradient of its own minibatch, the learner averages them in actor-index
    /// order and takes one Adam step. Bit-for-bit reproducible for any thread count.
    Sync,
    /// Alg. 2-3 as written: each actor computes its PPO gradient over `epochs` epochs on its own
    /// trajectory and sends it; the learner averages `update_threshold` gradients and steps, then
    /// signals the actors to sync. With `update_threshold = actors` this is a barrier and
    /// reproducible; with fewer it is asynchronous and results depend on thread timing.
    Paper,
}

/// Every setting of a training run's learning algorithm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Adam learning rate alpha (Table II: 1e-4).
    pub learning_rate: f64,
    /// Minibatch size B (Table II: 64).
    pub minibatch_size: usize,
    /// PPO epochs E per update (Table II: 3).
    pub epochs: usize,
    /// Clipping parameter epsilon of the surrogate (Table II: 0.2).
    pub clip_epsilon: f64,
    /// Discount gamma (Table II: 0.99).
    pub gamma: f64,
    /// GAE lambda (Table II: 0.95).
    pub gae_lambda: f64,
    /// Global gradient-norm clip (Table II: 250).
    pub max_grad_norm: f64,
    /// Value-loss coefficient c1 of eq. (28). Not in the paper; 0.5 as in the PPO paper and CleanRL.
    pub value_coef: f64,
    /// Entropy-bonus coefficient c2 of eq. (28). Not in the paper; a small 1e-3 keeps the bonus
    /// visible without inflating the state-independent log-std (CleanRL uses 0 for continuous control).
    pub entropy_coef: f64,
    /// Parallel actors, each with its own environment (Table II: 15; at most [`MAX_ACTORS`]).
    /// 1 gives Alg. 1.
    pub actors: usize,
    /// Environment steps each actor collects per update. The paper collects whole episodes
    /// (`T_max` = 500 slots); `None` means one full episode.
    pub rollout_steps: Option<usize>,
    /// Distributed mode.
    pub mode: DistMode,
    /// Paper mode: gradients averaged per learner step (U of Alg. 3); `None` means all actors.
    pub update_threshold: Option<usize>,
    /// Optional: clip the value prediction around the old value by `clip_epsilon` (off).
    pub clip_value: bool,
    /// Optional: anneal the learning rate linearly to 0 over the run (off).
    pub anneal_lr: bool,
    /// Optional: stop an update's epochs early once the approximate KL exceeds this (off).
    pub target_kl: Option<f64>,
    /// Optional: normalise graph node features by running statistics (off).
    pub normalize_obs: bool,
    /// Optional: scale rewards by the running std of the discounted return (off).
    pub normalize_reward: bool,
    /// Initial state-independent log standard deviation of the Gaussian policy.
    pub init_log_std: f64,
    /// Optional: instead of learning the log-std, decay it linearly from `init_log_std` at the
    /// first update to this value at the last (off: the log-std is a learned parameter).
    pub final_log_std: Option<f64>,
    /// With `final_log_std`: the fraction of the run over which the log-std decays (1, the whole
    /// run, by default; omitted from `config.json` at that value). Below 1 the log-std reaches
    /// `final_log_std` at that fraction of the updates and stays there, so the policy still learns
    /// (the annealed learning rate is not yet 0) at the noise it ends with.
    #[serde(skip_serializing_if = "is_whole_run")]
    pub log_std_decay_fraction: f64,
}

/// Whether a log-std decay fraction is the default, the whole run (then it is not serialised, so
/// configs written before the field existed keep their bytes).
fn is_whole_run(fraction: &f64) -> bool {
    *fraction == 1.0
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            learning_rate: 1e-4,
            minibatch_size: 64,
            epochs: 3,
            clip_epsilon: 0.2,
            gamma: 0.99,
            gae_lambda: 0.95,
            max_grad_norm: 250.0,
            value_coef: 0.5,
            entropy_coef: 1e-3,
            actors: 15,
            rollout_steps: None,
            mode: DistMode::Sync,
            update_threshold: None,
            clip_value: false,
            anneal_lr: false,
            target_kl: None,
            normalize_obs: false,
            normalize_reward: false,
            init_log_std: 0.0,
            final_log_std: None,
            log_std_decay_fraction: 1.0,
        }
    }
}

/// Most parallel actors: each holds an environment and its rollout, so the count bounds memory.
pub const MAX_ACTORS: usize = 256;

/// A setting outside its domain.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid PPO setting `{field}`: {reason}")]
pub struct PpoConfigError {
    /// The offending field.
    pub field: &'static str,
    /// Why it is invalid.
    pub reason: String,
}

impl PpoConfig {
    /// Checks every field's domain (`actors` in `1..=`[`MAX_ACTORS`]).
    pub fn validate(&self) -> Result<(), PpoConfigError> {
        let err = |field, reason: &str| Err(PpoConfigError { field, reason: reason.into() });
        let positive = [
            ("learning_rate", self.learning_rate),
            ("clip_epsilon", self.clip_epsilon),
            ("max_grad_norm", self.max_grad_norm),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return err(field, "must be a positive finite number");
            }
        }
        for (field, v) in [("gamma", self.gamma), ("gae_lambda", self.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return err(field, "must lie in [0, 1]");
            }
        }
        for (field, v) in [("value_coef", self.value_coef), ("entropy_coef", self.entropy_coef)] {
            if !(v.is_finite() && v >= 0.0) {
                return err(field, "must be a non-negative finite number");
            }
        }
        if !self.init_log_std.is_finite() {
            return err("init_log_std", "must be finite");
        }
        if self.final_log_std.is_some_and(|v| !v.is_finite()) {
            return err("final_log_std", "must be finite");
        }
        if !(self.log_std_decay_fraction > 0.0 && self.log_std_decay_fraction <= 1.0) {
            return err("log_std_decay_fraction", "must lie in (0, 1]");
        }
        for (field, v) in [("minibatch_size", self.minibatch_size), ("epochs", self.epochs), ("actors", self.actors)] {
            if v == 0 {
                return err(field, "must be at least 1");
            }
        }
        if self.actors > MAX_ACTORS {
            return Err(PpoConfigError {
                field: "actors",
                reason: format!("must be at most {MAX_ACTORS} (got {})", self.actors),
            });
        }
        if self.rollout_steps == Some(0) {
            return err("rollout_steps", "must be at least 1");
        }
        if let Some(u) = self.update_threshold {
            if u == 0 || u > self.actors {
                return err("update_threshold", "must lie in 1..=actors");
            }
        }
        if self.target_kl.is_some_and(|k| !(k.is_finite() && k > 0.0)) {
            return err("target_kl", "must be a positive finite number");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_table_ii_and_valid() {
        let c = PpoConfig::default();
        assert_eq!((c.learning_rate, c.minibatch_size, c.epochs, c.clip_epsilon), (1e-4, 64, 3, 0.2));
        assert_eq!((c.gamma, c.gae_lambda, c.max_grad_norm, c.actors), (0.99, 0.95, 250.0, 15));
        c.validate().unwrap();
    }

    #[test]
    fn invalid_settings_name_their_field() {
        type Breaker = fn(&mut PpoConfig);
        let cases: [(&str, Breaker); 8] = [
            ("learning_rate", |c| c.learning_rate = -1.0),
            ("gamma", |c| c.gamma = 1.5),
            ("epochs", |c| c.epochs = 0),
            ("update_threshold", |c| c.update_threshold = Some(99)),
            ("clip_epsilon", |c| c.clip_epsilon = f64::NAN),
            ("target_kl", |c| c.target_kl = Some(0.0)),
            ("log_std_decay_fraction", |c| c.log_std_decay_fraction = 0.0),
            ("log_std_decay_fraction", |c| c.log_std_decay_fraction = 1.5),
        ];
        for (field, break_it) in cases {
            let mut c = PpoConfig::default();
            break_it(&mut c);
            assert_eq!(c.validate().unwrap_err().field, field);
        }
        let unknown = serde_json::from_str::<PpoConfig>(r#"{"learning_rat": 0.1}"#);
        // The default decay fraction is not written, so older configs keep their bytes.
        assert!(!serde_json::to_string(&PpoConfig::default()).unwrap().contains("log_std_decay_fraction"));
        assert!(unknown.unwrap_err().to_string().contains("learning_rat"));
    }
}
