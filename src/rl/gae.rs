//! Generalised Advantage Estimation (Schulman et al. 2016), the advantage estimator of Alg. 1
//! line 10, with episode ends handled explicitly.
//!
//! For each step `t` of a trajectory (oldest first):
//!
//! ```text
//! delta_t = r_t + gamma * (1 - terminal_t) * V(s_{t+1}) - V(s_t)
//! A_t     = delta_t + gamma * lambda * (1 - end_t) * A_{t+1}
//! R_t     = A_t + V(s_t)                        (the value target)
//! ```
//!
//! `terminal_t` means `s_{t+1}` has no future (its value is 0). `end_t` means the episode stops at
//! `t` for any reason — terminal, truncated at `T_max`, or the end of the collected data — so
//! advantages never leak across episodes. On a truncation `V(s_{t+1})` is the value of the
//! *last* state of the episode (not of the next episode's first state): the time limit is not a
//! property of the state, so the return is bootstrapped (Pardo et al. 2018). The env of this
//! crate ends every episode by truncation at `T_max`.

/// One step of a trajectory, as GAE needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The reward `r_t`.
    pub reward: f64,
    /// `V(s_t)`, the critic's value of the state acted in.
    pub value: f64,
    /// `V(s_{t+1})`, the critic's value of the state reached (ignored when `terminal`).
    pub next_value: f64,
    /// `s_{t+1}` is terminal: no bootstrap.
    pub terminal: bool,
    /// The episode (or the collected data) stops after this step.
    pub end: bool,
}

/// Advantages `A_t` and value targets `R_t` for a trajectory.
pub fn gae(steps: &[Step], gamma: f64, lambda: f64) -> (Vec<f64>, Vec<f64>) {
    let mut adv = vec![0.0; steps.len()];
    let mut next_adv = 0.0;
    for (t, s) in steps.iter().enumerate().rev() {
        let bootstrap = if s.terminal { 0.0 } else { gamma * s.next_value };
        let delta = s.reward + bootstrap - s.value;
        let carry = if s.end { 0.0 } else { gamma * lambda * next_adv };
        adv[t] = delta + carry;
        next_adv = adv[t];
    }
    let returns = adv.iter().zip(steps).map(|(a, s)| a + s.value).collect();
    (adv, returns)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(reward: f64, value: f64, next_value: f64, terminal: bool, end: bool) -> Step {
        Step { reward, value, next_value, terminal, end }
    }

    #[test]
    fn matches_a_hand_computed_example_with_a_terminal_and_a_truncation() {
        // gamma 0.9, lambda 0.8 (gamma lambda = 0.72). Episode 1 = steps 0-1, ending in a
        // terminal state; episode 2 = steps 2-3, truncated with V(s_4) = 10.
        let steps = [
            step(1.0, 0.5, 1.0, false, false),
            step(2.0, 1.0, 99.0, true, true), // terminal: its next value must be ignored
            step(3.0, 1.5, 2.0, false, false),
            step(4.0, 2.0, 10.0, false, true), // truncated: bootstrap from 10
        ];
        let (adv, ret) = gae(&steps, 0.9, 0.8);
        // By hand:
        // d3 = 4 + 0.9 * 10 - 2 = 11,            A3 = 11
        // d2 = 3 + 0.9 * 2 - 1.5 = 3.3,          A2 = 3.3 + 0.72 * 11 = 11.22
        // d1 = 2 + 0 - 1 = 1,                    A1 = 1 (episode end: no carry)
        // d0 = 1 + 0.9 * 1 - 0.5 = 1.4,          A0 = 1.4 + 0.72 * 1 = 2.12
        let want_adv = [2.12, 1.0, 11.22, 11.0];
        let want_ret = [2.62, 2.0, 12.72, 13.0];
        for t in 0..4 {
            assert!((adv[t] - want_adv[t]).abs() < 1e-12, "A_{t} = {} != {}", adv[t], want_adv[t]);
            assert!((ret[t] - want_ret[t]).abs() < 1e-12, "R_{t} = {} != {}", ret[t], want_ret[t]);
        }
    }

    #[test]
    fn lambda_one_gives_discounted_returns_and_lambda_zero_gives_td_errors() {
        let steps: Vec<Step> =
            (0..5).map(|t| step(t as f64, 0.3 * t as f64, 0.3 * (t + 1) as f64, false, t == 4)).collect();
        let (adv1, ret1) = gae(&steps, 0.95, 1.0);
        // lambda = 1: R_t = sum_k gamma^k r_{t+k} + gamma^(T-t) V(s_T).
        for t in 0..5 {
            let mut g = 0.0;
            for (k, s) in steps[t..].iter().enumerate() {
                g += 0.95f64.powi(k as i32) * s.reward;
            }
            g += 0.95f64.powi((5 - t) as i32) * steps[4].next_value;
            assert!((ret1[t] - g).abs() < 1e-9, "t = {t}");
            assert!((adv1[t] - (g - steps[t].value)).abs() < 1e-9);
        }
        let (adv0, _) = gae(&steps, 0.95, 0.0);
        for (a, s) in adv0.iter().zip(&steps) {
            assert!((a - (s.reward + 0.95 * s.next_value - s.value)).abs() < 1e-12);
        }
    }
}
