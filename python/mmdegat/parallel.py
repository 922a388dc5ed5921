"""`parallel_env`: the simulator as a PettingZoo `ParallelEnv`, one agent per UAV.

Agents `uav_0 .. uav_{K-1}` act together each slot. Each sees the shared image and graph and its
own index (`{"image", "graph", "index"}`), acts with its own `(vx, vy)` in [-1, 1]^2, and earns
either its difference reward (the default: the team reward's parts credited to this UAV, as the
Rust crate's per-UAV critic learns from) or the team reward. `state()` gives a centralised critic
the image and every node's features, flattened. Episodes end for all agents at once, truncated
after T_max slots, never terminated. Seeding follows `UavCoverageEnv`.
"""

from __future__ import annotations

import functools
from typing import Any, Mapping, Optional

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ._config import Scenario
from ._spaces import image_space, node_dim, num_nodes
from .env import UavCoverageEnv

REWARDS = ("difference", "team")


def parallel_env(
    scenario: Scenario = "k4n100",
    *,
    overrides: Optional[Mapping[str, Any]] = None,
    reward: str = "difference",
    render_mode: Optional[str] = None,
) -> "ParallelUavCoverageEnv":
    """The PettingZoo parallel environment of `scenario` (as for `UavCoverageEnv`);
    `reward` is `"difference"` (per UAV) or `"team"` (every agent gets the team reward)."""
    return ParallelUavCoverageEnv(scenario, overrides=overrides, reward=reward, render_mode=render_mode)


class ParallelUavCoverageEnv(ParallelEnv):
    """See `parallel_env`."""

    metadata = {"name": "mmdegat_uav_coverage_v0", "render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: Scenario = "k4n100",
        *,
        overrides: Optional[Mapping[str, Any]] = None,
        reward: str = "difference",
        render_mode: Optional[str] = None,
    ):
        if reward not in REWARDS:
            raise ValueError(f"reward {reward!r} is not one of {REWARDS}")
        self._env = UavCoverageEnv(scenario, overrides=overrides, render_mode=render_mode)
        self.reward = reward
        self.render_mode = render_mode
        config = self._env.config
        k = config["num_uavs"]
        self.possible_agents = [f"uav_{i}" for i in range(k)]
        self.agents: list[str] = []
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        inner = self._env.observation_space
        self._observation_space = spaces.Dict(
            {"image": inner["image"], "graph": inner["graph"], "index": spaces.Discrete(k)}
        )
        self._action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        image = image_space(config)
        nodes = num_nodes(config) * node_dim(config)
        node_top = inner["graph"].node_space.high[0]
        self.state_space = spaces.Box(
            np.concatenate([image.low.ravel(), np.full(nodes, -1.0, np.float32)]),
            np.concatenate([image.high.ravel(), np.full(nodes, node_top, np.float32)]),
            dtype=np.float32,
        )
        self._obs: Optional[dict] = None

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Dict:
        """`Dict(image, graph, index=Discrete(K))`, the same for every agent."""
        return self._observation_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Box:
        """`Box(-1, 1, (2,))`: this UAV's (vx, vy) as fractions of V_max."""
        return self._action_space

    def _per_agent(self, obs: dict) -> dict:
        return {
            agent: {"image": obs["image"], "graph": obs["graph"], "index": self._index[agent]}
            for agent in self.agents
        }

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts an episode (see `UavCoverageEnv.reset`); returns `(observations, infos)`."""
        obs, info = self._env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        self._obs = obs
        return self._per_agent(obs), {agent: dict(info) for agent in self.agents}

    def step(self, actions: dict):
        """One slot with every live agent's action; returns observations, rewards,
        terminations, truncations and infos, each keyed by agent."""
        if not self.agents:
            raise ValueError("the episode is over (T_max slots reached); call reset")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self._index]
        if missing or unknown:
            raise ValueError(f"actions must name every live agent once: missing {missing}, unknown {unknown}")
        joint = np.stack([_check_agent_action(a, actions[a]) for a in self.possible_agents])
        obs, team, _, truncated, info = self._env.step(joint)
        self._obs = obs
        if self.reward == "difference":
            rewards = {a: float(info["uav_rewards"][self._index[a]]) for a in self.agents}
        else:
            rewards = {a: team for a in self.agents}
        observations = self._per_agent(obs)
        terminations = {a: False for a in self.agents}
        truncations = {a: truncated for a in self.agents}
        infos = {a: dict(info) for a in self.agents}
        if truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The image and every node's features, flattened and joined: what a centralised critic
        sees (every node is always present, so the length is fixed)."""
        if self._obs is None:
            raise ValueError("call reset before state")
        return np.concatenate([self._obs["image"].ravel(), self._obs["graph"].nodes.ravel()])

    def render(self):
        """The map as an RGB picture (see `UavCoverageEnv.render`)."""
        return self._env.render()

    def close(self):
        """Nothing to release."""


def _check_agent_action(agent: str, action: Any) -> np.ndarray:
    array = np.asarray(action)
    if not np.issubdtype(array.dtype, np.floating) or array.shape != (2,):
        raise ValueError(
            f"{agent}'s action has dtype {array.dtype} and shape {array.shape}; expected 2 floats (vx, vy)"
        )
    return array.astype(np.float64)
