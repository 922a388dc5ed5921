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
//!   observations) and the Greedy and random policies.
//! - [`nn`]: layers (CNN, DEGAT, GCN, pooling, cross-attention, gated fusion, heads), the
//!   MM-DEGAT and baseline actor-critic models, Adam, gradient clipping and checkpoints.
//! - [`rl`]: PPO (Alg. 1) and the distributed actor-learner (Alg. 2-3).
//! - [`experiment`]: train/eval runners, run directories and manifests, the reproduction presets
//!   and job plan, reports with confidence intervals, and learning-curve plots.
//! - [`cli`]: the command-line program's subcommands (the `mmdegat` binary is a thin wrapper).

pub mod autodiff;
pub mod cli;
pub mod env;
pub mod experiment;
pub mod nn;
pub mod rl;
