//! Actors and their rollouts: each actor owns an environment and its own seeded random streams,
//! and records one trajectory per update.
//!
//! Every actor's randomness comes from ChaCha8 streams keyed by the run seed with a stream id
//! per (actor, purpose) — episode seeds, action sampling, minibatch shuffling — so no actor's
//! draws depend on another's, on the thread that ran it, or on timing.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::env::kpi::Kpis;
use crate::env::{Env, Observation};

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

/// One stored step.
#[derive(Debug, Clone)]
pub struct Transition {
    /// The state acted in.
    pub obs: Observation,
    /// The unclipped sampled action (what PPO's log-probabilities refer to).
    pub action: Vec<f32>,
    /// `log pi_old(a|s)`.
    pub log_prob: f32,
    /// `V_old(s)`.
    pub value: f32,
    /// The (possibly scaled) reward.
    pub reward: f64,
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
}

impl Actor {
    /// An actor about to start its first episode. `fixed_seed` replays one layout every episode.
    pub fn new(id: usize, env: Env, run_seed: u64, fixed_seed: Option<u64>) -> Self {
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
}
