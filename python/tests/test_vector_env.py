"""`VectorEnv`: N environments in Rust equal N single environments, whatever the thread count."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import mmdegat

SMALL = {"image_cells": 16, "episode_slots": 7}


def single_envs_with_next_step_autoreset(n, seed, actions):
    """What a vector env must return, computed with N `UavCoverageEnv`s and Gymnasium's
    next-step autoreset rule written out by hand."""
    envs = [mmdegat.UavCoverageEnv("k4n100", overrides=SMALL) for _ in range(n)]
    obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
    needs_reset = [False] * n
    history = [(obs, [0.0] * n, [False] * n)]
    for joint in actions:
        step = []
        for i, env in enumerate(envs):
            if needs_reset[i]:
                o, _ = env.reset()
                step.append((o, 0.0, False))
                needs_reset[i] = False
            else:
                o, r, _, truncated, _ = env.step(joint[i])
                step.append((o, r, truncated))
                needs_reset[i] = truncated
        history.append(tuple(list(x) for x in zip(*step)))
    return history


def batched(obs_list):
    """N single observations joined the way the vector env joins them."""
    nodes = obs_list[0]["graph"].nodes.shape[0]
    edge_index = np.concatenate(
        [o["graph"].edge_links.T + i * nodes for i, o in enumerate(obs_list)], axis=1
    )
    return {
        "image": np.stack([o["image"] for o in obs_list]),
        "x": np.concatenate([o["graph"].nodes for o in obs_list]),
        "edge_index": edge_index,
        "edge_attr": np.concatenate([o["graph"].edges for o in obs_list]),
        "batch": np.repeat(np.arange(len(obs_list)), nodes),
    }


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_vector_env_equals_single_envs_through_autoresets(threads):
    n, seed = 3, 40
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (2 * SMALL["episode_slots"] + 3, n, 4, 2)).astype(np.float32)
    want = single_envs_with_next_step_autoreset(n, seed, actions)
    vec = mmdegat.VectorEnv(n, "k4n100", overrides=SMALL, num_threads=threads)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, _ = vec.reset(seed=seed)
    got = [(obs, np.zeros(n), np.zeros(n, bool))]
    for joint in actions:
        obs, reward, terminated, truncated, _ = vec.step(joint)
        assert not terminated.any()
        assert obs in vec.observation_space
        got.append((obs, reward, truncated))
    for t, ((want_obs, want_r, want_trunc), (obs, reward, truncated)) in enumerate(zip(want, got)):
        expected = batched(want_obs)
        np.testing.assert_array_equal(obs["image"], expected["image"], err_msg=f"step {t}")
        for key in ("x", "edge_index", "edge_attr", "batch"):
            np.testing.assert_array_equal(obs["graph"][key], expected[key], err_msg=f"step {t} {key}")
        np.testing.assert_array_equal(reward, want_r)
        np.testing.assert_array_equal(truncated, want_trunc)
    assert any(any(tr) for _, _, tr in want), "no episode ended; the autoreset was not exercised"


def test_info_holds_kpis_with_masks_and_seeds_are_per_environment():
    vec = mmdegat.VectorEnv(2, "k3n100", overrides=SMALL)
    _, info = vec.reset(seed=[5, None])
    assert info["episode_seed"][0] == 5
    _, _, _, _, info = vec.step(np.zeros((2, 3, 2), np.float32))
    for key in ("fairness", "efficiency", "composite", "boundary"):
        assert info[key].shape == (2,) and info["_" + key].all()
    assert info["uav_rewards"].shape == (2, 3)


def test_bad_actions_change_no_environment():
    vec = mmdegat.VectorEnv(2, "k3n100", overrides=SMALL)
    vec.reset(seed=1)
    before = [vec.env_state(i)["uav_positions"].copy() for i in range(2)]
    bad = np.zeros((2, 3, 2), np.float32)
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"environment 1: action\[4\] = NaN is not finite"):
        vec.step(bad)
    for i in range(2):
        np.testing.assert_array_equal(vec.env_state(i)["uav_positions"], before[i])
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((3, 3, 2), np.float32))
    with pytest.raises(ValueError, match="dtype"):
        vec.step(np.zeros((2, 3, 2), np.int64))
    with pytest.raises(ValueError, match="num_envs"):
        mmdegat.VectorEnv(0)
