"""`VectorEnv`: N environments of one scenario stepped together inside Rust.

One `step` hands all N actions to the core, which steps the environments on its own thread pool
with the GIL released and returns the batch in a handful of arrays:

    actions (N, K, 2) --> _core.CoreVec.step (rayon, GIL released) --> images (N, 2, S, S)
        + the N graphs joined PyTorch Geometric style (x, edge_index, edge_attr, batch)

Autoreset is Gymnasium 1.x's default, *next-step* (`metadata["autoreset_mode"]`): the step after
an environment's episode is truncated resets it instead of stepping it (its action is ignored, its
reward is 0 and its flags are False). Environment i is seeded with `seed + i`, and each
environment's later episodes draw their seeds as `UavCoverageEnv` does, so the vector env of N
is exactly N single environments (tested), whatever the thread count.
"""

from __future__ import annotations

import json
import os
from typing import Any, Mapping, Optional, Sequence, Union

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from . import _core
from ._config import Scenario, load_config
from ._spaces import GraphBatch, action_space, image_space, observation_space
from .env import SEED_RANGE

#: What `info` holds per environment: the running KPIs, the slot's violation counts and each
#: UAV's difference reward.
INFO_NAMES = (
    "fairness",
    "efficiency",
    "efficiency_bit_per_j",
    "composite",
    "below_min_energy",
    "boundary",
    "grounded",
    "zone",
    "uav_rewards",
)


class VectorEnv(gymnasium.vector.VectorEnv):
    """N copies of `UavCoverageEnv(scenario, overrides=...)` stepped in Rust.

    Args:
        num_envs: N.
        scenario, overrides: as for `UavCoverageEnv`.
        num_threads: threads of the core's pool (default: as many as cores, at most N).

    Observation: `{"image": (N, 2, S, S) float32, "graph": {"x", "edge_index", "edge_attr",
    "batch"}}` (`torch_geometric.data.Batch(**obs["graph"])` after `torch.from_numpy`). Actions
    `(N, K, 2)`. Rewards: the team rewards `(N,)`; `info["uav_rewards"]` is `(N, K)`.
    `info` also holds the running KPIs and the violation counts, each `(N,)` with Gymnasium's
    `_name` mask (False for an environment reset in that call).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        scenario: Scenario = "k4n100",
        *,
        overrides: Optional[Mapping[str, Any]] = None,
        num_threads: Optional[int] = None,
    ):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, not {num_envs!r}")
        self.config = load_config(scenario, overrides)
        self.num_envs = int(num_envs)
        threads = num_threads if num_threads is not None else min(self.num_envs, os.cpu_count() or 1)
        self.num_threads = int(threads)
        self._core = _core.CoreVec(json.dumps(self.config), self.num_envs, self.num_threads)
        self.num_uavs = self.config["num_uavs"]
        self.single_observation_space = observation_space(self.config)
        self.single_action_space = action_space(self.config)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = spaces.Dict(
            {
                "image": batch_space(image_space(self.config), self.num_envs),
                "graph": GraphBatch(self.config, self.num_envs),
            }
        )
        self._rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._reset_once = False

    def reset(
        self,
        *,
        seed: Union[int, Sequence[Optional[int]], None] = None,
        options: Optional[dict] = None,
    ):
        """Resets every environment: with an int seed, environment i plays the episode of
        `seed + i`; with a list, of `seed[i]` (None draws from that environment's generator)."""
        if seed is None:
            seeds: list[Optional[int]] = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} environments")
        episode_seeds = []
        for i, s in enumerate(seeds):
            if s is not None:
                self._rngs[i], _ = seeding.np_random(int(s))
                episode_seeds.append(int(s))
            else:
                episode_seeds.append(self._draw_seed(i))
        batch = self._core.reset(episode_seeds)
        self._needs_reset[:] = False
        self._reset_once = True
        obs = _observation(batch)
        return obs, {"episode_seed": np.array(episode_seeds, dtype=np.uint64)}

    def _draw_seed(self, i: int) -> int:
        return int(self._rngs[i].integers(0, SEED_RANGE))

    def step(self, actions):
        """One slot in every environment (or, for those truncated last step, a reset)."""
        if not self._reset_once:
            raise gymnasium.error.ResetNeeded("call reset before step")
        array = np.asarray(actions)
        if array.dtype.kind != "f":
            raise ValueError(f"actions have dtype {array.dtype}; expected a floating-point array")
        if array.shape != self.action_space.shape:
            raise ValueError(f"actions have shape {array.shape}; expected {self.action_space.shape}")
        if self._needs_reset.any():
            reset_seeds = [self._draw_seed(i) if self._needs_reset[i] else None for i in range(self.num_envs)]
        else:
            reset_seeds = [None] * self.num_envs
        batch = self._core.step(np.ascontiguousarray(array, dtype=np.float64).reshape(-1), reset_seeds)
        stepped = ~self._needs_reset
        truncated = batch["done"] & stepped
        self._needs_reset = truncated.copy()
        info: dict[str, Any] = {}
        for name in INFO_NAMES:
            info[name] = batch[name]
            info["_" + name] = stepped.copy()
        terminated = np.zeros(self.num_envs, dtype=bool)
        return _observation(batch), batch["reward"], terminated, truncated, info

    def env_state(self, i: int) -> dict:
        """The simulator state of environment i (see `UavCoverageEnv.state`)."""
        return self._core.env_state(i)

    def close_extras(self, **kwargs):
        """Nothing to release: the environments live in the core."""


def _observation(batch: dict) -> dict:
    graph = {key: batch[key] for key in ("x", "edge_index", "edge_attr", "batch")}
    return {"image": batch["image"], "graph": graph}
