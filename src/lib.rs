//! # mmdegat
//!
//! A pure-Rust, from-scratch research kernel that reproduces *"A Multi-Modal DRL Framework for Fair
//! and Efficient Multi-UAV Communication Coverage"* (MM-DEGAT).
//!
//! The crate is layered; data flows one way:
//!
//! ```text
//! env -> observation -> nn encoder -> policy -> action -> env
//! rollouts -> rl -> nn gradients (autodiff) -> optimizer
//! ```
//!
//! - [`autodiff`]: a small reverse-mode automatic differentiation engine over `ndarray`, generic over
//!   `f32`/`f64`, with every operation's gradient checked against finite differences.
//! - [`env`](mod@env): the multi-UAV coverage simulator (physics, KPIs, reward, image and graph
//!   observations, no-fly zones), the paper's Greedy baseline, a seeded random policy and the
//!   hand-written Patrol reference.
//! - [`nn`]: layers (CNN, DEGAT, GCN, pooling, cross-attention, gated fusion, heads), the
//!   MM-DEGAT and baseline actor-critic models, Adam, gradient clipping and checkpoints.
//! - [`rl`]: PPO (Alg. 1) and the distributed actor-learner (Alg. 2-3).
//! - [`experiment`]: train/eval runners, run directories and manifests, the reproduction presets
//!   and job plan, reports with confidence intervals, and learning-curve plots.
//! - [`cli`]: the command-line program's subcommands (the `mmdegat` binary is a thin wrapper).
//!
//! ## Where to start reading
//!
//! A student who wants to see every piece once, in the order each builds on the last:
//!
//! 1. `autodiff/tape.rs`: the tape, how a value remembers the op that made it, and `backward`.
//! 2. `autodiff/ops/matmul.rs`: one op whole, its forward and its backward, the plain
//!    reference backward beside the fast one (every op's gradient check: `autodiff/checks.rs`).
//! 3. `nn/linear.rs`: the smallest layer, parameters on the tape.
//! 4. `nn/model.rs`: MM-DEGAT and the baselines assembled from the layers (Section IV).
//! 5. `rl/update.rs`: one PPO update end to end (Alg. 1).
//! 6. `env/sim.rs`: one slot of the simulator (Section III), what the policy acts on.
//!
//! The "From the paper to the code" table of docs/ARCHITECTURE.md maps each equation of the paper
//! to the function that implements it.

pub mod autodiff;
pub mod cli;
pub mod env;
pub mod experiment;
pub mod nn;
pub mod rl;
