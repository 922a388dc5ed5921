"""`UavCoverageEnv` against Gymnasium's checker and the command-line program's trace."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mmdegat
from conftest import random_actions, run_trace


@pytest.mark.parametrize(
    "scenario, overrides",
    [("k4n100", None), ("k3n100", {"image_cells": 16}), ("k4n100-wall", {"zone_graph": True})],
)
def test_gymnasium_checker_passes(scenario, overrides):
    env = mmdegat.UavCoverageEnv(scenario, overrides=overrides)
    check_env(env, skip_render_check=True)


def test_made_by_id_with_rendering():
    env = gymnasium.make(mmdegat.ENV_ID, scenario="k4n100", render_mode="rgb_array")
    check_env(env.unwrapped)
    env.reset(seed=3)
    frame = env.render()
    assert frame.shape == (512, 512, 3) and frame.dtype == np.uint8
    # The picture holds the UAVs' first colour (blue) and the stations' green.
    colours = {tuple(c) for c in frame.reshape(-1, 3)}
    assert (31, 119, 180) in colours and (0, 128, 0) in colours


def test_rendered_zones_are_grey_where_the_wall_is():
    env = mmdegat.UavCoverageEnv("k4n100-wall", render_mode="rgb_array", render_size=200)
    env.reset(seed=1)
    frame = env.render()
    # The wall covers x in (480, 520), y in (0, 450) and (550, 1000): pixel columns 96..104.
    assert tuple(frame[150, 100]) == (180, 180, 180)  # y = 247 m, inside the lower wall
    assert tuple(frame[100, 100]) != (180, 180, 180)  # y = 497 m, in the gap
    assert tuple(frame[150, 20]) != (180, 180, 180)  # x = 102 m, open air


def test_seeded_episodes_repeat_and_unseeded_ones_continue_the_stream():
    a, b = mmdegat.UavCoverageEnv(), mmdegat.UavCoverageEnv()
    first, _ = a.reset(seed=11)
    again, _ = b.reset(seed=11)
    np.testing.assert_array_equal(first["image"], again["image"])
    _, info_a = a.reset()
    _, info_b = b.reset()
    assert info_a["episode_seed"] == info_b["episode_seed"] != 11


def cli_episode(cli, tmp_path, scenario, seed, slots):
    """A fresh `UavCoverageEnv` reset to `seed`, random actions for `slots` slots, and the
    CLI's trace of those actions: `(env, actions, header, records)`."""
    env = mmdegat.UavCoverageEnv(scenario)
    actions = random_actions(np.random.default_rng(seed), slots, env.num_uavs)
    header, records = run_trace(cli, tmp_path, actions=actions, seed=seed, scenario=scenario)
    env.reset(seed=seed)
    return env, actions, header, records


def test_replays_a_cli_trace_bit_for_bit(cli, tmp_path):
    env, actions, header, slots = cli_episode(cli, tmp_path, "k4n100", seed=21, slots=60)
    state = env.state()
    np.testing.assert_array_equal(state["users"], np.array(header["users"]))
    np.testing.assert_array_equal(state["stations"], np.array(header["stations"]))
    np.testing.assert_array_equal(state["uav_start"], np.array(header["uav_start"]))
    assert state["eps_max_bit_per_j"] == header["eps_max_bit_per_j"]
    for t, (action, record) in enumerate(zip(actions, slots)):
        _, reward, terminated, truncated, info = env.step(action)
        state = env.state()
        assert not terminated and not truncated
        assert reward == record["reward"], t
        np.testing.assert_array_equal(state["uav_positions"], np.array(record["uav_positions"]))
        np.testing.assert_array_equal(state["energies_j"], np.array(record["energies_j"]))
        np.testing.assert_array_equal(state["charging"], np.array(record["charging"]))
        np.testing.assert_array_equal(state["grounded"], np.array(record["grounded"]))
        np.testing.assert_array_equal(state["throughput_bits"], np.array(record["throughput_bits"]))
        np.testing.assert_array_equal(info["speeds_mps"], np.array(record["speeds_mps"]))
        links = state["links"]
        got = list(zip(links["uav"], links["subchannel"], links["user"], links["snr"], links["rate_bps"]))
        want = [(l["uav"], l["subchannel"], l["user"], l["snr"], l["rate_bps"]) for l in record["links"]]
        assert got == want, t
        for key in ("fairness", "composite", "efficiency_bit_per_j"):
            assert info[key] == record["kpis"][key], (t, key)
        assert info["efficiency"] == record["kpis"]["efficiency_norm"]
        assert info["reward_parts"] == record["reward_parts"]
        for part in ("efficiency", "fairness", "penalty"):
            want_parts = [p[part] for p in record["uav_reward_parts"]]
            np.testing.assert_array_equal(info["uav_reward_parts"][part], want_parts)
        for key in ("below_min_energy", "boundary", "grounded"):
            assert info["violations"][key] == record["violations"][key]
        assert info["slot_bits"] == record["slot_bits"] and info["slot_energy_j"] == record["slot_energy_j"]


def test_replays_a_zone_scenario_trace(cli, tmp_path):
    env, actions, _, slots = cli_episode(cli, tmp_path, "k4n100-blocks", seed=4, slots=40)
    blocked = 0
    for action, record in zip(actions, slots):
        _, reward, _, _, info = env.step(action)
        assert reward == record["reward"]
        np.testing.assert_array_equal(env.state()["uav_positions"], np.array(record["uav_positions"]))
        assert info["violations"]["zone"] == record["violations"].get("zone", 0)
        blocked += info["violations"]["zone"]
    assert blocked > 0, "the random actions never met a block; choose another seed"


def test_episode_is_truncated_at_t_max_and_never_terminated():
    env = mmdegat.UavCoverageEnv("k3n100", overrides={"episode_slots": 5, "image_cells": 8})
    env.reset(seed=1)
    flags = [env.step(np.zeros((3, 2), np.float32))[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]
