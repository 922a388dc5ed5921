"""`parallel_env` against PettingZoo's API and seed tests, and against the single environment."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import mmdegat

SMALL = {"image_cells": 16, "episode_slots": 30}


@pytest.mark.parametrize("reward", ["difference", "team"])
def test_pettingzoo_api_test_passes(reward):
    env = mmdegat.parallel_env("k4n100", overrides=SMALL, reward=reward)
    parallel_api_test(env, num_cycles=40)


def test_pettingzoo_seed_test_passes():
    parallel_seed_test(lambda: mmdegat.parallel_env("k3n100", overrides=SMALL))


def test_agents_get_their_index_the_shared_observation_and_their_rewards():
    par = mmdegat.parallel_env("k4n100", overrides=SMALL)
    single = mmdegat.UavCoverageEnv("k4n100", overrides=SMALL)
    team = mmdegat.parallel_env("k4n100", overrides=SMALL, reward="team")
    obs, _ = par.reset(seed=9)
    team.reset(seed=9)
    single.reset(seed=9)
    assert [obs[a]["index"] for a in par.agents] == [0, 1, 2, 3]
    rng = np.random.default_rng(0)
    for _ in range(SMALL["episode_slots"]):
        joint = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        actions = {f"uav_{k}": joint[k] for k in range(4)}
        obs, rewards, terms, truncs, _ = par.step(actions)
        _, team_rewards, _, _, _ = team.step(actions)
        single_obs, reward, _, truncated, info = single.step(joint)
        np.testing.assert_array_equal(obs["uav_2"]["image"], single_obs["image"])
        np.testing.assert_array_equal(obs["uav_2"]["graph"].nodes, single_obs["graph"].nodes)
        assert [rewards[f"uav_{k}"] for k in range(4)] == list(info["uav_rewards"])
        assert set(team_rewards.values()) == {reward}
        assert not any(terms.values()) and all(v == truncated for v in truncs.values())
        state = par.state()
        assert state in par.state_space
        np.testing.assert_array_equal(state[: 2 * 16 * 16], single_obs["image"].ravel())
    assert par.agents == []
    with pytest.raises(ValueError, match="episode is over"):
        par.step(actions)


def test_actions_must_name_every_live_agent():
    par = mmdegat.parallel_env("k3n100", overrides=SMALL)
    par.reset(seed=1)
    with pytest.raises(ValueError, match="missing"):
        par.step({"uav_0": np.zeros(2, np.float32)})
    with pytest.raises(ValueError, match="unknown"):
        par.step({f"uav_{k}": np.zeros(2, np.float32) for k in range(4)})
    with pytest.raises(ValueError, match="shape"):
        par.step({f"uav_{k}": np.zeros(3, np.float32) for k in range(3)})
