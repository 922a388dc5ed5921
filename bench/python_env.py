#!/usr/bin/env python3
"""Steps per second of the simulator from Python: the plain-NumPy reference against the Rust core.

Measures, on k4n100 with the paper's 64 x 64 image and with 16 x 16:

- `numpy`: `mmdegat.numpy_env.NumpyCoverageEnv`, the same step and observation in NumPy;
- `single`: `mmdegat.UavCoverageEnv` (one environment, one thread);
- `vector`: `mmdegat.VectorEnv` with 16 environments on 1 and on 2 threads.

Every environment gets the same pre-drawn uniform random actions and is reset when its 500-slot
episode is truncated (the vector env resets itself), so a figure is what an RL loop without a
network would see. Each figure is the median of `--rounds` rounds, a ratio the median of the
ratios within each round. Targets (issue 35): the single
env at least 20x the NumPy one; the vector env at least 1.7x from 1 to 2 threads.

    OPENBLAS_NUM_THREADS=1 python bench/python_env.py --json bench/python_env.json

Set `OPENBLAS_NUM_THREADS=1` (as above) so the NumPy reference's one matrix product runs on one
thread, as the single env does; this script sets it itself when it is unset.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import mmdegat  # noqa: E402
from mmdegat.numpy_env import NumpyCoverageEnv  # noqa: E402


def cpu_name() -> str:
    """The CPU's model name from lscpu (or the platform's description)."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or platform.machine()


def time_single(env_step, reset, actions: np.ndarray, slots: int) -> float:
    """Steps/s of one environment driven by `actions`, reset every `slots` steps."""
    reset()
    start = time.perf_counter()
    t = 0
    for action in actions:
        env_step(action)
        t += 1
        if t == slots:
            reset()
            t = 0
    return len(actions) / (time.perf_counter() - start)


def bench_numpy(overrides: dict, actions: np.ndarray) -> float:
    core = mmdegat.UavCoverageEnv("k4n100", overrides=overrides)
    core.reset(seed=1)
    state = core.state()
    env = NumpyCoverageEnv(core.config, state["users"], state["stations"], state["uav_start"])
    return time_single(env.step, env.reset, actions, core.episode_slots)


def bench_single(overrides: dict, actions: np.ndarray) -> float:
    env = mmdegat.UavCoverageEnv("k4n100", overrides=overrides)
    return time_single(env.step, lambda: env.reset(seed=1), actions, env.episode_slots)


def bench_vector(overrides: dict, actions: np.ndarray, num_envs: int, threads: int) -> float:
    env = mmdegat.VectorEnv(num_envs, "k4n100", overrides=overrides, num_threads=threads)
    env.reset(seed=1)
    start = time.perf_counter()
    for batch in actions:
        env.step(batch)
    return len(actions) * num_envs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=3, help="rounds per figure; the median is reported")
    parser.add_argument("--steps", type=int, default=3000, help="environment steps per round")
    parser.add_argument("--num-envs", type=int, default=16, help="environments of the vector env")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    single_actions = rng.uniform(-1, 1, (args.steps, 4, 2)).astype(np.float32)
    vector_actions = rng.uniform(-1, 1, (args.steps // args.num_envs, args.num_envs, 4, 2)).astype(np.float32)
    numpy_steps = max(args.steps // 10, 200)
    # Rounds are the outer loop and the ratios are taken within a round, so a slow stretch of a
    # shared machine slows both sides of a ratio alike.
    samples = {cells: [] for cells in (64, 16)}
    for _ in range(args.rounds):
        for cells in samples:
            overrides = {"image_cells": cells}
            samples[cells].append(
                {
                    "numpy": bench_numpy(overrides, single_actions[:numpy_steps]),
                    "single": bench_single(overrides, single_actions),
                    "vector_1": bench_vector(overrides, vector_actions, args.num_envs, 1),
                    "vector_2": bench_vector(overrides, vector_actions, args.num_envs, 2),
                }
            )
    rows = []
    for cells, rounds in samples.items():
        row = {"image_cells": cells}
        for name in ("numpy", "single", "vector_1", "vector_2"):
            row[name] = statistics.median(r[name] for r in rounds)
        row["single_over_numpy"] = statistics.median(r["single"] / r["numpy"] for r in rounds)
        row["two_over_one_thread"] = statistics.median(r["vector_2"] / r["vector_1"] for r in rounds)
        rows.append(row)
    cpu = cpu_name()
    print(f"k4n100, steps/s and ratios (medians of {args.rounds} rounds), {cpu}, {os.cpu_count()} CPUs")
    print("| image | NumPy env | UavCoverageEnv | single / NumPy | VectorEnv(16), 1 thread | 2 threads | 2 / 1 threads |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['image_cells']}x{r['image_cells']} | {r['numpy']:.0f} | {r['single']:.0f} | "
            f"{r['single_over_numpy']:.1f}x | {r['vector_1']:.0f} | {r['vector_2']:.0f} | "
            f"{r['two_over_one_thread']:.2f}x |"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"cpu": cpu, "cpus": os.cpu_count(), "rounds": args.rounds, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
