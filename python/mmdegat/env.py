"""`UavCoverageEnv`: the simulator as a `gymnasium.Env`, stepped by the Rust core.

One call of `step` is one slot of the paper's Section III: the UAVs move, users are associated
and served, batteries are updated, and the KPIs and the reward follow. Data flow:

    action (K, 2) float32 --checked--> _core.CoreEnv.step (Rust, f64) --> obs, reward, info

Episodes are never *terminated* (the paper has no terminal state); they are *truncated* after
T_max = `episode_slots` slots. Seeding: `reset(seed=s)` plays the episode of seed `s`, the same
episode `mmdegat trace --seed s` plays; a `reset()` without a seed plays the episode of a seed
drawn from the generator that the last seed started (Gymnasium's `np_random`), so a seeded
sequence of episodes repeats exactly.
"""

from __future__ import annotations

import json
from typing import Any, Mapping, Optional

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _core
from ._config import Scenario, load_config
from ._spaces import action_space, observation_space

#: The largest episode seed `reset` draws (seeds are unsigned 64-bit in the core).
SEED_RANGE = 2**63


def check_action(action: Any, num_uavs: int) -> np.ndarray:
    """The action as the 2 K float64 numbers the core takes, or a `ValueError` saying what is
    wrong: it must be a floating-point array of shape (K, 2) (or 2 K numbers flat). Values outside
    [-1, 1] are clipped by the simulator, as in the paper; NaN and infinity are refused there."""
    array = np.asarray(action)
    if array.dtype.kind != "f":
        raise ValueError(
            f"action has dtype {array.dtype}; expected a floating-point array such as the "
            f"action space's float32"
        )
    if array.shape != (num_uavs, 2) and array.shape != (2 * num_uavs,):
        raise ValueError(f"action has shape {array.shape}; expected ({num_uavs}, 2), one (vx, vy) per UAV")
    return np.ascontiguousarray(array, dtype=np.float64).reshape(-1)


def graph_instance(nodes: np.ndarray, edges: np.ndarray, edge_links: np.ndarray) -> spaces.GraphInstance:
    """Gymnasium's graph value: node features (n, F), edge features (E, 3), links (E, 2) as
    (source, destination)."""
    return spaces.GraphInstance(nodes=nodes, edges=edges, edge_links=edge_links)


def as_observation(raw) -> dict:
    """The core's `(image, nodes, edges, edge_links)` as the observation dict."""
    image, nodes, edges, links = raw
    return {"image": image, "graph": graph_instance(nodes, edges, links)}


class UavCoverageEnv(gymnasium.Env):
    """The multi-UAV coverage environment of MM-DEGAT (Section III of the paper).

    Args:
        scenario: a built-in name (`"k4n100"`, see `mmdegat.scenario_names()`), a dict of config
            fields or a path to a JSON config; missing fields take the defaults, and every field is
            checked as the command-line program checks it (`ValueError` otherwise).
        overrides: fields replaced after that, e.g. `{"image_cells": 16}`.
        render_mode: `None` or `"rgb_array"` (a picture of the map, for `RecordVideo`).
        render_size: side of the rendered picture in pixels.

    Observation: `{"image": (2, S, S) float32, "graph": GraphInstance}` (the node features,
    edge features and links exactly as the Rust crate builds them). Action: `Box(-1, 1, (K, 2))`.
    Reward: the team reward r(t) = w_E r_E + w_F r_F + w_p r_p. `info` holds the running KPIs
    (`fairness`, `efficiency`, `efficiency_bit_per_j`, `composite`), the slot's `violations`,
    the reward's parts (`reward_parts`), each UAV's difference reward (`uav_rewards`) and its
    parts (`uav_reward_parts`), the UAVs' speeds and the slot's bits and energy; `state()` gives
    the positions, batteries and the slot's links.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: Scenario = "k4n100",
        *,
        overrides: Optional[Mapping[str, Any]] = None,
        render_mode: Optional[str] = None,
        render_size: int = 512,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r} is not supported; use None or 'rgb_array'")
        self.config = load_config(scenario, overrides)
        self._core = _core.CoreEnv(json.dumps(self.config))
        self.num_uavs = self.config["num_uavs"]
        self.episode_slots = self.config["episode_slots"]
        self.observation_space = observation_space(self.config)
        self.action_space = action_space(self.config)
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self.episode_seed: Optional[int] = None

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts an episode: that of `seed`, or of a seed drawn from `np_random`."""
        super().reset(seed=seed)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(0, SEED_RANGE))
        self.episode_seed = episode_seed
        obs = as_observation(self._core.reset(episode_seed))
        return obs, {"episode_seed": episode_seed}

    def step(self, action):
        """One slot; returns `(obs, reward, terminated=False, truncated, info)`."""
        if self.episode_seed is None:
            raise gymnasium.error.ResetNeeded("call reset before step")
        raw, reward, done, info = self._core.step(check_action(action, self.num_uavs))
        return as_observation(raw), float(reward), False, bool(done), info

    def render(self):
        """The map as an `(H, W, 3)` uint8 picture when `render_mode="rgb_array"`, else None."""
        if self.render_mode != "rgb_array":
            return None
        return self._core.render(self.render_size)

    def state(self) -> dict:
        """The simulator's state: UAV positions, energies, charging and grounded flags, each
        user's throughput, the last slot's links (`uav`, `subchannel`, `user`, `snr`,
        `rate_bps` arrays), the layout (users, stations, UAV starts) and eps_max."""
        return self._core.state()
