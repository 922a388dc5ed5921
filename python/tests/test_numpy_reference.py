"""The plain-NumPy reference environment (python/mmdegat/numpy_env.py) against the Rust simulator.

Each comparison writes actions to a file, plays them back with ``mmdegat trace --actions`` (the
release binary; see ``conftest.cli``), steps ``NumpyCoverageEnv`` with the same
actions on the trace header's config and layout, and compares every slot record:

- exactly: which UAV serves which user on which subchannel (and the link order), the charging and
  grounded flags, the violation counts;
- to rtol = 1e-9, atol = 1e-9 (``RTOL``, ``ATOL``): every float of the record (positions, speeds,
  batteries, SNRs, rates, throughput, the slot's bits and energy, the reward, its parts, the
  per-UAV parts, the KPIs) and eps_max against the header's ``eps_max_bit_per_j``.

Observations are not in the trace; they are checked here for internal consistency (shapes,
masses, the direct formulas, the graph's node and edge rules) and against the Rust core's own
observation through the binding (``test_observations_equal_the_rust_cores``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import run_trace
from mmdegat.numpy_env import DEFAULT_CONFIG, NumpyCoverageEnv, Propulsion, Channel, preset_config

RTOL = 1e-9
ATOL = 1e-9


# --------------------------------------------------------------------------- helpers


def close(got, want, what: str) -> None:
    np.testing.assert_allclose(np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64),
                               rtol=RTOL, atol=ATOL, err_msg=what)


def compare_episode(header, records, actions, **env_kwargs) -> NumpyCoverageEnv:
    """Steps a NumpyCoverageEnv of ``header`` through ``actions`` and checks every record."""
    env = NumpyCoverageEnv.from_trace_header(header, **env_kwargs)
    close(env.eps_max, header["eps_max_bit_per_j"], "eps_max")
    assert len(records) == len(actions)
    c = env.config
    for t, (rec, action) in enumerate(zip(records, actions)):
        obs, reward, info = env.step(action)
        at = f"slot {t}"
        assert info["slot"] == rec["slot"] == t
        # Discrete state: exact.
        assert env.charging.tolist() == rec["charging"], at
        assert env.grounded.tolist() == rec["grounded"], at
        assert info["violations"] == rec["violations"], at
        got_links = [(u, m, j) for u, m, j, _, _ in info["links"]]
        want_links = [(l["uav"], l["subchannel"], l["user"]) for l in rec["links"]]
        assert got_links == want_links, at
        # Floats: to tolerance.
        close(env.uav_positions, rec["uav_positions"], f"{at}: uav_positions")
        close(info["speeds_mps"], rec["speeds_mps"], f"{at}: speeds_mps")
        close(env.energies_j, rec["energies_j"], f"{at}: energies_j")
        close([l[3] for l in info["links"]], [l["snr"] for l in rec["links"]], f"{at}: snr")
        close([l[4] for l in info["links"]], [l["rate_bps"] for l in rec["links"]], f"{at}: rate_bps")
        close(env.throughput_bits, rec["throughput_bits"], f"{at}: throughput_bits")
        close(info["slot_bits"], rec["slot_bits"], f"{at}: slot_bits")
        close(info["slot_energy_j"], rec["slot_energy_j"], f"{at}: slot_energy_j")
        close(reward, rec["reward"], f"{at}: reward")
        for part in ("efficiency", "fairness", "penalty"):
            close(info["reward_parts"][part], rec["reward_parts"][part], f"{at}: reward_parts.{part}")
            close([p[part] for p in info["uav_reward_parts"]], [p[part] for p in rec["uav_reward_parts"]],
                  f"{at}: uav_reward_parts.{part}")
        want_uav_rewards = [
            c["weight_efficiency"] * p["efficiency"] + c["weight_fairness"] * p["fairness"]
            + c["penalty_weight"] * p["penalty"]
            for p in rec["uav_reward_parts"]
        ]
        close(info["uav_rewards"], want_uav_rewards, f"{at}: uav_rewards")
        for kpi, value in rec["kpis"].items():
            close(info["kpis"][kpi], value, f"{at}: kpis.{kpi}")
        check_observation(env, obs)
    return env


def random_actions(rng: np.random.Generator, slots: int, k: int) -> np.ndarray:
    """Gaussian actions, a fair share beyond [-1, 1] (clipped by the simulator), with a stretch of
    UAV 0 pushing into the top-right corner and of UAV k-1 into the left border."""
    a = rng.normal(0.0, 1.0, size=(slots, k, 2))
    a[10:40, 0] = [3.0, 2.5]
    a[50:80, k - 1] = [-1.7, 0.2]
    return a


# --------------------------------------------------------------- observation checks


def direct_user_map(env: NumpyCoverageEnv) -> np.ndarray:
    """Channel 0 from its definition at every cell centre (no windows, no precomputation)."""
    s, cell, sigma = env.cells, env.cell_m, env.config["image_user_sigma_m"]
    centres = (np.arange(s) + 0.5) * cell
    theta = env.throughput_bits
    w = 1.0 - theta / theta.max() if theta.max() > 0 else np.ones_like(theta)
    dx = centres[None, :] - env.users[:, 0:1]  # (N, S) per column
    dy = centres[None, :] - env.users[:, 1:2]  # (N, S) per row
    gx = np.where(np.abs(dx) <= 3 * sigma, np.exp(-dx * dx / (2 * sigma * sigma)), 0.0)
    gy = np.where(np.abs(dy) <= 3 * sigma, np.exp(-dy * dy / (2 * sigma * sigma)), 0.0)
    return np.einsum("j,jr,jc->rc", w, gy, gx)


def direct_entity_map(env: NumpyCoverageEnv) -> np.ndarray:
    """Channel 1 in float64: 0.5 per station and 1 per UAV, split bilinearly, clamped at the border."""
    s, cell = env.cells, env.cell_m
    out = np.zeros((s, s))
    points = [(p, 0.5) for p in env.stations] + [(q, 1.0) for q in env.uav_positions]
    for p, value in points:
        cols, rows = [], []
        for coord, dest in ((p[0], cols), (p[1], rows)):
            f = coord / cell - 0.5
            i0 = math.floor(f)
            t = f - i0
            dest += [(min(max(i0, 0), s - 1), 1 - t), (min(max(i0 + 1, 0), s - 1), t)]
        for r, wr in rows:
            for col, wc in cols:
                out[r, col] += value * wr * wc
    return out


def check_observation(env: NumpyCoverageEnv, obs) -> None:
    """The observation of ``env``'s state, checked against the layout rules of observation.rs."""
    k, n, m = env.num_uavs, env.num_users, env.num_stations
    s, side = env.cells, env.side_m
    image, graph = obs["image"], obs["graph"]
    assert image.shape == (2, s, s) and image.dtype == np.float32
    # Channel 1: mass 0.5 M + K, and the bilinear split of every entity.
    assert abs(float(image[1].astype(np.float64).sum()) - (0.5 * m + k)) < 1e-4
    np.testing.assert_allclose(image[1], direct_entity_map(env), atol=1e-6)
    # Channel 0: the direct formula.
    want = direct_user_map(env)
    assert np.all(np.abs(image[0] - want) <= 1e-5 * (1.0 + want))

    x, edge_index, edge_attr = graph["x"], graph["edge_index"], graph["edge_attr"]
    nodes = k + n + m
    dim = 10 if env.config["uav_velocity_features"] else 8
    assert x.shape == (nodes, dim) and x.dtype == np.float32
    assert edge_index.dtype == np.int64 and edge_index.shape[0] == 2
    assert edge_attr.dtype == np.float32 and edge_attr.shape == (edge_index.shape[1], 3)
    # Node features.
    pos = np.concatenate([env.uav_positions, env.users, env.stations])
    kind = np.repeat(np.eye(3, dtype=np.float32), [k, n, m], axis=0)
    np.testing.assert_array_equal(x[:, :3], kind)
    np.testing.assert_array_equal(x[:, 3:5], (pos / side).astype(np.float32))
    np.testing.assert_array_equal(x[:k, 5], np.float32(env.altitude_m / 100.0))
    np.testing.assert_array_equal(x[:k, 6], (env.energies_j / env.capacity_j).astype(np.float32))
    np.testing.assert_array_equal(x[:k, 7], env.charging.astype(np.float32))
    theta_ref = max(env.throughput_bits.mean(), env.config["throughput_ref_floor_bits"])
    np.testing.assert_allclose(x[k:k + n, 5], env.throughput_bits / theta_ref, rtol=1e-6)
    assert not x[k:, 6:8].any() and not x[k + n:, 5].any()
    if dim == 10:
        np.testing.assert_array_equal(x[:k, 8:], env.velocities.astype(np.float32))
        assert not x[k:, 8:].any()
        assert np.all(np.abs(env.velocities) <= 1.0 + 1e-12)
    # Edges: self-loops first, in node order, with zero features.
    src, dst = edge_index
    np.testing.assert_array_equal(src[:nodes], np.arange(nodes))
    np.testing.assert_array_equal(dst[:nodes], np.arange(nodes))
    assert not edge_attr[:nodes].any()
    # Then pairs: UAV -> node, node -> UAV, UAV by UAV, users (ascending) before stations.
    fs, fd = src[nodes:].reshape(-1, 2), dst[nodes:].reshape(-1, 2)
    np.testing.assert_array_equal(fs[:, 1], fd[:, 0])
    np.testing.assert_array_equal(fs[:, 0], fd[:, 1])
    uav, other = fs[:, 0], fd[:, 0]
    d = pos[None, :, :] - env.uav_positions[:, None, :]
    d_h = np.hypot(d[..., 0], d[..., 1])  # (K, nodes)
    r_cov, h, r_cg = env.config["coverage_radius_m"], env.altitude_m, env.config["charging_radius_m"]
    rule = np.zeros((k, nodes), dtype=bool)
    rule[:, k:k + n] = np.sqrt(d_h[:, k:k + n] ** 2 + h * h) <= r_cov
    rule[:, k + n:] = d_h[:, k + n:] <= r_cg
    want_pairs = np.argwhere(rule)  # row-major: the edge order of observation.rs
    np.testing.assert_array_equal(np.stack([uav, other], axis=1), want_pairs)
    # Edge features, eq. (22) over L: [(x_dst - x_src)/L, (y_dst - y_src)/L, d/L].
    attr = edge_attr[nodes:]
    want_attr = np.concatenate([(pos[dst[nodes:]] - pos[src[nodes:]]) / side,
                                (d_h[uav, other] / side).repeat(2)[:, None]], axis=1)
    np.testing.assert_allclose(attr, want_attr, atol=1e-6)


# --------------------------------------------------------------------------- tests


def test_k4n100_matches_the_rust_trace(cli, tmp_path):
    """The default scenario: 150 slots of random actions (some beyond [-1, 1], stretches into the
    border), fairness increment, keep-links difference reward, 64 x 64 image."""
    rng = np.random.default_rng(20261224)
    actions = random_actions(rng, 150, 4)
    header, records = run_trace(cli, tmp_path, actions=actions, scenario="k4n100", seed=7)
    assert header["config"]["fairness_reward"] == "increment"
    assert np.abs(actions).max() > 1.0
    assert sum(r["violations"]["boundary"] for r in records) > 20
    env = compare_episode(header, records, actions)
    # Flat (2K,) actions are the same as (K, 2) pairs.
    flat = NumpyCoverageEnv.from_trace_header(header)
    for a in actions[:20]:
        flat.step(a.ravel())
    replay = NumpyCoverageEnv.from_trace_header(header)
    for a in actions[:20]:
        replay.step(a)
    np.testing.assert_array_equal(flat.throughput_bits, replay.throughput_bits)
    # reset() starts over: the same first slot again.
    first = env.reset()
    np.testing.assert_array_equal(env.uav_positions, np.array(header["uav_start"]))
    assert env.slot == 0 and not env.throughput_bits.any() and np.all(env.energies_j == env.capacity_j)
    check_observation(env, first)
    _, reward, _ = env.step(actions[0])
    close(reward, records[0]["reward"], "reward after reset")


def scripted_actions(env: NumpyCoverageEnv, rng: np.random.Generator) -> np.ndarray:
    """Closed-loop actions on the NumPy side (they are only inputs: the Rust run replays them):
    UAV 0 flies to its nearest station whenever its battery is below 70 % and stays until 95 %,
    else wanders; UAV 1 keeps pushing into the corner (0, 0), far from every station, until its
    battery runs out; the others wander with Gaussian actions (often beyond [-1, 1])."""
    env.reset()
    out, heading_home = [], False
    longest = env.max_speed_mps * env.dt_m
    while not env.done:
        a = rng.normal(0.0, 1.2, size=(env.num_uavs, 2))
        q = env.uav_positions
        fraction = env.energies_j[0] / env.capacity_j
        heading_home = fraction < 0.7 or (heading_home and fraction < 0.95)
        if heading_home:
            station = env.stations[np.argmin(((env.stations - q[0]) ** 2).sum(axis=1))]
            a[0] = (station - q[0]) / longest
        a[1] = (np.array([0.0, 0.0]) - q[1]) / longest * 5.0 + rng.normal(0.0, 0.1, 2)
        out.append(a)
        env.step(a)
    return np.array(out)


def test_small_battery_charging_grounding_running_fairness_velocity_features(cli, tmp_path):
    """k3n100 with a 100 kJ battery over 300 slots: UAV 0 charges (several times), UAV 1 grounds;
    fairness_reward running, the velocity features on, a 16 x 16 image."""
    config = preset_config("k3n100")
    config.update(
        battery_capacity_j=100e3,
        episode_slots=300,
        fairness_reward="running",
        uav_velocity_features=True,
        image_cells=16,
    )
    # The layout first (one slot of the random policy), then actions planned on the NumPy side.
    header, _ = run_trace(cli, tmp_path, config=config, seed=11, steps=1, name="layout")
    actions = scripted_actions(NumpyCoverageEnv.from_trace_header(header), np.random.default_rng(5))
    header, records = run_trace(cli, tmp_path, actions=actions, config=config, seed=11)
    assert header["config"]["fairness_reward"] == "running" and header["config"]["uav_velocity_features"]
    charged = sum(r["charging"][0] for r in records)
    assert charged >= 3, f"UAV 0 charged in {charged} slots only"
    assert records[-1]["grounded"][1], "UAV 1 did not ground"
    assert any(r["violations"]["below_min_energy"] for r in records)
    env = compare_episode(header, records, actions, exact_image=True)
    # The grounded UAV stays where it landed and spends nothing.
    landed = next(t for t, r in enumerate(records) if r["grounded"][1])
    np.testing.assert_array_equal(env.uav_positions[1], records[landed]["uav_positions"][1])
    assert all(r["speeds_mps"][1] == 0.0 for r in records[landed + 1:])
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(actions[0])


@pytest.mark.parametrize("scenario", ["k3n100", "k5n100", "k4n150"])
def test_other_presets(cli, tmp_path, scenario):
    """The other presets as the CLI names them, 90 slots of random actions."""
    rng = np.random.default_rng({"k3n100": 31, "k5n100": 51, "k4n150": 4150}[scenario])
    k = preset_config(scenario)["num_uavs"]
    actions = random_actions(rng, 90, k)
    header, records = run_trace(cli, tmp_path, actions=actions, scenario=scenario, seed=3)
    assert header["config"] == {key: v for key, v in preset_config(scenario).items() if key in header["config"]}
    compare_episode(header, records, actions)


def test_reassociate_difference_reward(cli, tmp_path):
    """difference_reward = reassociate: the counterfactual association without each UAV. UAVs
    start close together here (a random walk around one hotspot) so that they share users."""
    config = preset_config("k5n100")
    config.update(difference_reward="reassociate", episode_slots=80, image_cells=16)
    rng = np.random.default_rng(99)
    actions = rng.normal(0.0, 0.6, size=(80, 5, 2))
    header, records = run_trace(cli, tmp_path, actions=actions, config=config, seed=5)
    assert header["config"]["difference_reward"] == "reassociate"
    compare_episode(header, records, actions)


def test_eps_max_and_physics_sanity_values():
    """Values docs/PARAMETERS.md quotes (and the Rust unit tests check), without the binary."""
    env = NumpyCoverageEnv(DEFAULT_CONFIG, np.full((100, 2), 500.0), None, np.full((4, 2), 500.0))
    assert abs(env.eps_max / 1e3 - 467.0) < 1.0
    ch = Channel(DEFAULT_CONFIG)
    for d, snr_db, mbps in [(0.0, 55.5, 15.72), (200.0, 34.8, 8.85), (335.0, 15.7, 2.74)]:
        snr = float(ch.snr(d))
        assert abs(10 * math.log10(snr) - snr_db) < 0.1
        assert abs(float(ch.rate_bps(snr)) / 1e6 - mbps) < 0.02
    p = Propulsion(DEFAULT_CONFIG)
    assert abs(p.hover_power_w() - 168.49) < 0.01
    assert abs(float(p.power_w(10.0)) - 126.03) < 0.05 and abs(float(p.power_w(20.0)) - 178.3) < 0.1


def test_bad_input_is_refused_and_leaves_the_state():
    rng = np.random.default_rng(0)
    users, start = rng.uniform(0, 1000, (100, 2)), rng.uniform(0, 1000, (4, 2))
    env = NumpyCoverageEnv(DEFAULT_CONFIG, users, None, start)
    before = env.uav_positions.copy()
    for bad in (np.zeros(7), np.zeros((2, 4)), [np.nan] + [0.0] * 7, [0.0] * 7 + [np.inf]):
        with pytest.raises(ValueError):
            env.step(bad)
    np.testing.assert_array_equal(env.uav_positions, before)
    assert env.slot == 0
    with pytest.raises(ValueError, match="zone-free"):
        NumpyCoverageEnv({"no_fly_zones": [{"rect": {"min": [480, 0], "max": [520, 450]}}]}, users, None, start)
    with pytest.raises(ValueError, match="unknown config fields"):
        NumpyCoverageEnv({"no_such_field": 1}, users, None, start)
    with pytest.raises(ValueError, match="stations"):
        NumpyCoverageEnv(DEFAULT_CONFIG, users, [[1.0, 1.0]], start)


def test_observation_rules_without_the_binary():
    """The observation checks on a layout with users on the border and UAVs in corners, through
    a few slots (including a served user whose priority is 0), both image modes."""
    rng = np.random.default_rng(1)
    users = rng.uniform(0, 1000, (100, 2))
    users[:4] = [[0.0, 0.0], [1000.0, 1000.0], [0.0, 523.0], [777.0, 1000.0]]
    start = np.array([[0.0, 0.0], [1000.0, 0.0], [250.0, 250.0], [500.0, 500.0]])
    config = dict(DEFAULT_CONFIG, uav_velocity_features=True)
    fast = NumpyCoverageEnv(config, users, None, start)
    exact = NumpyCoverageEnv(config, users, None, start, exact_image=True)
    check_observation(fast, fast.observation())
    for _ in range(12):
        a = rng.uniform(-1.5, 1.5, (4, 2))
        obs_fast, r_fast, _ = fast.step(a)
        obs_exact, r_exact, _ = exact.step(a)
        assert r_fast == r_exact
        check_observation(fast, obs_fast)
        np.testing.assert_allclose(obs_fast["image"], obs_exact["image"], rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(obs_fast["image"][1], obs_exact["image"][1])
        for key in ("x", "edge_index", "edge_attr"):
            np.testing.assert_array_equal(obs_fast["graph"][key], obs_exact["graph"][key])
    assert (obs_fast["image"][0] == 0).sum() < obs_fast["image"][0].size  # something to see


@pytest.mark.parametrize(
    "scenario, overrides",
    [("k4n100", None), ("k3n100", {"image_cells": 16, "uav_velocity_features": True})],
)
def test_observations_equal_the_rust_cores(scenario, overrides):
    """The reference's observation against the core's, through the binding, slot by slot: with
    ``exact_image=True`` every value is equal; the default matrix-product user map agrees to
    float32 rounding."""
    import mmdegat

    rust = mmdegat.UavCoverageEnv(scenario, overrides=overrides)
    rust_obs, _ = rust.reset(seed=13)
    state = rust.state()
    exact = NumpyCoverageEnv(rust.config, state["users"], state["stations"], state["uav_start"], exact_image=True)
    fast = NumpyCoverageEnv(rust.config, state["users"], state["stations"], state["uav_start"])
    pairs = [(rust_obs, exact.reset(), fast.reset())]
    actions = random_actions(np.random.default_rng(8), 60, rust.num_uavs)
    for action in actions:
        pairs.append((rust.step(action.astype(np.float32))[0], exact.step(action.astype(np.float32))[0],
                      fast.step(action.astype(np.float32))[0]))
    for t, (r, e, f) in enumerate(pairs):
        np.testing.assert_array_equal(e["image"], r["image"], err_msg=f"slot {t}: image")
        np.testing.assert_array_equal(e["graph"]["x"], r["graph"].nodes, err_msg=f"slot {t}: nodes")
        np.testing.assert_array_equal(e["graph"]["edge_index"], r["graph"].edge_links.T, err_msg=f"slot {t}: links")
        np.testing.assert_array_equal(e["graph"]["edge_attr"], r["graph"].edges, err_msg=f"slot {t}: edges")
        np.testing.assert_allclose(f["image"], r["image"], rtol=1e-5, atol=1e-6, err_msg=f"slot {t}: image")
        np.testing.assert_array_equal(f["graph"]["x"], r["graph"].nodes)


@pytest.mark.parametrize("name", ["k3n100", "k4n100", "k5n100", "k4n150"])
def test_the_references_configs_are_the_cores(name):
    """The reference writes the defaults and the presets out; they must be the core's own."""
    import mmdegat

    core = mmdegat.load_config(name)
    mine = preset_config(name)
    assert {key: mine[key] for key in core} == core
    # The fields the core leaves out of its JSON at their defaults.
    assert set(mine) - set(core) <= {"no_fly_zones", "zone_graph", "uav_velocity_features", "difference_reward"}
    assert mmdegat.load_config(mine) == core
