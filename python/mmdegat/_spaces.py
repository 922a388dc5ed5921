"""The observation and action spaces, from a scenario config.

Bounds are the observation's real ones (see the Rust crate's `env/observation.rs` for the layout):

- image channel 0 (user map): a sum of N Gaussians of weight at most 1, so in [0, N];
- image channel 1 (entity map): -1 on no-fly-zone cells plus masses 0.5 per station and 1 per
  UAV, so in [-1, K + M/2] (0 is the lower bound when the scenario has no zones);
- node features: flags in {0, 1}, positions over L in [0, 1], UAV height / 100 m, battery
  fraction, charging flag, user throughput over the reference (at most N), velocity fractions in
  [-1, 1], zone sizes over L; so every feature lies in [-1, max(N, h / 100 m)];
- edge features: offsets over L in [-1, 1] and the distance over L in [0, sqrt 2].
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

EDGE_FEATURES = 3


def node_dim(config: dict) -> int:
    """Features per graph node: 8, plus 2 with `uav_velocity_features`."""
    return 8 + (2 if config.get("uav_velocity_features") else 0)


def image_space(config: dict) -> spaces.Box:
    """The (2, S, S) float32 image."""
    s = config["image_cells"]
    n, k, m = config["num_users"], config["num_uavs"], len(config["stations"])
    low = np.zeros((2, s, s), np.float32)
    low[1] = -1.0 if config.get("no_fly_zones") else 0.0
    high = np.empty((2, s, s), np.float32)
    high[0] = n
    high[1] = k + 0.5 * m
    return spaces.Box(low, high, dtype=np.float32)


def node_space(config: dict) -> spaces.Box:
    """One node's features."""
    top = max(float(config["num_users"]), config["uav_altitude_m"] / 100.0, 1.0)
    return spaces.Box(-1.0, top, (node_dim(config),), np.float32)


def edge_space() -> spaces.Box:
    """One edge's features `[dx / L, dy / L, d / L]`."""
    high = np.array([1.0, 1.0, math.sqrt(2.0)], np.float32)
    low = np.array([-1.0, -1.0, 0.0], np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def observation_space(config: dict) -> spaces.Dict:
    """`Dict(image=Box(2, S, S), graph=Graph(node_space, edge_space))`."""
    return spaces.Dict(
        {"image": image_space(config), "graph": spaces.Graph(node_space(config), edge_space())}
    )


def action_space(config: dict) -> spaces.Box:
    """`Box(-1, 1, (K, 2), float32)`: UAV k's x and y velocity as fractions of V_max."""
    return spaces.Box(-1.0, 1.0, (config["num_uavs"], 2), np.float32)


def num_nodes(config: dict) -> int:
    """Nodes of the graph: K UAVs, N users, M stations and, with `zone_graph`, one per zone."""
    zones = len(config.get("no_fly_zones", [])) if config.get("zone_graph") else 0
    return config["num_uavs"] + config["num_users"] + len(config["stations"]) + zones


class GraphBatch(spaces.Space):
    """N graphs joined as PyTorch Geometric joins a batch: `x` (N * nodes, F) float32,
    `edge_index` (2, E) int64 with node ids offset by `i * nodes` for graph i, `edge_attr` (E, 3)
    float32 and `batch` (N * nodes,) int64 holding each node's graph. Every graph of a scenario
    has the same nodes; only the edge count E varies."""

    def __init__(self, config: dict, num_envs: int, seed=None):
        self.num_envs = num_envs
        self.nodes = num_nodes(config)
        self.node_space = node_space(config)
        self.edge_space = edge_space()
        super().__init__(None, None, seed)

    def sample(self, mask=None, probability=None):
        """A batch of random graphs with the right shapes (each node gets a self-loop, as the
        observation has)."""
        total = self.num_envs * self.nodes
        x = np.stack([self.node_space.sample() for _ in range(total)])
        loops = np.arange(total, dtype=np.int64)
        edge_index = np.stack([loops, loops])
        edge_attr = np.zeros((total, EDGE_FEATURES), np.float32)
        batch = np.repeat(np.arange(self.num_envs, dtype=np.int64), self.nodes)
        return {"x": x, "edge_index": edge_index, "edge_attr": edge_attr, "batch": batch}

    def contains(self, x) -> bool:
        """Whether `x` is such a batch with features inside their bounds."""
        if not isinstance(x, dict) or set(x) != {"x", "edge_index", "edge_attr", "batch"}:
            return False
        total = self.num_envs * self.nodes
        feats, index, attr, batch = x["x"], x["edge_index"], x["edge_attr"], x["batch"]
        if feats.shape != (total,) + self.node_space.shape or feats.dtype != np.float32:
            return False
        if index.ndim != 2 or index.shape[0] != 2 or not np.issubdtype(index.dtype, np.integer):
            return False
        if attr.shape != (index.shape[1], EDGE_FEATURES) or attr.dtype != np.float32:
            return False
        inside = (
            np.all(feats >= self.node_space.low)
            and np.all(feats <= self.node_space.high)
            and np.all(attr >= self.edge_space.low)
            and np.all(attr <= self.edge_space.high)
        )
        same_graph = np.all(index // self.nodes == batch[index[0]]) if index.size else True
        return bool(
            inside
            and batch.shape == (total,)
            and np.all((index >= 0) & (index < total))
            and same_graph
        )

    @property
    def is_np_flattenable(self) -> bool:
        return False

    def __repr__(self) -> str:
        return f"GraphBatch({self.num_envs} graphs of {self.nodes} nodes, {self.node_space.shape[0]} features)"

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, GraphBatch)
            and (self.num_envs, self.nodes) == (other.num_envs, other.nodes)
            and self.node_space == other.node_space
        )
