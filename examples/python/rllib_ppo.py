"""Ray RLlib PPO on `mmdegat.parallel_env`, through RLlib's `ParallelPettingZooEnv` wrapper.

RLlib is the way to train across machines: its env runners (local processes, or workers of a Ray
cluster started with `ray start --head` on one machine and `ray start --address=HEAD:6379` on
the others) each step their own copies of the environment and send batches to the learner. This
script is the one-machine version; on a cluster raise `--env-runners` and connect with
`ray.init(address="auto")`.

RLlib's default encoders take boxes, not Gymnasium's Graph space, so `OwnView` gives each agent a
flat box: its own node row of the graph (position, height, battery, charging flag, ...), the other
UAVs' rows, and the image downsampled to 8 x 8 per channel. All agents share one policy.

    pip install ./python "ray[rllib]" torch
    python examples/python/rllib_ppo.py --iterations 5

Not run in CI. What it measured here is in python/README.md, "Examples".
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.wrappers import BaseParallelWrapper

import mmdegat


class OwnView(BaseParallelWrapper):
    """Each agent's observation as one float32 box: own row, the other UAVs' rows, a coarse image."""

    def __init__(self, env, cells: int = 8):
        super().__init__(env)
        self.k, self.cells = len(env.possible_agents), cells
        node = env.observation_space(env.possible_agents[0])["graph"].node_space
        image = env.observation_space(env.possible_agents[0])["image"]
        self.pool = image.shape[-1] // cells
        width = self.k * node.shape[0] + image.shape[0] * cells * cells
        self._space = spaces.Box(-np.inf, np.inf, (width,), np.float32)

    def observation_space(self, agent):
        return self._space

    def _view(self, obs: dict) -> np.ndarray:
        nodes, i = obs["graph"].nodes[: self.k], obs["index"]
        order = [i] + [j for j in range(self.k) if j != i]
        c, s = obs["image"].shape[0], self.cells
        coarse = obs["image"].reshape(c, s, self.pool, s, self.pool).mean(axis=(2, 4))
        return np.concatenate([nodes[order].reshape(-1), coarse.reshape(-1)]).astype(np.float32)

    def reset(self, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        return {a: self._view(o) for a, o in obs.items()}, info

    def step(self, actions):
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        return {a: self._view(o) for a, o in obs.items()}, rewards, terms, truncs, infos


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="k4n100")
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--env-runners", type=int, default=1)
    args = parser.parse_args()

    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    ray.init(num_cpus=max(2, args.env_runners + 1), include_dashboard=False)
    register_env("mmdegat", lambda cfg: ParallelPettingZooEnv(OwnView(mmdegat.parallel_env(cfg["scenario"]))))
    config = (
        PPOConfig()
        .environment("mmdegat", env_config={"scenario": args.scenario})
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *a, **k: "shared")
        .env_runners(num_env_runners=args.env_runners, rollout_fragment_length=500)
        .training(train_batch_size=2000, minibatch_size=250, num_epochs=4, lr=3e-4)
    )
    algo = config.build_algo()
    start = time.perf_counter()
    for it in range(1, args.iterations + 1):
        result = algo.train()
        runners = result.get("env_runners", {})
        print(
            f"iteration {it}: {runners.get('num_env_steps_sampled_lifetime', '?')} env steps, "
            f"episode return mean {runners.get('episode_return_mean', float('nan')):.1f}, "
            f"{time.perf_counter() - start:.0f} s",
            flush=True,
        )
    algo.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()
