//! The PPO loss of eq. (28) on one minibatch, recorded on a tape.
//!
//! ```text
//! r       = exp(log pi(a|s) - log pi_old(a|s))                  probability ratio
//! L_clip  = mean( min(r A, clip(r, 1 - eps, 1 + eps) A) )      clipped surrogate (A normalised)
//! L_vf    = 0.5 mean( (V(s) - R)^2 )                           (optionally clipped around V_old)
//! S       = sum_k log sigma_k + 0.5 ln(2 pi e)                 Gaussian entropy
//! loss    = -L_clip + c1 L_vf - c2 S                           (minimised: eq. (28) negated)
//! ```
//!
//! With the per-UAV critic (`model.critic_head = per-uav`, not in the paper) each (state, UAV k)
//! pair is a sample: its ratio is of UAV k's own two action dimensions, its advantage and value
//! target are of UAV k's own reward, and the means run over all B K pairs.
//!
//! Diagnostics that CleanRL logs come back with it: approximate KL `mean((r - 1) - ln r)`
//! (Schulman's low-variance estimator), the fraction of samples whose ratio left the clip range,
//! and the mean fusion gate.

use crate::autodiff::{Real, Tape, Tensor, Var};
use crate::nn::{
    gaussian_entropy, gaussian_log_prob, gaussian_log_prob_per_uav, ActorCritic, Bound, NnError, ObsBatch,
};

use super::config::PpoConfig;

/// One minibatch of stored experience.
#[derive(Debug, Clone)]
pub struct Minibatch {
    /// The states.
    pub obs: ObsBatch<f32>,
    /// The unclipped sampled actions `[B, 2K]`.
    pub actions: Tensor<f32>,
    /// `log pi_old(a|s)` at sampling time, `[B G]` (G value streams: 1, or K with the per-UAV
    /// critic, whose entries are each UAV's own log-probability; state-major).
    pub old_log_probs: Vec<f32>,
    /// Advantages, already normalised over this minibatch, `[B G]`.
    pub advantages: Vec<f32>,
    /// Value targets (GAE returns), `[B G]`.
    pub returns: Vec<f32>,
    /// `V_old(s)` at sampling time, `[B G]` (for the optional value clipping).
    pub old_values: Vec<f32>,
}

/// The loss's parts and diagnostics, as plain numbers.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossStats {
    /// `-L_clip`.
    pub policy_loss: f64,
    /// `L_vf`.
    pub value_loss: f64,
    /// `S`.
    pub entropy: f64,
    /// Approximate KL between the old and the current policy.
    pub approx_kl: f64,
    /// Fraction of samples with `|r - 1| > eps`.
    pub clip_fraction: f64,
    /// Mean fusion gate (graph weight, image weight), MM-DEGAT only.
    pub gate: Option<[f64; 2]>,
}

/// `-mean(min(r A, clip(r, 1 - eps, 1 + eps) A))` with `r = exp(log_prob - old_log_prob)`.
/// Returns the objective and the ratio.
pub fn clipped_surrogate<T: Real>(
    tape: &mut Tape<T>,
    log_prob: Var,
    old_log_prob: Var,
    advantage: Var,
    eps: f64,
) -> crate::autodiff::Result<(Var, Var)> {
    let log_ratio = tape.sub(log_prob, old_log_prob)?;
    let ratio = tape.exp(log_ratio);
    let unclipped = tape.mul(ratio, advantage)?;
    let clipped = tape.clamp(ratio, T::c(1.0 - eps), T::c(1.0 + eps));
    let clipped = tape.mul(clipped, advantage)?;
    let surrogate = tape.minimum(unclipped, clipped)?;
    let mean = tape.mean_all(surrogate);
    Ok((tape.neg(mean), ratio))
}

/// The log-probability PPO's ratio uses: of the whole action `[B]` (team critic), or each UAV's
/// of its own two dimensions `[B, K]` (per-UAV critic), the same tape code in rollout and update.
pub fn stream_log_prob(
    tape: &mut Tape<f32>,
    model: &ActorCritic<f32>,
    mean: Var,
    log_std: Var,
    action: Var,
) -> Result<Var, NnError> {
    match model.config().value_streams() {
        1 => gaussian_log_prob(tape, mean, log_std, action),
        _ => gaussian_log_prob_per_uav(tape, mean, log_std, action),
    }
}

/// Records the PPO loss of `mb` under the current parameters; returns the scalar loss and stats.
pub fn ppo_loss(
    tape: &mut Tape<f32>,
    model: &ActorCritic<f32>,
    bound: &Bound,
    mb: &Minibatch,
    cfg: &PpoConfig,
) -> Result<(Var, LossStats), NnError> {
    // With the per-UAV critic every (state, UAV) pair is a sample of its own: its own ratio
    // (of UAV k's two action dimensions), advantage and value; n = B K. Otherwise n = B.
    let n = mb.obs.len() * model.config().value_streams();
    let mut out = model.forward(tape, bound, &mb.obs)?;
    if cfg.final_log_std.is_some() {
        // A scheduled log-std is set by the trainer, not learned: as a constant it gets no
        // gradient, so Adam's moments for it stay zero and it does not move.
        let fixed = tape.value(out.log_std).clone();
        out.log_std = tape.constant(fixed);
    }
    let vec_b = |tape: &mut Tape<f32>, v: &[f32]| tape.constant_from(&[n], v);
    let actions = tape.constant(mb.actions.clone());
    let log_prob = stream_log_prob(tape, model, out.mean, out.log_std, actions)?;
    let log_prob = tape.reshape(log_prob, &[n])?;
    let value = tape.reshape(out.value, &[n])?;
    let old_log_prob = vec_b(tape, &mb.old_log_probs)?;
    let advantage = vec_b(tape, &mb.advantages)?;
    let (policy_loss, ratio) = clipped_surrogate(tape, log_prob, old_log_prob, advantage, cfg.clip_epsilon)?;

    let returns = vec_b(tape, &mb.returns)?;
    let err = tape.sub(value, returns)?;
    let mut sq = tape.square(err);
    if cfg.clip_value {
        // V_clip = V_old + clip(V - V_old, -eps, eps); the loss takes the worse of the two.
        let old = vec_b(tape, &mb.old_values)?;
        let dv = tape.sub(value, old)?;
        let dv = tape.clamp(dv, -cfg.clip_epsilon as f32, cfg.clip_epsilon as f32);
        let v_clip = tape.add(old, dv)?;
        let err_clip = tape.sub(v_clip, returns)?;
        let sq_clip = tape.square(err_clip);
        sq = tape.maximum(sq, sq_clip)?;
    }
    let value_loss = tape.mean_all(sq);
    let value_loss = tape.mul_scalar(value_loss, 0.5);
    let entropy = gaussian_entropy(tape, out.log_std);

    let vf = tape.mul_scalar(value_loss, cfg.value_coef as f32);
    let ent = tape.mul_scalar(entropy, -cfg.entropy_coef as f32);
    let loss = tape.add(policy_loss, vf)?;
    let loss = tape.add(loss, ent)?;

    let scalar = |tape: &Tape<f32>, v: Var| tape.value(v).iter().next().copied().unwrap_or(0.0) as f64;
    let ratios = tape.value(ratio);
    let eps = cfg.clip_epsilon;
    let approx_kl = ratios.iter().map(|&r| (r as f64 - 1.0) - (r as f64).ln()).sum::<f64>() / n as f64;
    let clip_fraction = ratios.iter().filter(|&&r| (r as f64 - 1.0).abs() > eps).count() as f64 / n as f64;
    let b = mb.obs.len();
    let gate = out.gate.map(|g| {
        let gv = tape.value(g);
        let mean = |c: usize| (0..b).map(|i| gv[[i, c]] as f64).sum::<f64>() / b as f64;
        [mean(0), mean(1)]
    });
    let stats = LossStats {
        policy_loss: scalar(tape, policy_loss),
        value_loss: scalar(tape, value_loss),
        entropy: scalar(tape, entropy),
        approx_kl,
        clip_fraction,
        gate,
    };
    Ok((loss, stats))
}

/// Normalises advantages to zero mean and unit standard deviation per minibatch, as CleanRL
/// does, except that the standard deviation is the population one (divided by n; CleanRL's
/// `torch.std` divides by n - 1, a factor sqrt(n / (n - 1)), 3 % at a minibatch of 16).
pub fn normalize_advantages(adv: &[f64]) -> Vec<f32> {
    let n = adv.len().max(1) as f64;
    let mean = adv.iter().sum::<f64>() / n;
    let var = adv.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / n;
    let sd = var.sqrt() + 1e-8;
    adv.iter().map(|a| ((a - mean) / sd) as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::GradCheck;

    fn surrogate_grad(log_prob: f64, old: f64, adv: f64) -> f64 {
        let mut tape = Tape::<f64>::new();
        let lp = tape.param(Tensor::from_elem(vec![1], log_prob));
        let old = tape.constant(Tensor::from_elem(vec![1], old));
        let adv = tape.constant(Tensor::from_elem(vec![1], adv));
        let (obj, _) = clipped_surrogate(&mut tape, lp, old, adv, 0.2).unwrap();
        tape.backward(obj).unwrap();
        tape.grad(lp).unwrap()[0]
    }

    #[test]
    fn the_clipped_objective_has_no_gradient_where_the_clip_is_active() {
        let (up, down) = (1.5f64.ln(), 0.5f64.ln()); // ratios 1.5 and 0.5, outside [0.8, 1.2]
                                                     // Positive advantage and a ratio already above 1 + eps: no incentive to push further.
        assert_eq!(surrogate_grad(up, 0.0, 2.0), 0.0);
        // Negative advantage and a ratio below 1 - eps: likewise.
        assert_eq!(surrogate_grad(down, 0.0, -2.0), 0.0);
        // The pessimistic (unclipped) side keeps its gradient: d(-r A)/d log pi = -r A.
        assert!((surrogate_grad(up, 0.0, -2.0) - 1.5 * 2.0).abs() < 1e-12);
        assert!((surrogate_grad(down, 0.0, 2.0) + 0.5 * 2.0).abs() < 1e-12);
        // Inside the range the gradient is the plain policy gradient -r A.
        assert!((surrogate_grad(0.1f64.ln_1p(), 0.0, 3.0) + 1.1 * 3.0).abs() < 1e-12);
    }

    #[test]
    fn the_surrogate_passes_the_gradient_check_away_from_the_clip_edges() {
        // Ratios 0.7, 0.95, 1.1, 1.4 and advantages of both signs.
        let lp = Tensor::from_shape_vec(vec![4], vec![0.7f64.ln(), 0.95f64.ln(), 1.1f64.ln(), 1.4f64.ln()]).unwrap();
        let adv = Tensor::from_shape_vec(vec![4], vec![1.0, -2.0, 0.5, -1.0]).unwrap();
        let report = GradCheck::default()
            .run(
                |t, v| {
                    let old = t.constant(Tensor::zeros(vec![4]));
                    Ok(clipped_surrogate(t, v[0], old, v[1], 0.2)?.0)
                },
                &[lp, adv],
            )
            .unwrap();
        assert!(report.passed(), "{report}");
    }

    #[test]
    fn with_per_uav_ratios_a_uav_is_pushed_only_by_its_own_advantage() {
        // One state of K = 2 UAVs; UAV 0's advantage is 1.5, UAV 1's is 0. The surrogate of the
        // per-UAV log-probabilities moves UAV 0's means and leaves UAV 1's alone; the team
        // log-probability (one ratio for the whole action) would move both with one advantage.
        let grads = |per_uav: bool| {
            let mut tape = Tape::<f64>::new();
            let mean = tape.param(Tensor::from_shape_vec(vec![1, 4], vec![0.1, -0.2, 0.3, 0.0]).unwrap());
            let log_std = tape.constant(Tensor::zeros(vec![4]));
            let action = tape.constant(Tensor::from_shape_vec(vec![1, 4], vec![0.5, 0.1, -0.4, 0.6]).unwrap());
            let (lp, n) = if per_uav {
                (gaussian_log_prob_per_uav(&mut tape, mean, log_std, action).unwrap(), 2)
            } else {
                (gaussian_log_prob(&mut tape, mean, log_std, action).unwrap(), 1)
            };
            let lp = tape.reshape(lp, &[n]).unwrap();
            // Old log-probs equal to the current ones: ratios of exactly 1, inside the clip.
            let now = tape.value(lp).clone();
            let old = tape.constant(now);
            let adv = tape.constant(Tensor::from_shape_vec(vec![n], [1.5, 0.0][..n].to_vec()).unwrap());
            let (obj, _) = clipped_surrogate(&mut tape, lp, old, adv, 0.2).unwrap();
            tape.backward(obj).unwrap();
            tape.grad(mean).unwrap().iter().copied().collect::<Vec<f64>>()
        };
        let g = grads(true);
        // d(-r A)/d mu = -A (a - mu) / sigma^2 for UAV 0's dimensions, halved by the mean over 2 pairs.
        assert!((g[0] + 0.75 * 0.4).abs() < 1e-12 && (g[1] + 0.75 * 0.3).abs() < 1e-12, "{g:?}");
        assert_eq!((g[2], g[3]), (0.0, 0.0), "UAV 1 has no advantage and must not move: {g:?}");
        let team = grads(false);
        assert!(team[2] != 0.0 && team[3] != 0.0, "one ratio moves both UAVs: {team:?}");
    }

    #[test]
    fn normalised_advantages_have_zero_mean_unit_sd() {
        let a = normalize_advantages(&[1.0, 2.0, 3.0, 10.0]);
        let mean: f32 = a.iter().sum::<f32>() / 4.0;
        let var: f32 = a.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / 4.0;
        assert!(mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-5);
    }
}
