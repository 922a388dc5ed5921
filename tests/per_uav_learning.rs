//! A learning test that needs per-UAV control: PPO with the per-UAV actor head learns it, the
//! paper's joint head cannot.
//!
//! The task is a one-step contextual bandit built from the crate's real model, PPO loss and
//! optimizer (no env):
//!
//! ```text
//! state:   K = 2 UAV nodes at uniform random positions p_k in [0, 1]^2, M = 2 station nodes at
//!          (0.25, 0.25) and (0.75, 0.75); node features as the env's
//!          UAV [1, 0, 0, x, y, 1, 1, 0], station [0, 0, 1, x, y, 0, 0, 0]; edges: a self-loop on
//!          every node and both directions between every UAV and every station, edge features
//!          [dx, dy, dist] of dst - src (zeros on the self-loops); images all zeros (ignored).
//! oracle:  d_k = (c - p_k) / |c - p_k|, the unit vector from UAV k toward the centre c = (0.5, 0.5)
//! reward:  r = -(1/K) sum_k |clip(a_k, -1, 1) - d_k|^2     (zero action: -1, oracle: 0)
//! score:   fraction of oracle = 1 + r, averaged over a fixed held-out set, mean action
//! ```
//!
//! Why it needs per-UAV control: the two UAV nodes have identical features apart from their
//! positions and identical edges, so swapping the UAVs' positions gives an isomorphic graph
//! whose pooled (permutation-invariant) feature is exactly the same, while the right actions
//! swap. A joint head reads only that pooled feature, so it must give both orderings the same
//! pair of actions and cannot tie output k to UAV k; the per-UAV head reads UAV k's own node
//! embedding beside it, and permuting the UAVs permutes its actions.
//!
//! Training is PPO as the crate's learner runs it, on one-step episodes (the return is the
//! reward): each iteration samples a fresh batch of states, samples actions from the Gaussian on
//! an inference tape (old log-probs computed on that tape exactly as `rl::rollout` does, so the
//! first ratio is 1), and takes several epochs of minibatch steps of `ppo_loss` with gradient
//! clipping and Adam. Everything is seeded, so the test is deterministic.

use std::error::Error;
use std::time::Instant;

use mmdegat::autodiff::{Tape, Tensor};
use mmdegat::experiment::presets::tiny_model;
use mmdegat::nn::{
    clip_grad_norm, gaussian_log_prob, ActorCritic, ActorHeadKind, Adam, Graph, GraphBatch, ImageBatch, ModelConfig,
    ModelKind, ObsBatch,
};
use mmdegat::rl::gaussian;
use mmdegat::rl::ppo::{normalize_advantages, ppo_loss, Minibatch};
use mmdegat::rl::PpoConfig;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

type TestResult<T = ()> = Result<T, Box<dyn Error>>;

/// UAVs per state.
const K: usize = 2;
/// The stations' fixed positions.
const STATIONS: [[f64; 2]; 2] = [[0.25, 0.25], [0.75, 0.75]];
/// The point every UAV should head for.
const CENTRE: [f64; 2] = [0.5, 0.5];
/// The network under test: DEGAT-PPO, which learns the task in fewer iterations than GCN-PPO
/// (0.98 of the oracle after 80 iterations, where GCN-PPO is near 0.92 after 150) and is cheap
/// enough on the tiny sizes.
const MODEL: ModelKind = ModelKind::DegatPpo;
/// PPO iterations (each a fresh batch of `BATCH` states).
const ITERATIONS: usize = 100;
/// States per iteration.
const BATCH: usize = 64;
/// Held-out evaluation states.
const EVAL_STATES: usize = 256;

/// One state: the UAVs' positions.
type State = [[f64; 2]; K];

fn random_state(rng: &mut ChaCha8Rng) -> State {
    std::array::from_fn(|_| [rng.random::<f64>(), rng.random::<f64>()])
}

/// The oracle action of every UAV: the unit vector toward the centre.
fn oracle(state: &State) -> [[f64; 2]; K] {
    state.map(|p| {
        let (dx, dy) = (CENTRE[0] - p[0], CENTRE[1] - p[1]);
        let n = (dx * dx + dy * dy).sqrt().max(1e-12);
        [dx / n, dy / n]
    })
}

/// `-(1/K) sum_k |clip(a_k, -1, 1) - d_k|^2` for an action laid out as the model's
/// (UAV k's x, y at 2k, 2k + 1).
fn reward(state: &State, action: &[f32]) -> f64 {
    let d = oracle(state);
    let err: f64 = (0..K)
        .map(|k| (0..2).map(|c| (action[2 * k + c].clamp(-1.0, 1.0) as f64 - d[k][c]).powi(2)).sum::<f64>())
        .sum();
    -err / K as f64
}

/// The state's graph, laid out as the env's: UAVs are nodes `0..K`, then the stations.
fn graph(state: &State) -> TestResult<Graph<f32>> {
    let pos: Vec<[f64; 2]> = state.iter().chain(&STATIONS).copied().collect();
    let mut nodes = Vec::with_capacity(pos.len() * 8);
    for (i, p) in pos.iter().enumerate() {
        let (x, y) = (p[0] as f32, p[1] as f32);
        if i < K {
            nodes.extend([1.0, 0.0, 0.0, x, y, 1.0, 1.0, 0.0]);
        } else {
            nodes.extend([0.0, 0.0, 1.0, x, y, 0.0, 0.0, 0.0]);
        }
    }
    let (mut src, mut dst, mut edges) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..pos.len() {
        src.push(i);
        dst.push(i);
        edges.extend([0.0f32; 3]);
    }
    for u in 0..K {
        for s in K..pos.len() {
            for (a, b) in [(u, s), (s, u)] {
                let (dx, dy) = (pos[b][0] - pos[a][0], pos[b][1] - pos[a][1]);
                src.push(a);
                dst.push(b);
                edges.extend([dx as f32, dy as f32, (dx * dx + dy * dy).sqrt() as f32]);
            }
        }
    }
    let e = src.len();
    Ok(Graph {
        node_features: Tensor::from_shape_vec(vec![pos.len(), 8], nodes)?,
        src,
        dst,
        edge_features: Tensor::from_shape_vec(vec![e, 3], edges)?,
    })
}

/// A batch of observations of `states` (zero images: the graph models do not read them).
fn obs_batch(states: &[State], image_size: usize, channels: usize) -> TestResult<ObsBatch<f32>> {
    let graphs = states.iter().map(graph).collect::<TestResult<Vec<_>>>()?;
    let images = ImageBatch::new(Tensor::zeros(vec![states.len(), channels, image_size, image_size]))?;
    Ok(ObsBatch::new(images, GraphBatch::from_graphs(&graphs)?)?)
}

/// A trained network's scores.
struct Outcome {
    /// Fraction of oracle on the held-out states (mean actions, no sampling).
    fraction: f64,
    /// The largest change of any mean-action coordinate when the two UAVs swap positions (the
    /// action index is kept, not permuted): about 0 for a head that cannot tell them apart.
    swap_gap: f32,
}

/// The PPO settings of this test.
fn ppo_config() -> PpoConfig {
    PpoConfig {
        learning_rate: 3e-3,
        minibatch_size: 16,
        epochs: 4,
        clip_epsilon: 0.2,
        max_grad_norm: 0.5,
        entropy_coef: 0.0,
        ..Default::default()
    }
}

/// Trains a `MODEL` network with actor head `head` for `ITERATIONS` PPO iterations from `seed`
/// and evaluates it on the held-out states.
fn train_and_evaluate(head: ActorHeadKind, seed: u64, held_out: &[State]) -> TestResult<Outcome> {
    let config = ModelConfig { actor_head: head, bounded_mean: true, ..tiny_model(MODEL, K) };
    let (image_size, channels) = (config.cnn.image_size, config.cnn.in_channels);
    let mut model = ActorCritic::<f32>::new(config, seed)?;
    let cfg = ppo_config();
    let mut adam = Adam::new(model.params(), cfg.learning_rate);
    // Separate streams for states, action noise and minibatch shuffles, so changing one use
    // does not shift the others.
    let mut state_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5741_7465);
    let mut action_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4163_7469);
    let mut shuffle_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5368_7566);
    let a_dim = 2 * K;
    for _ in 0..ITERATIONS {
        let states: Vec<State> = (0..BATCH).map(|_| random_state(&mut state_rng)).collect();
        let obs = obs_batch(&states, image_size, channels)?;
        // Act on an inference tape, as a rollout does.
        let (actions, log_probs, values) = {
            let mut tape = Tape::<f32>::inference();
            let bound = model.bind(&mut tape);
            let out = model.forward(&mut tape, &bound, &obs)?;
            let log_std: Vec<f32> = tape.value(out.log_std).iter().copied().collect();
            let means: Vec<f32> = tape.value(out.mean).iter().copied().collect();
            let actions: Vec<f32> =
                means.chunks_exact(a_dim).flat_map(|mu| gaussian::sample(mu, &log_std, &mut action_rng)).collect();
            // log pi_old with the same tape code as the loss's, so the first ratio is exactly 1.
            let av = tape.constant_from(&[BATCH, a_dim], &actions)?;
            let lp = gaussian_log_prob(&mut tape, out.mean, out.log_std, av)?;
            let log_probs: Vec<f32> = tape.value(lp).iter().copied().collect();
            let values: Vec<f32> = tape.value(out.value).iter().copied().collect();
            (actions, log_probs, values)
        };
        // One-step episodes: the return is the reward.
        let rewards: Vec<f64> = states.iter().zip(actions.chunks_exact(a_dim)).map(|(s, a)| reward(s, a)).collect();
        for _ in 0..cfg.epochs {
            let mut order: Vec<usize> = (0..BATCH).collect();
            order.shuffle(&mut shuffle_rng);
            for idx in order.chunks(cfg.minibatch_size) {
                let mb_states: Vec<State> = idx.iter().map(|&i| states[i]).collect();
                let mb_actions: Vec<f32> =
                    idx.iter().flat_map(|&i| actions[i * a_dim..(i + 1) * a_dim].iter().copied()).collect();
                let mb = Minibatch {
                    obs: obs_batch(&mb_states, image_size, channels)?,
                    actions: Tensor::from_shape_vec(vec![idx.len(), a_dim], mb_actions)?,
                    old_log_probs: idx.iter().map(|&i| log_probs[i]).collect(),
                    // Normalised per minibatch, as the crate's learner does.
                    advantages: normalize_advantages(&idx.iter().map(|&i| rewards[i]).collect::<Vec<_>>()),
                    returns: idx.iter().map(|&i| rewards[i] as f32).collect(),
                    old_values: idx.iter().map(|&i| values[i]).collect(),
                };
                let mut tape = Tape::<f32>::new();
                let bound = model.bind(&mut tape);
                let (loss, _) = ppo_loss(&mut tape, &model, &bound, &mb, &cfg)?;
                tape.backward(loss)?;
                let mut grads = bound.grads(&tape);
                clip_grad_norm(&mut grads, cfg.max_grad_norm);
                adam.step(model.params_mut(), &grads)?;
            }
        }
    }
    // Evaluate the mean action, on the held-out states and on the same states with the UAVs swapped.
    let swapped: Vec<State> = held_out.iter().map(|s| [s[1], s[0]]).collect();
    let means = mean_actions(&model, held_out, image_size, channels)?;
    let means_swapped = mean_actions(&model, &swapped, image_size, channels)?;
    let total: f64 = held_out.iter().zip(means.chunks_exact(a_dim)).map(|(s, a)| 1.0 + reward(s, a)).sum();
    let swap_gap = means.iter().zip(&means_swapped).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    Ok(Outcome { fraction: total / held_out.len() as f64, swap_gap })
}

/// The model's mean actions `[states, 2K]`, flattened.
fn mean_actions(
    model: &ActorCritic<f32>,
    states: &[State],
    image_size: usize,
    channels: usize,
) -> TestResult<Vec<f32>> {
    let obs = obs_batch(states, image_size, channels)?;
    let mut tape = Tape::<f32>::inference();
    let bound = model.bind(&mut tape);
    let out = model.forward(&mut tape, &bound, &obs)?;
    Ok(tape.value(out.mean).iter().copied().collect())
}

/// The best fraction of oracle a swap-blind head can reach on `states`: for each unordered pair
/// of positions it must output the same pair of actions for both orderings, which (both orderings
/// being equally likely) is best at `a_0 = a_1 = (d_0 + d_1) / 2`.
fn symmetric_optimum(states: &[State]) -> f64 {
    let total: f64 = states
        .iter()
        .map(|s| {
            let d = oracle(s);
            let m = [(d[0][0] + d[1][0]) / 2.0, (d[0][1] + d[1][1]) / 2.0];
            1.0 + reward(s, &[m[0] as f32, m[1] as f32, m[0] as f32, m[1] as f32])
        })
        .sum();
    total / states.len() as f64
}

#[test]
fn the_per_uav_head_learns_per_uav_control_and_the_joint_head_cannot() -> TestResult {
    let start = Instant::now();
    let mut eval_rng = ChaCha8Rng::seed_from_u64(2024);
    let held_out: Vec<State> = (0..EVAL_STATES).map(|_| random_state(&mut eval_rng)).collect();
    let seed = 7;
    let per_uav_run = train_and_evaluate(ActorHeadKind::PerUav, seed, &held_out)?;
    let joint_run = train_and_evaluate(ActorHeadKind::Joint, seed, &held_out)?;
    let (per_uav, joint) = (per_uav_run.fraction, joint_run.fraction);
    let bound = symmetric_optimum(&held_out);
    eprintln!(
        "{MODEL}, {ITERATIONS} PPO iterations of {BATCH} states: fraction of oracle per-uav {per_uav:.3}, \
         joint {joint:.3} (swap-blind optimum on the held-out set {bound:.3}); largest mean change when the UAVs \
         swap: per-uav {:.2e}, joint {:.2e}; {:.1} s",
        per_uav_run.swap_gap,
        joint_run.swap_gap,
        start.elapsed().as_secs_f64()
    );
    // The premise: the joint head's actions do not change when the UAVs swap places (up to the
    // float rounding of a different summation order), the per-UAV head's do.
    assert!(joint_run.swap_gap < 1e-4, "the joint head tells the UAVs apart: gap {:.2e}", joint_run.swap_gap);
    assert!(
        per_uav_run.swap_gap > 0.5,
        "the per-UAV head ignores which UAV is where: gap {:.2e}",
        per_uav_run.swap_gap
    );
    // The joint head's best possible score. It sees the same pooled feature for (p_0, p_1) and
    // (p_1, p_0), so it gives both the same actions (a_0, a_1); averaged over the two orderings
    // the error is (|a_0 - d_0|^2 + |a_1 - d_1|^2 + |a_0 - d_1|^2 + |a_1 - d_0|^2) / 4, least at
    // a_0 = a_1 = (d_0 + d_1) / 2, where it is |d_0 - d_1|^2 / 4 = (1 - d_0 . d_1) / 2. The
    // positions are independent and symmetric about the centre, so E[d_0 . d_1] = |E d|^2 = 0
    // and the best expected fraction of oracle is exactly 1/2 (`bound` is that optimum measured on
    // the held-out states).
    assert!((bound - 0.5).abs() < 0.05, "swap-blind optimum {bound:.3} should be near 1/2");
    assert!(per_uav >= 0.9, "the per-UAV head reached only {per_uav:.3} of the oracle");
    assert!(joint <= 0.6, "the joint head reached {joint:.3}, beyond what a swap-blind head can");
    assert!(per_uav - joint >= 0.3, "per-UAV {per_uav:.3} does not clearly beat joint {joint:.3}");
    Ok(())
}
