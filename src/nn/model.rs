//! The actor-critic networks: MM-DEGAT and the three learned baselines, sharing the heads.
//!
//! ```text
//! mm-degat:  image -> CNN -> f_img, image tokens      graph -> DEGAT x2 -> node tokens
//!                                                                -> AttnPool -> Linear, ReLU -> f_graph
//!            enh_g = CrossAttn(f_graph -> image tokens), enh_i = CrossAttn(f_img -> node tokens)
//!            fused, gate = GatedFusion(f_graph, enh_g, f_img, enh_i)
//! cnn-ppo:   fused = f_img
//! degat-ppo: fused = f_graph
//! gcn-ppo:   fused = ReLU(Linear(mean_pool(GCN x2 (graph))))
//! all:       mean = actor(fused, UAV embeddings), value = critic(fused (, UAV embeddings)), log_std
//! ```
//!
//! The per-UAV actor (the default, [`ActorHeadKind::PerUav`]) reads UAV k's own embedding beside
//! the fused feature: its node embedding from the last graph layer (rows `b (K+N+M) + k`, since
//! UAVs are nodes `0..K` of every graph), or for CNN-PPO, which has no graph encoder, UAV k's raw
//! node features (type, position, altitude, battery, charging flag). The per-UAV critic
//! ([`CriticHeadKind::PerUav`], not the default) reads the same per-UAV input and gives one value
//! per UAV.
//!
//! A model is a [`ParamStore`] plus the layers' parameter ids; [`ActorCritic::forward`] runs it
//! on any tape, given the store bound onto that tape.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::autodiff::{Indices, Real, Tape, Var};

use super::attention::{AttentionConfig, CrossAttention};
use super::batch::{GraphBatch, ObsBatch};
use super::conv::{CnnConfig, CnnEncoder};
use super::degat::{DegatEncoder, Edges};
use super::error::{in_range, NnError, Result};
use super::fusion::{GateGradient, GateInit, GatedFusion};
use super::gcn::GcnEncoder;
use super::heads::{ActorHead, ActorHeadConfig, ActorHeadKind, CriticHead, CriticHeadConfig, CriticHeadKind};
use super::init::{Init, GAIN_HIDDEN};
use super::linear::Linear;
use super::params::{Bound, ParamStore};
use super::pool::{mean_pool, AttnPool};

/// Which network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// Image and graph, cross-attention and gated fusion (the paper's method).
    MmDegat,
    /// The CNN image encoder only.
    CnnPpo,
    /// DEGAT and attention pooling only.
    DegatPpo,
    /// Two GCN layers and mean pooling.
    GcnPpo,
}

impl ModelKind {
    /// Every kind, in the order of the paper's tables.
    pub const ALL: [ModelKind; 4] = [ModelKind::MmDegat, ModelKind::CnnPpo, ModelKind::DegatPpo, ModelKind::GcnPpo];

    /// The command-line name (`mm-degat`, `cnn-ppo`, `degat-ppo`, `gcn-ppo`).
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::MmDegat => "mm-degat",
            ModelKind::CnnPpo => "cnn-ppo",
            ModelKind::DegatPpo => "degat-ppo",
            ModelKind::GcnPpo => "gcn-ppo",
        }
    }

    /// Whether the model reads the image.
    pub fn uses_image(self) -> bool {
        matches!(self, ModelKind::MmDegat | ModelKind::CnnPpo)
    }

    /// Whether the model reads the graph.
    pub fn uses_graph(self) -> bool {
        !matches!(self, ModelKind::CnnPpo)
    }
}

impl fmt::Display for ModelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown model name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown model {0:?}; expected one of mm-degat, cnn-ppo, degat-ppo, gcn-ppo")]
pub struct UnknownModel(pub String);

impl FromStr for ModelKind {
    type Err = UnknownModel;

    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        ModelKind::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| UnknownModel(s.to_string()))
    }
}

/// Most units of one dense layer (`graph_hidden`, `d_model`, `head_hidden`, `cnn.out_dim`; the
/// spec uses 64 and 256): the widest weight, DEGAT's `[2 w + 3, w]`, is then 134 MB in f32, so every
/// layer with its gradient and Adam's two moments fits a 24 GiB machine.
pub const MAX_WIDTH: usize = 4096;

/// Most UAVs a model drives (the action has 2K numbers; the simulator allows as many).
pub const MAX_UAVS: usize = 64;

/// Most heads of DEGAT or the cross-attention (the spec uses 4).
pub const MAX_HEADS: usize = 64;

/// A model's kind and sizes (saved in checkpoints). [`ModelConfig::validate`] states each
/// field's range; [`ActorCritic::new`] checks it before allocating anything.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Which network.
    pub kind: ModelKind,
    /// K, the number of UAVs: the action has 2K numbers (`1..=`[`MAX_UAVS`]).
    pub num_uavs: usize,
    /// Node feature width (8, what the simulator produces; the trainer checks that).
    pub node_dim: usize,
    /// Edge feature width (3, what the simulator produces; the trainer checks that).
    pub edge_dim: usize,
    /// Graph encoder width (64; `1..=`[`MAX_WIDTH`], a multiple of `graph_heads` for DEGAT).
    pub graph_hidden: usize,
    /// DEGAT heads (4; `1..=`[`MAX_HEADS`]).
    pub graph_heads: usize,
    /// Width of f_graph, f_img and f_fused (256; `1..=`[`MAX_WIDTH`], a multiple of `attn_heads`
    /// for MM-DEGAT, equal to `cnn.out_dim` for the image models).
    pub d_model: usize,
    /// Cross-attention heads (4; `1..=`[`MAX_HEADS`]).
    pub attn_heads: usize,
    /// Hidden width of the actor and critic heads (256; `1..=`[`MAX_WIDTH`]).
    pub head_hidden: usize,
    /// The image encoder.
    pub cnn: CnnConfig,
    /// The actor head: `per-uav` (default) or the paper's literal `joint` head (ablation).
    #[serde(default)]
    pub actor_head: ActorHeadKind,
    /// Squash the Gaussian mean with tanh into (-1, 1), the range the env clips actions to
    /// (default true; false is the paper's unbounded mean).
    #[serde(default = "bounded_default")]
    pub bounded_mean: bool,
    /// The per-UAV actor also reads UAV k's one-hot index (true in every preset; false makes the
    /// actor exactly permutation-equivariant, and then two UAVs in the same state act alike and
    /// stay together). Absent from configs written before the field existed, whose networks
    /// were trained without it, so it defaults to false when absent.
    #[serde(default)]
    pub uav_identity: bool,
    /// The critic: `team` (default, the paper's: one value of the team reward's return) or
    /// `per-uav` (one value per UAV, of its own difference reward's return, so that PPO gives
    /// each UAV its own advantage; not in the paper).
    #[serde(default)]
    pub critic_head: CriticHeadKind,
    /// Where MM-DEGAT's fusion gate starts: `random` (default, an orthogonal draw like every
    /// layer's) or `graph` (graph weight 0.953 in every state; not in the paper; see
    /// [`GateInit`]). Only MM-DEGAT has a gate, so `graph` is an error for the other kinds.
    #[serde(default)]
    pub gate_init: GateInit,
    /// Which losses train MM-DEGAT's fusion gate: `all` (default, the paper's one fused vector
    /// for both heads) or `actor` (the critic's copy of the gate passes no gradient; not in the
    /// paper; see [`GateGradient`]). Left out of configs when `all`, so older configs and
    /// checkpoints keep their bytes; `actor` is an error for the kinds without a gate.
    #[serde(default, skip_serializing_if = "GateGradient::is_default")]
    pub gate_gradient: GateGradient,
}

fn bounded_default() -> bool {
    true
}

impl ModelConfig {
    /// The spec's sizes for `kind` with K = 4 UAVs.
    pub fn spec(kind: ModelKind) -> Self {
        ModelConfig {
            kind,
            num_uavs: 4,
            node_dim: 8,
            edge_dim: 3,
            graph_hidden: 64,
            graph_heads: 4,
            d_model: 256,
            attn_heads: 4,
            head_hidden: 256,
            cnn: CnnConfig::SPEC,
            actor_head: ActorHeadKind::PerUav,
            bounded_mean: true,
            uav_identity: true,
            critic_head: CriticHeadKind::Team,
            gate_init: GateInit::Random,
            gate_gradient: GateGradient::All,
        }
    }

    /// The spec's sizes with the paper-literal head (joint, unbounded mean): exactly the network
    /// of the PyTorch reference benchmark, which `mmdegat bench` times against it.
    pub fn reference(kind: ModelKind) -> Self {
        ModelConfig { actor_head: ActorHeadKind::Joint, bounded_mean: false, ..ModelConfig::spec(kind) }
    }

    /// Whether the network reads the graph's node features (the graph models, and CNN-PPO's
    /// per-UAV actor, which reads the UAV nodes' own features).
    pub fn reads_nodes(&self) -> bool {
        self.kind.uses_graph() || self.per_uav_input()
    }

    /// Whether a head reads each UAV's own embedding (the per-UAV actor or critic).
    pub fn per_uav_input(&self) -> bool {
        self.actor_head == ActorHeadKind::PerUav || self.critic_head == CriticHeadKind::PerUav
    }

    /// Value outputs per state: 1 for the team critic, K for the per-UAV one.
    pub fn value_streams(&self) -> usize {
        match self.critic_head {
            CriticHeadKind::Team => 1,
            CriticHeadKind::PerUav => self.num_uavs,
        }
    }

    /// The action width 2K.
    pub fn action_dim(&self) -> usize {
        2 * self.num_uavs
    }

    /// Checks every size, naming the first offending field as in a training config
    /// (`model.graph_heads`) and its allowed range. Every count lies in `1..=` its bound
    /// ([`MAX_UAVS`], [`MAX_WIDTH`], [`MAX_HEADS`], and [`CnnConfig::validate`]'s); DEGAT splits `graph_hidden` and the cross-attention
    /// `d_model` evenly over their heads; the image models feed f_img (`cnn.out_dim` wide) where
    /// the heads expect `d_model`. The CNN is checked for every kind, so that a config is valid or
    /// not whichever network it is later used with.
    pub fn validate(&self) -> Result<()> {
        in_range("model.num_uavs", self.num_uavs, MAX_UAVS)?;
        let widths = [
            ("model.node_dim", self.node_dim),
            ("model.edge_dim", self.edge_dim),
            ("model.graph_hidden", self.graph_hidden),
            ("model.d_model", self.d_model),
            ("model.head_hidden", self.head_hidden),
        ];
        for (field, v) in widths {
            in_range(field, v, MAX_WIDTH)?;
        }
        for (field, v) in [("model.graph_heads", self.graph_heads), ("model.attn_heads", self.attn_heads)] {
            in_range(field, v, MAX_HEADS)?;
        }
        let degat = matches!(self.kind, ModelKind::MmDegat | ModelKind::DegatPpo);
        if degat && !self.graph_hidden.is_multiple_of(self.graph_heads) {
            return Err(NnError::config(
                "model.graph_hidden",
                format!("must be a multiple of graph_heads = {} (got {})", self.graph_heads, self.graph_hidden),
            ));
        }
        if self.kind == ModelKind::MmDegat && !self.d_model.is_multiple_of(self.attn_heads) {
            return Err(NnError::config(
                "model.d_model",
                format!("must be a multiple of attn_heads = {} (got {})", self.attn_heads, self.d_model),
            ));
        }
        if self.gate_init != GateInit::Random && self.kind != ModelKind::MmDegat {
            return Err(NnError::config(
                "model.gate_init",
                format!("{} has no fusion gate (only mm-degat has one), so it must be random", self.kind),
            ));
        }
        if !self.gate_gradient.is_default() && self.kind != ModelKind::MmDegat {
            return Err(NnError::config(
                "model.gate_gradient",
                format!("{} has no fusion gate (only mm-degat has one), so it must be all", self.kind),
            ));
        }
        self.cnn.validate()?;
        if self.kind.uses_image() && self.cnn.out_dim != self.d_model {
            return Err(NnError::config(
                "model.cnn.out_dim",
                format!("must equal d_model = {} for {} (got {})", self.d_model, self.kind, self.cnn.out_dim),
            ));
        }
        Ok(())
    }
}

/// A network's outputs on a batch of B states.
#[derive(Debug, Clone, Copy)]
pub struct ModelOutput {
    /// Gaussian means `[B, 2K]`.
    pub mean: Var,
    /// State values: `[B]` (team critic) or `[B, K]` (per-UAV critic; UAV k's value at column k).
    pub value: Var,
    /// The log-std parameter `[2K]`.
    pub log_std: Var,
    /// MM-DEGAT's fusion gate `[B, 2]` (graph, image weight); `None` for the baselines.
    pub gate: Option<Var>,
}

/// A batch's inputs on a tape: the feature tensors as variables (so gradient checks can
/// differentiate with respect to them) and the graph structure.
#[derive(Debug, Clone, Copy)]
pub struct ObsVars<'a, T: Real> {
    /// Images `[B, C, H, W]` (needed by mm-degat and cnn-ppo).
    pub images: Option<Var>,
    /// Node features `[n, node_dim]` (needed by the graph models).
    pub node_features: Option<Var>,
    /// Edge features `[E, edge_dim]` (needed by the DEGAT models).
    pub edge_features: Option<Var>,
    /// Edge lists, node-to-graph map and batch size.
    pub graphs: &'a GraphBatch<T>,
}

impl<'a, T: Real> ObsVars<'a, T> {
    /// Records what a model of `config` reads of `obs` as constants.
    pub fn constants(tape: &mut Tape<T>, obs: &'a ObsBatch<T>, config: &ModelConfig) -> Self {
        let g = &obs.graphs;
        let kind = config.kind;
        ObsVars {
            images: kind.uses_image().then(|| tape.constant(obs.images.data.clone())),
            node_features: config.reads_nodes().then(|| tape.constant(g.node_features.clone())),
            edge_features: kind.uses_graph().then(|| tape.constant(g.edge_features.clone())),
            graphs: g,
        }
    }
}

/// MM-DEGAT's fusion layers: the two cross-attentions and the gate.
#[derive(Debug, Clone)]
struct Fusion {
    graph_from_img: CrossAttention,
    img_from_graph: CrossAttention,
    gate: GatedFusion,
}

/// DEGAT's graph branch: two DEGAT layers, attention pooling, then the projection to `d_model`.
#[derive(Debug, Clone)]
struct DegatBranch {
    encoder: DegatEncoder,
    pool: AttnPool,
    proj: Linear,
}

/// The layers below the heads, one variant per architecture, so that a network always holds
/// exactly the layers its kind needs (the variants follow [`ModelKind`]).
// One body per network, never in a collection: the variants' size difference costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
enum Body {
    /// CNN, DEGAT branch, cross-attention both ways and the gate.
    MmDegat { cnn: CnnEncoder, graph: DegatBranch, fusion: Fusion },
    /// The CNN only.
    CnnPpo { cnn: CnnEncoder },
    /// The DEGAT branch only.
    DegatPpo { graph: DegatBranch },
    /// Two GCN layers, mean pooling and the projection to `d_model`.
    GcnPpo { encoder: GcnEncoder, proj: Linear },
}

/// What a body gives the heads: the fused feature `[B, d_model]`, the per-node embeddings of
/// the last graph layer (none for CNN-PPO), and MM-DEGAT's gate.
struct BodyOutput {
    fused: Var,
    /// The critic's input where it differs from the actor's ([`GateGradient::Actor`]).
    critic_fused: Option<Var>,
    nodes: Option<Var>,
    gate: Option<Var>,
}

/// An actor-critic network of any [`ModelKind`].
#[derive(Debug, Clone)]
pub struct ActorCritic<T: Real> {
    config: ModelConfig,
    params: ParamStore<T>,
    body: Body,
    actor: ActorHead,
    critic: CriticHead,
}

fn missing(what: &str) -> NnError {
    NnError::Batch(format!("the model needs {what}, which the inputs lack"))
}

impl DegatBranch {
    fn new<T: Real>(s: &mut ParamStore<T>, init: &mut Init, c: &ModelConfig) -> Result<Self> {
        let encoder = DegatEncoder::new(s, init, "degat", c.node_dim, c.edge_dim, c.graph_hidden, c.graph_heads)?;
        let pool = AttnPool::new(s, init, "pool", c.graph_hidden)?;
        let proj = Linear::new(s, init, "graph_proj", c.graph_hidden, c.d_model, GAIN_HIDDEN, true)?;
        Ok(DegatBranch { encoder, pool, proj })
    }

    /// The node embeddings `[n, graph_hidden]` and f_graph = ReLU(proj(AttnPool(nodes))).
    fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, obs: &ObsVars<'_, T>) -> Result<(Var, Var)> {
        let g = obs.graphs;
        let edges = Edges { src: &g.src, dst: &g.dst, num_nodes: g.num_nodes() };
        let x = obs.node_features.ok_or_else(|| missing("node features"))?;
        let e = obs.edge_features.ok_or_else(|| missing("edge features"))?;
        let h = self.encoder.forward(tape, p, x, e, edges)?;
        let pooled = self.pool.forward(tape, p, h, &g.node_graph, g.num_graphs)?.pooled;
        let f = self.proj.forward(tape, p, pooled)?;
        Ok((h, tape.relu(f)))
    }
}

impl Body {
    // The layers are created in one fixed order (CNN, DEGAT, pooling, GCN, projection, fusion),
    // the order of the parameter store and of the initialiser's stream.
    fn new<T: Real>(s: &mut ParamStore<T>, init: &mut Init, c: &ModelConfig) -> Result<Self> {
        Ok(match c.kind {
            ModelKind::MmDegat => {
                let cnn = CnnEncoder::new(s, init, "cnn", c.cnn)?;
                let graph = DegatBranch::new(s, init, c)?;
                let tok = c.cnn.channels[2];
                let (d, h, gh) = (c.d_model, c.attn_heads, c.graph_hidden);
                let fusion = Fusion {
                    graph_from_img: CrossAttention::new(s, init, "xattn_g", AttentionConfig::new(d, tok, d, h))?,
                    img_from_graph: CrossAttention::new(s, init, "xattn_i", AttentionConfig::new(d, gh, d, h))?,
                    gate: GatedFusion::new(s, init, "fusion", d, c.gate_init)?,
                };
                Body::MmDegat { cnn, graph, fusion }
            }
            ModelKind::CnnPpo => Body::CnnPpo { cnn: CnnEncoder::new(s, init, "cnn", c.cnn)? },
            ModelKind::DegatPpo => Body::DegatPpo { graph: DegatBranch::new(s, init, c)? },
            ModelKind::GcnPpo => {
                let encoder = GcnEncoder::new(s, init, "gcn", c.node_dim, c.graph_hidden)?;
                let proj = Linear::new(s, init, "graph_proj", c.graph_hidden, c.d_model, GAIN_HIDDEN, true)?;
                Body::GcnPpo { encoder, proj }
            }
        })
    }

    fn forward<T: Real>(
        &self,
        tape: &mut Tape<T>,
        p: &Bound,
        obs: &ObsVars<'_, T>,
        c: &ModelConfig,
    ) -> Result<BodyOutput> {
        let graph_hidden = c.graph_hidden;
        let g = obs.graphs;
        let b = g.num_graphs;
        let images = || obs.images.ok_or_else(|| missing("images"));
        Ok(match self {
            Body::MmDegat { cnn, graph, fusion } => {
                let img = cnn.forward(tape, p, images()?)?;
                let (h, f_graph) = graph.forward(tape, p, obs)?;
                if tape.shape(img.feature)[0] != b {
                    return Err(NnError::Batch(format!("{} images but {b} graphs", tape.shape(img.feature)[0])));
                }
                let node_tokens = tape.reshape(h, &[b, g.nodes_per_graph, graph_hidden])?;
                let enh_g = fusion.graph_from_img.forward(tape, p, f_graph, img.tokens)?.out;
                let enh_i = fusion.img_from_graph.forward(tape, p, img.feature, node_tokens)?.out;
                let out = fusion.gate.forward(tape, p, f_graph, enh_g, img.feature, enh_i)?;
                let (fused, critic_fused) = match c.gate_gradient {
                    GateGradient::All => (out.fused, None),
                    GateGradient::Actor => (out.fused, Some(GatedFusion::fuse_for_critic(tape, &out)?)),
                    GateGradient::Frozen => (GatedFusion::fuse_for_critic(tape, &out)?, None),
                };
                BodyOutput { fused, critic_fused, nodes: Some(h), gate: Some(out.gate) }
            }
            Body::CnnPpo { cnn } => BodyOutput {
                fused: cnn.forward(tape, p, images()?)?.feature,
                critic_fused: None,
                nodes: None,
                gate: None,
            },
            Body::DegatPpo { graph } => {
                let (h, f_graph) = graph.forward(tape, p, obs)?;
                BodyOutput { fused: f_graph, critic_fused: None, nodes: Some(h), gate: None }
            }
            Body::GcnPpo { encoder, proj } => {
                let edges = Edges { src: &g.src, dst: &g.dst, num_nodes: g.num_nodes() };
                let x = obs.node_features.ok_or_else(|| missing("node features"))?;
                let h = encoder.forward(tape, p, x, edges)?;
                let pooled = mean_pool(tape, h, &g.node_graph, b)?;
                let f = proj.forward(tape, p, pooled)?;
                BodyOutput { fused: tape.relu(f), critic_fused: None, nodes: Some(h), gate: None }
            }
        })
    }
}

impl<T: Real> ActorCritic<T> {
    /// A freshly initialised network (orthogonal weights from `seed`), after
    /// [`ModelConfig::validate`].
    pub fn new(config: ModelConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let c = config;
        let mut store = ParamStore::new();
        let init = &mut Init::new(seed);
        let s = &mut store;
        let body = Body::new(s, init, &c)?;
        // A UAV's own embedding: its last graph-layer node embedding, or its raw node features.
        let d_uav = if c.kind.uses_graph() { c.graph_hidden } else { c.node_dim };
        let (d_in, d_hidden, num_uavs, identity) = (c.d_model, c.head_hidden, c.num_uavs, c.uav_identity);
        let kind = c.actor_head;
        let actor_config = ActorHeadConfig { kind, d_in, d_uav, d_hidden, num_uavs, bounded: c.bounded_mean, identity };
        let actor = ActorHead::new(s, init, "actor", actor_config)?;
        let critic_config = CriticHeadConfig { kind: c.critic_head, d_in, d_uav, d_hidden, num_uavs, identity };
        let critic = CriticHead::new(s, init, "critic", critic_config)?;
        Ok(ActorCritic { config, params: store, body, actor, critic })
    }

    /// The kind and sizes.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The parameters.
    pub fn params(&self) -> &ParamStore<T> {
        &self.params
    }

    /// The parameters, mutably (for the optimizer and checkpoint loading).
    pub fn params_mut(&mut self) -> &mut ParamStore<T> {
        &mut self.params
    }

    /// Total number of scalar parameters.
    pub fn num_params(&self) -> usize {
        self.params.num_elements()
    }

    /// Binds the parameters onto `tape` (see [`ParamStore::bind`]).
    pub fn bind(&self, tape: &mut Tape<T>) -> Bound {
        self.params.bind(tape)
    }

    /// Runs the network on a batch of observations.
    pub fn forward(&self, tape: &mut Tape<T>, p: &Bound, obs: &ObsBatch<T>) -> Result<ModelOutput> {
        let vars = ObsVars::constants(tape, obs, &self.config);
        self.forward_vars(tape, p, &vars)
    }

    /// Runs the network on inputs already on the tape.
    pub fn forward_vars(&self, tape: &mut Tape<T>, p: &Bound, obs: &ObsVars<'_, T>) -> Result<ModelOutput> {
        let g = obs.graphs;
        let b = g.num_graphs;
        let BodyOutput { fused, critic_fused, nodes, gate } = self.body.forward(tape, p, obs, &self.config)?;
        // Each UAV's own embedding, for the per-UAV heads.
        let uavs = if self.config.per_uav_input() {
            let k = self.config.num_uavs;
            if g.nodes_per_graph < k {
                return Err(NnError::Batch(format!("{} nodes per graph cannot hold {k} UAVs", g.nodes_per_graph)));
            }
            let rows: Indices = (0..b * k).map(|r| (r / k) * g.nodes_per_graph + r % k).collect::<Vec<_>>().into();
            let source = match nodes {
                Some(h) => h,
                None => obs.node_features.ok_or_else(|| missing("node features"))?,
            };
            Some(tape.index_select(source, &rows)?)
        } else {
            None
        };
        let mean = self.actor.forward(tape, p, fused, uavs)?;
        let value = self.critic.forward(tape, p, critic_fused.unwrap_or(fused), uavs)?;
        Ok(ModelOutput { mean, value, log_std: p.var(self.actor.log_std), gate })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::autodiff::Tensor;
    use crate::nn::batch::ImageBatch;
    use crate::nn::heads::gaussian_log_prob;
    use crate::nn::synthetic::{workload, Scene};
    use crate::nn::testing::{gradcheck, small_graphs};

    fn small(kind: ModelKind) -> ModelConfig {
        ModelConfig {
            kind,
            num_uavs: 2,
            node_dim: 8,
            edge_dim: 3,
            graph_hidden: 4,
            graph_heads: 2,
            d_model: 6,
            attn_heads: 2,
            head_hidden: 5,
            cnn: CnnConfig { in_channels: 2, image_size: 12, channels: [2, 2, 3], out_dim: 6 },
            actor_head: ActorHeadKind::PerUav,
            bounded_mean: true,
            uav_identity: true,
            critic_head: CriticHeadKind::Team,
            gate_init: GateInit::Random,
            gate_gradient: GateGradient::All,
        }
    }

    #[test]
    fn invalid_sizes_name_their_field_before_allocating() {
        for kind in ModelKind::ALL {
            ModelConfig::spec(kind).validate().unwrap();
            small(kind).validate().unwrap();
        }
        type Breaker = fn(&mut ModelConfig);
        let cases: [(ModelKind, &str, Breaker); 11] = [
            (ModelKind::DegatPpo, "model.gate_init", |c| c.gate_init = GateInit::Graph),
            (ModelKind::CnnPpo, "model.gate_gradient", |c| c.gate_gradient = GateGradient::Actor),
            (ModelKind::MmDegat, "model.graph_heads", |c| c.graph_heads = 0),
            (ModelKind::GcnPpo, "model.graph_hidden", |c| c.graph_hidden = 0),
            (ModelKind::MmDegat, "model.d_model", |c| c.d_model = 0),
            (ModelKind::DegatPpo, "model.graph_hidden", |c| c.graph_heads = 3),
            (ModelKind::MmDegat, "model.d_model", |c| c.attn_heads = 4),
            (ModelKind::CnnPpo, "model.node_dim", |c| c.node_dim = 0),
            (ModelKind::CnnPpo, "model.cnn.out_dim", |c| c.cnn.out_dim = 7),
            (ModelKind::MmDegat, "model.cnn.channels[1]", |c| c.cnn.channels[1] = 0),
            (ModelKind::CnnPpo, "model.cnn.image_size", |c| c.cnn = CnnConfig { image_size: 1024, ..CnnConfig::SPEC }),
        ];
        for (kind, field, break_it) in cases {
            let mut c = small(kind);
            break_it(&mut c);
            match ActorCritic::<f32>::new(c, 0) {
                Err(NnError::Config { field: f, .. }) => assert_eq!(f, field, "{c:?}"),
                other => panic!("{kind} {field}: {:?}", other.map(|m| m.num_params())),
            }
        }
    }

    fn small_obs(seed: u64, b: usize) -> ObsBatch<f64> {
        let graphs = small_graphs(seed, b, 6, 8);
        let images = ImageBatch::new(Gen::new(seed).uniform(&[b, 2, 12, 12], 0.0, 1.0)).unwrap();
        ObsBatch::new(images, graphs).unwrap()
    }

    /// mean, values and gate side by side, `[B, 2K + 1 or K (+ 2)]`.
    fn outputs<T: Real>(tape: &mut Tape<T>, out: &ModelOutput) -> Result<Var> {
        let b = tape.shape(out.value)[0];
        // One value per state, or K (the per-UAV critic).
        let streams = tape.value(out.value).len() / b;
        let v = tape.reshape(out.value, &[b, streams])?;
        let mut parts = vec![out.mean, v];
        parts.extend(out.gate);
        Ok(tape.concat(&parts, 1)?)
    }

    #[test]
    fn every_model_passes_the_gradient_check_wrt_inputs_and_parameters() {
        let obs = small_obs(1, 2);
        // Every kind, then MM-DEGAT with the per-UAV critic (K values per state).
        let per_uav_critic = ModelConfig { critic_head: CriticHeadKind::PerUav, ..small(ModelKind::MmDegat) };
        for config in ModelKind::ALL.map(small).into_iter().chain([per_uav_critic]) {
            let kind = config.kind;
            let model = ActorCritic::<f64>::new(config, 3).unwrap();
            let mut g = Gen::new(4);
            // Zero-initialised tensors (biases, LN shift, log-std) get random values, so the
            // check is not at a special point.
            let mut inputs: Vec<Tensor<f64>> = model
                .params()
                .values()
                .iter()
                .map(|v| if v.iter().all(|&x| x == 0.0) { g.uniform(v.shape(), -0.3, 0.3) } else { v.clone() })
                .collect();
            let n = inputs.len();
            let mut slots = [None; 3];
            for (i, (used, t)) in [
                (kind.uses_image(), &obs.images.data),
                (model.config().reads_nodes(), &obs.graphs.node_features),
                (kind.uses_graph(), &obs.graphs.edge_features),
            ]
            .into_iter()
            .enumerate()
            {
                if used {
                    slots[i] = Some(inputs.len());
                    inputs.push(t.clone());
                }
            }
            let total: usize = inputs.iter().map(Tensor::len).sum();
            assert!(total < 2600, "{kind}: {total} elements is too slow to check");
            let report = gradcheck(&inputs, |t, v| {
                let vars = ObsVars {
                    images: slots[0].map(|i| v[i]),
                    node_features: slots[1].map(|i| v[i]),
                    edge_features: slots[2].map(|i| v[i]),
                    graphs: &obs.graphs,
                };
                let out = model.forward_vars(t, &Bound::from_vars(v[..n].to_vec()), &vars)?;
                let o = outputs(t, &out)?;
                // log_std enters through the Gaussian log-prob, as in the PPO loss.
                let act = t.constant(Gen::new(5).uniform(&[2, 4], -1.0, 1.0));
                let lp = gaussian_log_prob(t, out.mean, out.log_std, act)?;
                let lp = t.reshape(lp, &[2, 1])?;
                Ok(t.concat(&[o, lp], 1)?)
            });
            assert!(report.passed(), "{kind}: {report}");
            assert!(report.checked == total);
        }
    }

    fn run<T: Real>(model: &ActorCritic<T>, obs: &ObsBatch<T>) -> Tensor<T> {
        let mut tape = Tape::inference();
        let p = model.bind(&mut tape);
        let out = model.forward(&mut tape, &p, obs).unwrap();
        let o = outputs(&mut tape, &out).unwrap();
        tape.value(o).clone()
    }

    #[test]
    fn a_batch_gives_the_same_outputs_as_its_states_one_by_one() {
        let obs = small_obs(2, 3);
        for kind in ModelKind::ALL {
            let model = ActorCritic::<f64>::new(small(kind), 1).unwrap();
            let all = run(&model, &obs);
            for b in 0..3 {
                let one = run(&model, &obs.single(b).unwrap());
                let diff = (&all.index_axis(ndarray::Axis(0), b) - &one.index_axis(ndarray::Axis(0), 0)).mapv(f64::abs);
                assert!(diff.iter().all(|&d| d < 1e-12), "{kind} state {b}: {diff}");
            }
        }
        // f32 at the spec's sizes.
        let w = workload::<f32>(&Scene::SPEC, 64, 3, 5).unwrap();
        let model = ActorCritic::<f32>::new(ModelConfig::spec(ModelKind::MmDegat), 1).unwrap();
        let all = run(&model, &w.obs);
        for b in 0..3 {
            let one = run(&model, &w.obs.single(b).unwrap());
            let diff = (&all.index_axis(ndarray::Axis(0), b) - &one.index_axis(ndarray::Axis(0), 0)).mapv(f32::abs);
            assert!(diff.iter().all(|&d| d < 1e-5), "state {b}: {diff}");
        }
    }

    #[test]
    fn spec_models_have_the_reference_shapes_and_parameter_counts() {
        let w = workload::<f32>(&Scene::SPEC, 64, 2, 1).unwrap();
        // Parameter counts of the PyTorch reference, layer by layer.
        let cnn = (2 * 16 * 25 + 16) + (16 * 32 * 9 + 32) + (32 * 32 * 9 + 32) + (2048 * 256 + 256);
        let degat = (19 * 64 + 64 + 64) + (131 * 64 + 64 + 64) + (64 * 64 + 64 + 64) + (64 * 256 + 256);
        let gcn = (8 * 64 + 64) + (64 * 64 + 64) + (64 * 256 + 256);
        let mha = |kdim: usize| 256 * 256 + 2 * kdim * 256 + 3 * 256 + 256 * 256 + 256;
        let fusion = mha(32) + mha(64) + 4 * 256 + (512 * 2 + 2);
        let heads = (256 * 256 + 256 + 256 * 8 + 8 + 8) + (256 * 256 + 256 + 256 + 1);
        let want = [cnn + degat + fusion + heads, cnn + heads, degat + heads, gcn + heads];
        // The per-UAV actor replaces the joint one: (d_uav + 256 + K) -> 256 -> 2 instead of
        // 256 -> 256 -> 8, with the K = 4 wide one-hot UAV index.
        let joint_actor = 256 * 256 + 256 + 256 * 8 + 8;
        let per_uav = |d_uav: usize| (d_uav + 256 + 4) * 256 + 256 + 256 * 2 + 2;
        let d_uav = [64, 8, 64, 64];
        for ((kind, want), d_uav) in ModelKind::ALL.into_iter().zip(want).zip(d_uav) {
            let joint = ModelConfig { actor_head: ActorHeadKind::Joint, ..ModelConfig::spec(kind) };
            assert_eq!(ActorCritic::<f32>::new(joint, 0).unwrap().num_params(), want, "{kind} joint");
            let model = ActorCritic::<f32>::new(ModelConfig::spec(kind), 0).unwrap();
            assert_eq!(model.num_params(), want - joint_actor + per_uav(d_uav), "{kind}");
            let mut tape = Tape::inference();
            let p = model.bind(&mut tape);
            let out = model.forward(&mut tape, &p, &w.obs).unwrap();
            assert_eq!(
                (tape.shape(out.mean), tape.shape(out.value), tape.shape(out.log_std)),
                (&[2, 8][..], &[2][..], &[8][..])
            );
            assert_eq!(out.gate.is_some(), kind == ModelKind::MmDegat);
            if let Some(g) = out.gate {
                assert!(tape.value(g).rows().into_iter().all(|r| (r.sum() - 1.0).abs() < 1e-6));
            }
        }
    }

    #[test]
    fn kinds_parse_and_print_and_seeds_are_reproducible() {
        for kind in ModelKind::ALL {
            assert_eq!(kind.to_string().parse::<ModelKind>(), Ok(kind));
        }
        assert!("mm_degat".parse::<ModelKind>().unwrap_err().to_string().contains("mm-degat"));
        let a = ActorCritic::<f32>::new(ModelConfig::spec(ModelKind::GcnPpo), 4).unwrap();
        let b = ActorCritic::<f32>::new(ModelConfig::spec(ModelKind::GcnPpo), 4).unwrap();
        let c = ActorCritic::<f32>::new(ModelConfig::spec(ModelKind::GcnPpo), 5).unwrap();
        assert_eq!(a.params(), b.params());
        assert_ne!(a.params(), c.params());
    }

    #[test]
    fn the_actor_only_gate_keeps_the_outputs_and_cuts_the_value_loss_from_the_gate() {
        let all = ActorCritic::<f64>::new(small(ModelKind::MmDegat), 4).unwrap();
        let actor_only =
            ActorCritic::<f64>::new(ModelConfig { gate_gradient: GateGradient::Actor, ..small(ModelKind::MmDegat) }, 4)
                .unwrap();
        assert_eq!(all.params(), actor_only.params(), "the same weights");
        // The default is left out of the JSON, so older configs keep their bytes.
        let json = serde_json::to_string(all.config()).unwrap();
        assert!(!json.contains("gate_gradient"), "{json}");
        let back: ModelConfig = serde_json::from_str(&serde_json::to_string(actor_only.config()).unwrap()).unwrap();
        assert_eq!(back.gate_gradient, GateGradient::Actor);
        // The value is the same; a loss on it no longer reaches the gate. (It still trains the
        // branches, though no longer through the gate's logits, which read them.)
        let obs = small_obs(2, 3);
        let grads = |m: &ActorCritic<f64>, of_value: bool| {
            let mut tape = Tape::new();
            let p = m.bind(&mut tape);
            let out = m.forward(&mut tape, &p, &obs).unwrap();
            let y = if of_value { out.value } else { out.mean };
            let v = tape.value(y).clone();
            let loss = tape.square(y);
            let loss = tape.sum_all(loss);
            tape.backward(loss).unwrap();
            (v, p.grads(&tape))
        };
        let gate_of = |g: &[Tensor<f64>]| -> Vec<f64> {
            all.params()
                .iter()
                .zip(g)
                .filter(|((n, _), _)| n.starts_with("fusion.gate"))
                .flat_map(|(_, t)| t.iter().copied())
                .collect()
        };
        let ((va, ga), (vb, gb)) = (grads(&all, true), grads(&actor_only, true));
        assert_eq!(va, vb);
        assert!(gate_of(&ga).iter().any(|x| x.abs() > 1e-9));
        assert!(gate_of(&gb).iter().all(|&x| x == 0.0));
        assert!(ga.iter().zip(&gb).any(|(a, b)| a.iter().zip(b).any(|(x, y)| x != y)));
        // The actor's path is untouched: a loss on the mean gets the same gradient everywhere.
        let ((ma, ga), (mb, gb)) = (grads(&all, false), grads(&actor_only, false));
        assert_eq!((ma, ga), (mb, gb));
        // Frozen: the same outputs, and neither head's loss reaches the gate.
        let frozen = ActorCritic::<f64>::new(
            ModelConfig { gate_gradient: GateGradient::Frozen, ..small(ModelKind::MmDegat) },
            4,
        )
        .unwrap();
        for of_value in [true, false] {
            let ((a, _), (b, g)) = (grads(&all, of_value), grads(&frozen, of_value));
            assert_eq!(a, b);
            assert!(gate_of(&g).iter().all(|&x| x == 0.0), "value {of_value}");
        }
    }

    #[test]
    fn the_graph_gate_init_changes_the_gate_and_nothing_else() {
        let random = ActorCritic::<f64>::new(small(ModelKind::MmDegat), 3).unwrap();
        let graph = ActorCritic::<f64>::new(ModelConfig { gate_init: GateInit::Graph, ..small(ModelKind::MmDegat) }, 3)
            .unwrap();
        let mut changed = Vec::new();
        for ((name, a), (_, b)) in random.params().iter().zip(graph.params().iter()) {
            if a != b {
                changed.push(name.to_string());
            }
        }
        assert_eq!(changed, ["fusion.gate.w", "fusion.gate.b"]);
        let obs = small_obs(2, 3);
        let mut tape = Tape::inference();
        let p = graph.bind(&mut tape);
        let out = graph.forward(&mut tape, &p, &obs).unwrap();
        let gate = tape.value(out.gate.unwrap());
        assert!(gate.rows().into_iter().all(|r| (r[0] - 0.9525741268224334).abs() < 1e-12), "{gate}");
    }

    /// `steps` Adam steps of a regression loss on a fixed batch (parameters bound once, reloaded
    /// after each step); returns the losses and the final parameters.
    fn train(kind: ModelKind, obs: &ObsBatch<f32>, steps: usize) -> (Vec<f32>, crate::nn::ParamStore<f32>) {
        use crate::nn::{clip_grad_norm, Adam};
        let mut model = ActorCritic::<f32>::new(small(kind), 7).unwrap();
        let mut adam = Adam::new(model.params(), 3e-3);
        let b = obs.len();
        let target_mean = Tensor::from_shape_fn(vec![b, 4], |d| ((d[0] + d[1]) % 3) as f32 * 0.3 - 0.3);
        let target_value = Tensor::from_shape_fn(vec![b], |d| d[0] as f32 * 0.25 - 0.5);
        let mut tape = Tape::new();
        let p = model.bind(&mut tape);
        let mut losses = Vec::new();
        for _ in 0..steps {
            tape.truncate(p.len());
            let out = model.forward(&mut tape, &p, obs).unwrap();
            let (tm, tv) = (tape.constant(target_mean.clone()), tape.constant(target_value.clone()));
            let dm = tape.sub(out.mean, tm).unwrap();
            let dm = tape.square(dm);
            let dv = tape.sub(out.value, tv).unwrap();
            let dv = tape.square(dv);
            let (lm, lv) = (tape.mean_all(dm), tape.mean_all(dv));
            let loss = tape.add(lm, lv).unwrap();
            losses.push(tape.value(loss)[[]]);
            tape.backward(loss).unwrap();
            let mut grads = p.grads(&tape);
            clip_grad_norm(&mut grads, 1.0);
            adam.step(model.params_mut(), &grads).unwrap();
            p.load(&mut tape, model.params()).unwrap();
        }
        (losses, model.params().clone())
    }

    fn small_obs_f32(seed: u64, b: usize) -> ObsBatch<f32> {
        let o = small_obs(seed, b);
        let g = &o.graphs;
        let f = |t: &Tensor<f64>| t.mapv(|x| x as f32);
        let graphs = GraphBatch::new(
            f(&g.node_features),
            g.src.clone(),
            g.dst.clone(),
            f(&g.edge_features),
            g.num_graphs,
            g.nodes_per_graph,
        )
        .unwrap();
        ObsBatch::new(ImageBatch::new(f(&o.images.data)).unwrap(), graphs).unwrap()
    }

    #[test]
    fn every_model_fits_a_fixed_batch() {
        let obs = small_obs_f32(4, 4);
        for kind in ModelKind::ALL {
            let (losses, _) = train(kind, &obs, 150);
            let (first, last) = (losses[0], losses[losses.len() - 1]);
            assert!(last < 0.2 * first, "{kind}: loss {first} -> {last}");
        }
    }

    #[test]
    fn training_is_bit_identical_for_any_thread_count() {
        // 16 states: the conv weight gradient is summed over two groups of images.
        let obs = small_obs_f32(5, 16);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| train(ModelKind::MmDegat, &obs, 3))
        };
        let (l1, p1) = run(1);
        let (l2, p2) = run(2);
        let bits = |s: &crate::nn::ParamStore<f32>| -> Vec<u32> {
            s.values().iter().flat_map(|v| v.iter().map(|x| x.to_bits())).collect()
        };
        assert_eq!(
            l1.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            l2.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(bits(&p1), bits(&p2));
        assert_ne!(l1[0], l1[2], "the steps changed something");
    }

    /// `obs` with UAV nodes `i` and `j` of graph `g` swapped (features and edge endpoints).
    fn swap_uavs(obs: &ObsBatch<f64>, g: usize, i: usize, j: usize) -> ObsBatch<f64> {
        let gb = &obs.graphs;
        let (a, b) = (g * gb.nodes_per_graph + i, g * gb.nodes_per_graph + j);
        let relabel = |v: usize| {
            if v == a {
                b
            } else if v == b {
                a
            } else {
                v
            }
        };
        let mut nodes = gb.node_features.clone();
        for c in 0..nodes.shape()[1] {
            nodes.swap([a, c], [b, c]);
        }
        let src: Vec<usize> = gb.src.iter().map(|&v| relabel(v)).collect();
        let dst: Vec<usize> = gb.dst.iter().map(|&v| relabel(v)).collect();
        let graphs =
            GraphBatch::new(nodes, src.into(), dst.into(), gb.edge_features.clone(), gb.num_graphs, gb.nodes_per_graph)
                .unwrap();
        ObsBatch::new(obs.images.clone(), graphs).unwrap()
    }

    #[test]
    fn without_the_index_permuting_the_uavs_permutes_the_per_uav_actions_and_not_the_joint_ones() {
        let obs = small_obs(6, 2);
        let swapped = swap_uavs(&obs, 1, 0, 1);
        for kind in ModelKind::ALL {
            // The UAV index would tie each action to a slot, not to a UAV's state.
            let model = ActorCritic::<f64>::new(ModelConfig { uav_identity: false, ..small(kind) }, 2).unwrap();
            let (base, m) = (run(&model, &obs), run(&model, &swapped));
            // State 0 is untouched; state 1's two UAVs trade their (x, y) means. Sums over
            // edges run in another order, so the agreement is to rounding, not to the bit.
            for (b, k, from) in [(0, 0, 0), (0, 1, 1), (1, 0, 1), (1, 1, 0)] {
                for axis in 0..2 {
                    let (got, want) = (m[[b, 2 * k + axis]], base[[b, 2 * from + axis]]);
                    assert!((got - want).abs() < 1e-12, "{kind} state {b} UAV {k}: {got} vs {want}");
                }
            }
            assert!((m[[1, 0]] - base[[1, 0]]).abs() > 1e-6, "{kind}: the two UAVs act alike");
            // The joint head reads only the pooled feature: it cannot tell the two apart.
            let joint =
                ActorCritic::<f64>::new(ModelConfig { actor_head: ActorHeadKind::Joint, ..small(kind) }, 2).unwrap();
            let (jb, jm) = (run(&joint, &obs), run(&joint, &swapped));
            assert!((jm[[1, 0]] - jb[[1, 2]]).abs() > 1e-6, "{kind}: the joint head followed the swap");
        }
    }

    #[test]
    fn missing_inputs_are_errors() {
        let obs = small_obs(3, 2);
        let model = ActorCritic::<f64>::new(small(ModelKind::MmDegat), 1).unwrap();
        let mut tape = Tape::inference();
        let p = model.bind(&mut tape);
        let vars = ObsVars::constants(&mut tape, &obs, &small(ModelKind::GcnPpo));
        assert!(matches!(model.forward_vars(&mut tape, &p, &vars), Err(NnError::Batch(_))));
    }
}
