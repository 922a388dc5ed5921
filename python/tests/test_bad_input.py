"""Bad input is a Python exception with the command-line program's message, never a crash."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium
import numpy as np
import pytest

import mmdegat


@pytest.fixture
def env():
    e = mmdegat.UavCoverageEnv("k4n100", overrides={"image_cells": 16, "episode_slots": 3})
    e.reset(seed=1)
    return e


def test_wrong_action_shape_dtype_and_values(env):
    with pytest.raises(ValueError, match=r"shape \(3, 2\); expected \(4, 2\)"):
        env.step(np.zeros((3, 2), np.float32))
    with pytest.raises(ValueError, match="dtype int64"):
        env.step(np.zeros((4, 2), np.int64))
    with pytest.raises(ValueError, match="dtype"):
        env.step([["a", "b"]] * 4)
    bad = np.zeros((4, 2), np.float32)
    bad[1, 1] = np.nan
    with pytest.raises(ValueError, match=r"action\[3\] = NaN is not finite"):
        env.step(bad)
    bad[1, 1] = np.inf
    with pytest.raises(ValueError, match=r"action\[3\] = inf is not finite"):
        env.step(bad)
    # A refused action leaves the episode where it was.
    assert env.state()["slot"] == 0


def test_step_after_truncation_and_before_reset():
    env = mmdegat.UavCoverageEnv("k3n100", overrides={"image_cells": 8, "episode_slots": 2})
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros((3, 2), np.float32))
    env.reset(seed=2)
    env.step(np.zeros((3, 2), np.float32))
    assert env.step(np.zeros((3, 2), np.float32))[3]
    with pytest.raises(ValueError, match=r"the episode is over \(T_max slots reached\); call reset"):
        env.step(np.zeros((3, 2), np.float32))


@pytest.mark.parametrize(
    "scenario, overrides, message",
    [
        ("k4n100", {"coverage_radius_m": -1}, "coverage_radius_m"),
        ("k4n100", {"num_usres": 3}, "unknown field `num_usres`"),
        ("k4n100", {"num_uavs": "four"}, "num_uavs"),
        ("k4n100", {"max_speed_mps": float("nan")}, "NaN"),
        ("k9n1", None, "unknown scenario `k9n1`"),
        ({"image_cells": 0}, None, "image_cells"),
        ({"no_fly_zones": [{"rect": {"min": [0, 0], "max": [1000, 1000]}}]}, None, "no_fly_zones"),
        ("/nonexistent/config.json", None, "/nonexistent/config.json"),
    ],
)
def test_bad_configs_are_value_errors_naming_the_field(scenario, overrides, message):
    with pytest.raises(ValueError, match=message):
        mmdegat.UavCoverageEnv(scenario, overrides=overrides)


def test_a_config_file_with_a_bad_field_names_the_file(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"num_users": -3}))
    with pytest.raises(ValueError, match=f"{path}.*num_users"):
        mmdegat.UavCoverageEnv(str(path))
    path.write_text("{not json")
    with pytest.raises(ValueError, match="malformed config"):
        mmdegat.UavCoverageEnv(path)


def test_a_rust_panic_is_a_python_exception_not_an_abort():
    # In a child process, so that an abort (the failure this guards against) cannot take the
    # test runner with it.
    code = (
        "import mmdegat._core as c\n"
        "try:\n"
        "    c._panic_for_test()\n"
        "except RuntimeError as e:\n"
        "    print('caught:', e)\n"
        "print('still running')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "caught: internal error in mmdegat" in done.stdout
    assert "still running" in done.stdout
