"""Shared fixtures: the command-line program (for the exactness tests) and small scenarios."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cli() -> Path:
    """The `mmdegat` program: `$MMDEGAT_BIN`, else `target/release/mmdegat` of this checkout.
    Tests that need it are skipped when it is missing, unless `MMDEGAT_REQUIRE_CLI=1` (as in
    `.ci/run`), which makes a missing program a failure."""
    path = Path(os.environ.get("MMDEGAT_BIN", REPO / "target" / "release" / "mmdegat"))
    if not path.exists():
        message = f"{path} is missing; build it with `cargo build --release` at the repository root"
        if os.environ.get("MMDEGAT_REQUIRE_CLI") == "1":
            pytest.fail(message)
        pytest.skip(message)
    return path


def run_trace(binary: Path, tmp: Path, *, actions=None, scenario=None, config=None, seed=7, steps=None, name="run"):
    """Runs ``mmdegat trace`` and returns (header, slot records)."""
    cmd = [str(binary), "trace", "--seed", str(seed), "--out", str(tmp / f"{name}.jsonl"), "--force"]
    if scenario is not None:
        cmd += ["--scenario", scenario]
    if config is not None:
        (tmp / f"{name}-config.json").write_text(json.dumps(config))
        cmd += ["--config", str(tmp / f"{name}-config.json")]
    if actions is not None:
        (tmp / f"{name}-actions.json").write_text(json.dumps(np.asarray(actions, dtype=np.float64).tolist()))
        cmd += ["--actions", str(tmp / f"{name}-actions.json")]
    else:
        cmd += ["--policy", "random"]
    if steps is not None:
        cmd += ["--steps", str(steps)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, f"{' '.join(cmd)} failed:\n{done.stderr}"
    lines = (tmp / f"{name}.jsonl").read_text().splitlines()
    return json.loads(lines[0]), [json.loads(line) for line in lines[1:]]



def random_actions(rng: np.random.Generator, slots: int, k: int) -> np.ndarray:
    """(slots, k, 2) float32 actions, some beyond [-1, 1] so the clipping is exercised."""
    return rng.uniform(-1.3, 1.3, size=(slots, k, 2)).astype(np.float32)
