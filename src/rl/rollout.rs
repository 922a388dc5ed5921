//! Actors and their rollouts: each actor owns an environment and its own seeded random streams,
//! and records one trajectory per update.
//!
//! Every actor's randomness comes from ChaCha8 streams keyed by the run seed with a stream id
//! per (actor, purpose) — episode seeds, action sampling, minibatch shuffling — so no actor's
//! draws depend on another's, on the thread that ran it, or on timing.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::autodiff::Tape;
use crate::env::kpi::Kpis;
use crate::env::{Env, EnvError, Observation};
use crate::nn::{ActorCritic, Bound, NnError};

use super::gaussian;
use super::normalize::{RewardScaler, RunningMeanStd};
use super::obs::batch;
use super::ppo::stream_log_prob;

/// What a random stream is for.
#[derive(Debug, Clone, Copy)]
pub enum Purpose {
    /// Draws the seed of every episode.
    Episodes = 0,
    /// Samples actions from the Gaussian policy.
    Actions = 1,
    /// Shuffles the trajectory into minibatches.
    Shuffle = 2,
}

/// The stream for `purpose` of `actor` under the run seed.
pub fn stream(seed: u64, actor: usize, purpose: Purpose) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(actor as u64 * 8 + purpose as u64 + 1);
    rng
}

/// A ChaCha8 stream's position, so a checkpoint can restore it exactly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RngState {
    /// The 32-byte key.
    pub seed: [u8; 32],
    /// The stream id.
    pub stream: u64,
    /// The word position within the stream (128-bit, as two halves: high, low).
    pub word_pos: [u64; 2],
}

impl RngState {
    /// Captures `rng`'s state.
    pub fn of(rng: &ChaCha8Rng) -> Self {
        let pos = rng.get_word_pos();
        RngState { seed: rng.get_seed(), stream: rng.get_stream(), word_pos: [(pos >> 64) as u64, pos as u64] }
    }

    /// Rebuilds the stream at the captured position.
    pub fn restore(&self) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(((self.word_pos[0] as u128) << 64) | self.word_pos[1] as u128);
        rng
    }
}

/// One stored step. `log_prob`, `value` and `reward` hold one entry per value stream: one with
/// the team critic, UAV k's at index k with the per-UAV critic.
#[derive(Debug, Clone)]
pub struct Transition {
    /// The state acted in.
    pub obs: Observation,
    /// The unclipped sampled action (what PPO's log-probabilities refer to).
    pub action: Vec<f32>,
    /// `log pi_old(a|s)` (team), or each UAV's `log pi_old(a_k|s)`.
    pub log_prob: Vec<f32>,
    /// `V_old(s)`, or each UAV's value.
    pub value: Vec<f32>,
    /// The team reward, or each UAV's difference reward (scaled by the update once the rollout
    /// is complete, if reward normalisation is on).
    pub reward: Vec<f64>,
    /// The episode ended after this step (always a truncation at `T_max` in this env).
    pub end: bool,
}

/// Summary of one finished episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeReport {
    /// Which actor ran it.
    pub actor: usize,
    /// The actor's episode number (from 0).
    pub episode: usize,
    /// The episode's seed.
    pub seed: u64,
    /// Accumulated (unscaled) reward.
    pub reward: f64,
    /// Accumulated efficiency part of the reward.
    pub reward_efficiency: f64,
    /// Accumulated fairness part of the reward.
    pub reward_fairness: f64,
    /// Accumulated penalty count.
    pub penalty: f64,
    /// The episode's KPIs at its end.
    pub kpis: Kpis,
}

/// One actor: an environment, its current state, and its random streams.
pub struct Actor {
    /// The actor's index (fixes its streams and its place in every reduction).
    pub id: usize,
    /// Its environment.
    pub env: Env,
    /// The current observation.
    pub obs: Observation,
    /// Draws episode seeds.
    pub episode_rng: ChaCha8Rng,
    /// Samples actions.
    pub action_rng: ChaCha8Rng,
    /// Shuffles minibatches.
    pub shuffle_rng: ChaCha8Rng,
    /// Episodes finished so far.
    pub episodes: usize,
    /// The running episode's seed and accumulated reward parts.
    pub current: EpisodeReport,
    /// Scales this actor's rewards (optional reward normalisation).
    pub reward_scaler: Option<RewardScaler>,
    /// Learn from each UAV's own reward (the per-UAV critic) instead of the team's.
    pub per_uav_rewards: bool,
}

impl Actor {
    /// An actor about to start its first episode. `fixed_seed` replays one layout every episode;
    /// `reward_gamma` turns on reward scaling with that discount; `per_uav_rewards` stores each
    /// UAV's own reward (one stream per UAV) instead of the team's.
    pub fn new(
        id: usize,
        env: Env,
        run_seed: u64,
        fixed_seed: Option<u64>,
        reward_gamma: Option<f64>,
        per_uav_rewards: bool,
    ) -> Self {
        let streams = if per_uav_rewards { env.config().num_uavs } else { 1 };
        let mut actor = Actor {
            id,
            obs: Observation { image: crate::env::Image::zeros(1), graph: Default::default() },
            env,
            episode_rng: stream(run_seed, id, Purpose::Episodes),
            action_rng: stream(run_seed, id, Purpose::Actions),
            shuffle_rng: stream(run_seed, id, Purpose::Shuffle),
            episodes: 0,
            current: EpisodeReport {
                actor: id,
                episode: 0,
                seed: 0,
                reward: 0.0,
                reward_efficiency: 0.0,
                reward_fairness: 0.0,
                penalty: 0.0,
                kpis: Kpis::default(),
            },
            reward_scaler: reward_gamma.map(|g| RewardScaler::new(streams, g)),
            per_uav_rewards,
        };
        actor.start_episode(fixed_seed);
        actor
    }

    /// Resets the env for the next episode (the seed is drawn even when a fixed one is used, so
    /// the stream's position depends only on the episode count).
    pub fn start_episode(&mut self, fixed_seed: Option<u64>) {
        let drawn: u64 = self.episode_rng.random();
        self.begin(fixed_seed.unwrap_or(drawn));
    }

    /// Resets the env with `seed` and clears the episode's running sums.
    pub fn begin(&mut self, seed: u64) {
        self.obs = self.env.reset(seed);
        self.current = EpisodeReport {
            actor: self.id,
            episode: self.episodes,
            seed,
            reward: 0.0,
            reward_efficiency: 0.0,
            reward_fairness: 0.0,
            penalty: 0.0,
            kpis: Kpis::default(),
        };
    }

    /// Steps the env with `action` clipped to `[-1, 1]`, adds the reward's parts to the running
    /// episode, and normalises the new observation's node features with `obs_norm`. Returns the
    /// transition (holding the unclipped action), the episode's report if it ended, and the raw
    /// node features.
    fn step(
        &mut self,
        action: Vec<f32>,
        log_prob: Vec<f32>,
        value: Vec<f32>,
        obs_norm: Option<&RunningMeanStd>,
    ) -> Result<StepOutcome, EnvError> {
        let clipped: Vec<f32> = action.iter().map(|a| a.clamp(-1.0, 1.0)).collect();
        let mut step = self.env.step(&clipped)?;
        let raw = normalize_nodes(&mut step.obs, obs_norm);
        let c = &mut self.current;
        c.reward += step.reward;
        c.reward_efficiency += step.parts.efficiency;
        c.reward_fairness += step.parts.fairness;
        c.penalty += step.parts.penalty;
        let reward = if self.per_uav_rewards { std::mem::take(&mut step.uav_rewards) } else { vec![step.reward] };
        let obs = std::mem::replace(&mut self.obs, step.obs);
        let report = step.done.then(|| {
            self.current.kpis = self.env.kpis();
            self.episodes += 1;
            self.current
        });
        Ok((Transition { obs, action, log_prob, value, reward, end: step.done }, report, raw))
    }
}

/// What a rollout produced.
pub struct Rollout {
    /// One trajectory per actor, with raw rewards (the update scales them, if asked).
    pub trajectories: Vec<Vec<Transition>>,
    /// `V(s_T)` of every actor's last state reached (the bootstrap at the truncation), one per
    /// value stream.
    pub bootstrap: Vec<Vec<f32>>,
    /// Episodes that finished.
    pub finished: Vec<EpisodeReport>,
    /// Raw (unnormalised) node features seen, actor by actor, for the running statistics.
    pub raw_nodes: Vec<f64>,
}

/// One actor's step: the stored transition, the episode it finished (if any), and the raw node
/// features of the new observation (for the running statistics).
type StepOutcome = (Transition, Option<EpisodeReport>, Vec<f64>);

/// Seconds spent in the two halves of a rollout.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RolloutTime {
    /// Policy inference, s.
    pub inference_s: f64,
    /// Environment steps, s.
    pub env_s: f64,
}

/// Normalises an observation's node features in place with frozen statistics, and returns the
/// raw values it replaced.
fn normalize_nodes(obs: &mut Observation, stats: Option<&RunningMeanStd>) -> Vec<f64> {
    let Some(stats) = stats else { return Vec::new() };
    let flat = &mut obs.graph.node_features[..];
    let raw = flat.iter().map(|&v| v as f64).collect();
    stats.normalize(flat, 10.0);
    raw
}

/// Every actor in `actors` steps its env `steps` times with `model`. The policy runs once per
/// step on the batch of all their observations (an inference tape); each actor samples from its
/// own stream; the envs step in parallel. `obs_norm` (frozen for the whole rollout) normalises
/// node features as they arrive, so the stored observations are exactly what the policy saw.
/// An actor whose episode ended starts its next one after the bootstrap values are taken.
pub fn collect(
    model: &ActorCritic<f32>,
    actors: &mut [Actor],
    steps: usize,
    obs_norm: Option<&RunningMeanStd>,
    fixed_seed: Option<u64>,
    time: &mut RolloutTime,
) -> Result<Rollout, RolloutError> {
    let n = actors.len();
    let mut trajectories: Vec<Vec<Transition>> = (0..n).map(|_| Vec::with_capacity(steps)).collect();
    let mut raw_per_actor: Vec<Vec<f64>> = vec![Vec::new(); n];
    let mut finished = Vec::new();
    let mut tape = Tape::<f32>::inference();
    let bound = model.bind(&mut tape);
    for (a, raw) in actors.iter_mut().zip(&mut raw_per_actor) {
        if a.env.slot() == 0 {
            raw.extend(normalize_nodes(&mut a.obs, obs_norm));
        }
    }
    for _ in 0..steps {
        let t_inf = Instant::now();
        let acting = act(model, &mut tape, &bound, actors)?;
        time.inference_s += t_inf.elapsed().as_secs_f64();
        let t_env = Instant::now();
        let results = step_envs(actors, acting, obs_norm);
        time.env_s += t_env.elapsed().as_secs_f64();
        for (i, r) in results.into_iter().enumerate() {
            let (t, report, raw) = r?;
            trajectories[i].push(t);
            raw_per_actor[i].extend(raw);
            finished.extend(report);
        }
    }
    let t_inf = Instant::now();
    let bootstrap = state_values(model, &mut tape, &bound, actors)?;
    time.inference_s += t_inf.elapsed().as_secs_f64();
    for a in actors.iter_mut().filter(|a| a.env.slot() >= a.env.config().episode_slots) {
        a.start_episode(fixed_seed);
    }
    Ok(Rollout { trajectories, bootstrap, finished, raw_nodes: raw_per_actor.concat() })
}

/// What the policy chose for one step of every actor, in actor order.
struct Acting {
    /// The unclipped sampled actions.
    actions: Vec<Vec<f32>>,
    /// `log pi_old(a|s)` of each action, one per value stream.
    log_probs: Vec<Vec<f32>>,
    /// `V_old(s)` of each state acted in, one per value stream.
    values: Vec<Vec<f32>>,
}

/// The policy on the batch of every actor's observation, one forward pass on the inference tape
/// (cleared back to the bound parameters first); each actor samples its action from its own
/// stream.
fn act(
    model: &ActorCritic<f32>,
    tape: &mut Tape<f32>,
    bound: &Bound,
    actors: &mut [Actor],
) -> Result<Acting, RolloutError> {
    tape.truncate(bound.len());
    let obs: Vec<&Observation> = actors.iter().map(|a| &a.obs).collect();
    let out = model.forward(tape, bound, &batch(&obs)?)?;
    let a_dim = tape.shape(out.log_std)[0];
    let streams = model.config().value_streams();
    let log_std: Vec<f32> = tape.value(out.log_std).iter().copied().collect();
    let values = per_stream(tape.value(out.value).iter().copied().collect(), streams);
    let means = tape.value(out.mean).as_slice().map(<[f32]>::to_vec).unwrap_or_default();
    let actions: Vec<Vec<f32>> = actors
        .iter_mut()
        .zip(means.chunks_exact(a_dim))
        .map(|(a, mu)| gaussian::sample(mu, &log_std, &mut a.action_rng))
        .collect();
    // log pi_old with the same tape code as the update's, so the first ratio is exactly 1.
    let flat: Vec<f32> = actions.iter().flatten().copied().collect();
    let av = tape.constant_from(&[actors.len(), a_dim], &flat).map_err(NnError::from)?;
    let lp = stream_log_prob(tape, model, out.mean, out.log_std, av)?;
    let log_probs = per_stream(tape.value(lp).iter().copied().collect(), streams);
    Ok(Acting { actions, log_probs, values })
}

/// Splits state-major values into one row of `streams` per state.
fn per_stream(flat: Vec<f32>, streams: usize) -> Vec<Vec<f32>> {
    flat.chunks_exact(streams).map(<[f32]>::to_vec).collect()
}

/// Every actor's env takes its step with the policy's action, in parallel.
fn step_envs(
    actors: &mut [Actor],
    acting: Acting,
    obs_norm: Option<&RunningMeanStd>,
) -> Vec<Result<StepOutcome, EnvError>> {
    let Acting { actions, log_probs, values } = acting;
    actors
        .par_iter_mut()
        .zip(actions.into_par_iter())
        .zip(log_probs.into_par_iter().zip(values.into_par_iter()))
        .map(|((actor, action), (log_prob, value))| actor.step(action, log_prob, value, obs_norm))
        .collect()
}

/// `V(s)` of every actor's current state, before any reset: the bootstrap at a truncation (not
/// a termination).
fn state_values(
    model: &ActorCritic<f32>,
    tape: &mut Tape<f32>,
    bound: &Bound,
    actors: &[Actor],
) -> Result<Vec<Vec<f32>>, RolloutError> {
    tape.truncate(bound.len());
    let obs: Vec<&Observation> = actors.iter().map(|a| &a.obs).collect();
    let out = model.forward(tape, bound, &batch(&obs)?)?;
    Ok(per_stream(tape.value(out.value).iter().copied().collect(), model.config().value_streams()))
}

/// A rollout failed.
#[derive(Debug, thiserror::Error)]
pub enum RolloutError {
    /// The network failed.
    #[error(transparent)]
    Nn(#[from] NnError),
    /// The simulator failed.
    #[error(transparent)]
    Env(#[from] EnvError),
}
