"""Stable-Baselines3 PPO on `mmdegat.UavCoverageEnv`, judged against the Random policy.

SB3 has no Graph space, so a small wrapper (`UavFeatures`) gives it a `Dict` of two boxes: the
paper's 2-channel image and the UAVs' own rows of the graph's node features (the first K nodes
are the UAVs). SB3's `MultiInputPolicy` reads the image with its NatureCNN (the image is a float
map, so `normalize_images=False`) and the UAV rows with an MLP, then one actor and one critic.

After training, the policy and Random play the same evaluation episodes (seeds 1 000 000 + i,
the validation layouts of run seed 0; training draws its episodes from seed 0's generator) and
the script prints the episode-end composite score F x E of each, the policy both with its mean
action and with sampled actions.

    pip install ./python stable-baselines3      # plus PyTorch (the CPU build is enough)
    python examples/python/sb3_ppo.py --timesteps 100000

Not run in CI (PyTorch is large). Measured figures are in python/README.md, "Examples".
"""

from __future__ import annotations

import argparse
import time

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO

import mmdegat

EVAL_BASE = 1_000_000


class UavFeatures(gymnasium.ObservationWrapper):
    """The image and the UAVs' node rows `(K, F)` as a `Dict` of boxes."""

    def __init__(self, env: mmdegat.UavCoverageEnv):
        super().__init__(env)
        self.k = env.num_uavs
        node = env.observation_space["graph"].node_space
        low, high = np.tile(node.low, (self.k, 1)), np.tile(node.high, (self.k, 1))
        self.observation_space = spaces.Dict(
            {"image": env.observation_space["image"], "uavs": spaces.Box(low, high, dtype=np.float32)}
        )

    def observation(self, obs):
        return {"image": obs["image"], "uavs": obs["graph"].nodes[: self.k]}


def make_env(scenario: str) -> UavFeatures:
    return UavFeatures(mmdegat.UavCoverageEnv(scenario))


def episode_composite(env: gymnasium.Env, seed: int, act) -> float:
    """Plays the episode of `seed` with `act(obs) -> action`; returns its final composite."""
    obs, _ = env.reset(seed=seed)
    truncated, info = False, {}
    while not truncated:
        obs, _, _, truncated, info = env.step(act(obs))
    return float(info["composite"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="k4n100")
    parser.add_argument("--timesteps", type=int, default=100_000, help="environment steps to train")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="PyTorch threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    env = make_env(args.scenario)
    env.reset(seed=args.seed)
    model = PPO(
        "MultiInputPolicy",
        env,
        n_steps=2000,  # four 500-slot episodes per update
        batch_size=250,
        learning_rate=3e-4,
        gamma=0.99,
        policy_kwargs={"normalize_images": False},
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    start = time.perf_counter()
    model.learn(total_timesteps=args.timesteps)
    train_s = time.perf_counter() - start

    seeds = [EVAL_BASE + i for i in range(args.episodes)]
    eval_env = make_env(args.scenario)
    rng = np.random.default_rng(args.seed)
    space = eval_env.action_space
    scores = {
        "ppo mean action": [episode_composite(eval_env, s, lambda o: model.predict(o, deterministic=True)[0]) for s in seeds],
        "ppo sampled": [episode_composite(eval_env, s, lambda o: model.predict(o, deterministic=False)[0]) for s in seeds],
        "random": [
            episode_composite(eval_env, s, lambda o: rng.uniform(-1, 1, space.shape).astype(np.float32)) for s in seeds
        ],
    }
    print(f"{args.scenario}: SB3 PPO, {args.timesteps} steps in {train_s:.0f} s ({args.timesteps / train_s:.0f} steps/s)")
    print(f"composite over {len(seeds)} episodes (seeds {seeds[0]}..{seeds[-1]}), mean +- std:")
    for name, values in scores.items():
        print(f"  {name:16s} {np.mean(values):.3f} +- {np.std(values):.3f}")


if __name__ == "__main__":
    main()
