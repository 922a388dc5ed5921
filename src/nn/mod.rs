//! Neural network layers and the MM-DEGAT / baseline actor-critic models, built on
//! [`crate::autodiff`].
//!
//! How a batch flows through the network (sizes of the spec, B states):
//!
//! ```text
//! ObsBatch { images [B, 2, 64, 64], graphs: GraphBatch (disjoint union, node_graph) }
//!   image -> CnnEncoder -> f_img [B, 256], image tokens [B, 64, 32]           (conv)
//!   graph -> DegatEncoder (2 layers) -> node embeddings [B (K+N+M), 64]        (degat)
//!         -> AttnPool -> [B, 64] -> Linear, ReLU -> f_graph [B, 256]          (pool)
//!   enh_g = CrossAttention(f_graph over image tokens)                          (attention)
//!   enh_i = CrossAttention(f_img over node embeddings [B, K+N+M, 64])
//!   GatedFusion: LN(f_graph + enh_g), LN(f_img + enh_i), gate [B, 2] -> f_fused (fusion, norm)
//!   actor: per UAV k, [UAV k's node embedding || f_fused] -> tanh mean [B, 2K]; log_std [2K]
//!   critic: f_fused -> value [B]                                               (heads)
//! ```
//!
//! The baselines drop parts: CNN-PPO feeds f_img to the heads, DEGAT-PPO f_graph, GCN-PPO a
//! mean-pooled two-layer GCN (gcn); CNN-PPO, which has no graph embedding, gives the per-UAV
//! actor UAV k's own node features (position, altitude, battery, charging flag).
//! [`model::ActorCritic`] assembles all four ([`model::ModelKind`]).
//!
//! Parameters live in a named [`params::ParamStore`]; layers hold ids into it. A pass binds the
//! store onto a tape ([`params::ParamStore::bind`]), runs [`model::ActorCritic::forward`], and
//! after `backward` reads gradients in store order ([`params::Bound::grads`]) for
//! [`adam::clip_grad_norm`] and [`adam::Adam::step`]. [`checkpoint`] saves and loads the store
//! and Adam's state; [`init`] draws the seeded orthogonal initial weights; [`synthetic`] builds
//! the benchmark workload. Every layer is generic over [`crate::autodiff::Real`], so the f64
//! gradient checks in the tests run the code that trains in f32.

pub mod adam;
pub mod attention;
pub mod batch;
pub mod checkpoint;
pub mod conv;
pub mod degat;
pub mod error;
pub mod fusion;
pub mod gcn;
pub mod heads;
pub mod init;
pub mod linear;
pub mod model;
pub mod norm;
pub mod params;
pub mod pool;
pub mod synthetic;
#[cfg(test)]
pub(crate) mod testing;

pub use adam::{clip_grad_norm, grad_norm, Adam};
pub use batch::{Graph, GraphBatch, ImageBatch, ObsBatch};
pub use error::{NnError, Result};
pub use fusion::{GateGradient, GateInit};
pub use heads::{gaussian_entropy, gaussian_log_prob, gaussian_log_prob_per_uav, ActorHeadKind, CriticHeadKind};
pub use model::{ActorCritic, ModelConfig, ModelKind, ModelOutput, ObsVars};
pub use params::{Bound, ParamId, ParamStore};
