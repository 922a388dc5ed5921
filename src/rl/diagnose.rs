//! Looking inside one update: which loss pulls on which branch of the network, and how far each
//! branch moved between two checkpoints. For finding out why a model does what it does before
//! concluding anything about its method (`mmdegat diagnose`).
//!
//! ```text
//! checkpoint --Trainer::collect--> the next update's rollout (the run's own streams, so the
//!   same checkpoint gives the same numbers)
//!   --for every actor, its steps in order in minibatches of the run's size-->
//!     gradient of the whole PPO loss, and of the loss without its value term (value_coef 0);
//!     their difference is the value term's gradient (the loss is a sum)
//!   --per parameter group (the name's first part; `fusion.gate`, `fusion.ln_g`, ... apart)-->
//!     norm of the mean gradient over the minibatches (the direction the update keeps) and the
//!     mean of the minibatches' norms (that plus its noise), for the policy and the value terms
//! two checkpoints --per group--> |theta_b - theta_a| / |theta_a|, the relative distance moved
//! ```
//!
//! Nothing here changes the trainer's weights: it is a diagnostic, not a step of training.

use crate::nn::{ActorCritic, NnError};

use super::error::TrainError;
use super::learner::{GradSum, Grads};
use super::trainer::Trainer;
use super::update::minibatch_gradient;

/// One parameter group's gradients under the two terms of the PPO loss.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupGradients {
    /// The group: a parameter name's first part (`cnn`, `degat`, `actor`, ...), or its first
    /// two for the fusion module (`fusion.gate`, `fusion.ln_g`, `fusion.ln_i`).
    pub group: String,
    /// Scalar parameters in the group.
    pub params: usize,
    /// Norm of the clipped-surrogate term's gradient, averaged over the minibatches first.
    pub policy_mean: f64,
    /// Norm of the value term's (`value_coef` times the value loss) gradient, averaged first.
    pub value_mean: f64,
    /// Mean over the minibatches of the surrogate term's gradient norm.
    pub policy_minibatch: f64,
    /// Mean over the minibatches of the value term's gradient norm.
    pub value_minibatch: f64,
}

/// What [`diagnose`] found in one update's data.
#[derive(Debug, Clone, PartialEq)]
pub struct Diagnosis {
    /// The update the checkpoint ends (the data is the next update's rollout).
    pub update: u64,
    /// Minibatches the norms are taken over.
    pub minibatches: usize,
    /// Per group, in the parameter store's order of first appearance.
    pub groups: Vec<GroupGradients>,
    /// The mean fusion gate (graph weight, image weight) over the minibatches (MM-DEGAT only).
    pub gate: Option<[f64; 2]>,
}

/// A parameter's group (see [`GroupGradients::group`]).
pub fn group_of(name: &str) -> String {
    let mut parts = name.split('.');
    let first = parts.next().unwrap_or_default();
    match (first, parts.next()) {
        ("fusion", Some(second)) => format!("fusion.{second}"),
        _ => first.to_owned(),
    }
}

/// The groups of `model`'s parameters, in order, each with its parameter indices.
fn groups(model: &ActorCritic<f32>) -> Vec<(String, Vec<usize>)> {
    let mut out: Vec<(String, Vec<usize>)> = Vec::new();
    for (i, name) in model.params().names().iter().enumerate() {
        let g = group_of(name);
        match out.iter_mut().find(|(n, _)| *n == g) {
            Some((_, ids)) => ids.push(i),
            None => out.push((g, vec![i])),
        }
    }
    out
}

/// The L2 norm of the tensors `ids` of `grads`.
fn norm(grads: &[crate::autodiff::Tensor<f32>], ids: &[usize]) -> f64 {
    ids.iter().flat_map(|&i| grads[i].iter()).map(|&x| (x as f64) * (x as f64)).sum::<f64>().sqrt()
}

/// Collects the update after `trainer`'s checkpoint and splits its gradients by loss term and
/// parameter group (module docs). The trainer's streams move on (it collected a rollout); its
/// weights do not.
pub fn diagnose(trainer: &mut Trainer) -> Result<Diagnosis, TrainError> {
    let update = trainer.updates_done();
    let experience = trainer.collect()?;
    let cfg = trainer.config().ppo.clone();
    let policy_only = super::PpoConfig { value_coef: 0.0, ..cfg.clone() };
    let model = trainer.model();
    let groups = groups(model);
    let (mut policy_sum, mut value_sum) = (GradSum::default(), GradSum::default());
    let mut per_mb = vec![(0.0, 0.0); groups.len()];
    let (mut minibatches, mut gate_sum, mut gate_n) = (0, [0.0; 2], 0);
    for d in experience.data() {
        let steps: Vec<usize> = (0..d.traj.len()).collect();
        for idx in steps.chunks(cfg.minibatch_size) {
            let (total, stats) = minibatch_gradient(model, d, idx, &cfg)?;
            let (policy, _) = minibatch_gradient(model, d, idx, &policy_only)?;
            let value: Grads = total.iter().zip(&policy).map(|(t, p)| t - p).collect();
            for ((_, ids), acc) in groups.iter().zip(&mut per_mb) {
                acc.0 += norm(&policy, ids);
                acc.1 += norm(&value, ids);
            }
            policy_sum.add(&policy);
            value_sum.add(&value);
            if let Some(g) = stats.gate {
                gate_sum = [gate_sum[0] + g[0], gate_sum[1] + g[1]];
                gate_n += 1;
            }
            minibatches += 1;
        }
    }
    let empty = || TrainError::Nn(NnError::Batch("the rollout holds no steps".into()));
    let (policy, value) = (policy_sum.mean().ok_or_else(empty)?, value_sum.mean().ok_or_else(empty)?);
    let n = minibatches as f64;
    let groups = groups
        .iter()
        .zip(per_mb)
        .map(|((name, ids), (p, v))| GroupGradients {
            group: name.clone(),
            params: ids.iter().map(|&i| model.params().values()[i].len()).sum(),
            policy_mean: norm(&policy, ids),
            value_mean: norm(&value, ids),
            policy_minibatch: p / n,
            value_minibatch: v / n,
        })
        .collect();
    let gate = (gate_n > 0).then(|| [gate_sum[0] / gate_n as f64, gate_sum[1] / gate_n as f64]);
    Ok(Diagnosis { update, minibatches, groups, gate })
}

/// Per group of `a`'s parameters, the relative distance `|theta_b - theta_a| / |theta_a|` to the
/// same parameters of `b`; refused when the two models' parameters differ in name or shape.
pub fn distance_moved(a: &ActorCritic<f32>, b: &ActorCritic<f32>) -> Result<Vec<(String, f64)>, NnError> {
    let (pa, pb) = (a.params(), b.params());
    if pa.names() != pb.names() || pa.values().iter().zip(pb.values()).any(|(x, y)| x.shape() != y.shape()) {
        return Err(NnError::Batch("the two checkpoints hold different networks".into()));
    }
    let diff: Vec<_> = pa.values().iter().zip(pb.values()).map(|(x, y)| y - x).collect();
    Ok(groups(a)
        .into_iter()
        .map(|(name, ids)| {
            let base = norm(pa.values(), &ids);
            (name, if base > 0.0 { norm(&diff, &ids) / base } else { f64::NAN })
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::presets::ReproPreset;
    use crate::nn::ModelKind;

    fn trainer(kind: ModelKind) -> Trainer {
        let spec = ReproPreset::Smoke.spec();
        let mut config = spec.train_config(kind, spec.scenarios[0], 1, 2);
        config.scenario.episode_slots = 6;
        config.ppo.minibatch_size = 4;
        Trainer::new(config).unwrap()
    }

    #[test]
    fn groups_split_the_fusion_module_and_keep_every_parameter_once() {
        assert_eq!(group_of("cnn.conv1.w"), "cnn");
        assert_eq!(group_of("fusion.gate.w"), "fusion.gate");
        assert_eq!(group_of("actor"), "actor");
        let t = trainer(ModelKind::MmDegat);
        let g = groups(t.model());
        let mut ids: Vec<usize> = g.iter().flat_map(|(_, ids)| ids.clone()).collect();
        ids.sort_unstable();
        assert_eq!(ids, (0..t.model().params().len()).collect::<Vec<_>>());
        let names: Vec<&str> = g.iter().map(|(n, _)| n.as_str()).collect();
        for want in ["cnn", "fusion.gate", "fusion.ln_g", "fusion.ln_i", "actor", "critic"] {
            assert!(names.contains(&want), "{names:?}");
        }
    }

    #[test]
    fn the_two_terms_add_up_to_the_loss_gradient_and_nothing_is_stepped() {
        let mut t = trainer(ModelKind::MmDegat);
        let before = t.model().params().values().to_vec();
        let d = diagnose(&mut t).unwrap();
        assert_eq!(t.model().params().values(), &before[..], "a diagnosis does not train");
        assert!(d.minibatches >= 2 && d.gate.is_some());
        // The surrogate's gradient does not reach the critic, and the value term's does not
        // reach the actor: the two heads are the parts each term alone can tell apart.
        let get = |name: &str| d.groups.iter().find(|g| g.group == name).unwrap();
        assert_eq!((get("critic").policy_mean, get("actor").value_mean), (0.0, 0.0));
        assert!(get("critic").value_mean > 0.0 && get("actor").policy_mean > 0.0);
        for g in &d.groups {
            // The norm of a mean is at most the mean of the norms (the triangle inequality).
            assert!(g.policy_mean <= g.policy_minibatch * (1.0 + 1e-6) + 1e-12, "{g:?}");
            assert!(g.value_mean <= g.value_minibatch * (1.0 + 1e-6) + 1e-12, "{g:?}");
        }
        // A model without an image has no gate.
        assert!(diagnose(&mut trainer(ModelKind::DegatPpo)).unwrap().gate.is_none());
    }

    #[test]
    fn the_distance_moved_is_zero_for_a_copy_and_refused_across_networks() {
        let a = trainer(ModelKind::MmDegat);
        let moved = distance_moved(a.model(), a.model()).unwrap();
        assert!(moved.iter().all(|(_, d)| *d == 0.0), "{moved:?}");
        let b = trainer(ModelKind::DegatPpo);
        assert!(distance_moved(a.model(), b.model()).is_err());
    }
}
