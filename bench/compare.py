"""Ours against PyTorch, cell by cell, alternating: the table of the README's "Performance" section.

What it is: a driver for the two benchmarks this directory pairs. For every round and every cell
(a model and a batch size) it runs `mmdegat bench` (src/cli/bench.rs) and then
`bench/torch_reference.py` on the same model, batch and threads, so both see the machine in the
same state. With --training it instead alternates `mmdegat bench --training --preset quick` and
`bench/torch_training.py` per model. It prints one line per run on stderr and a Markdown table on
stdout.

Why it alternates and reports steal: on a shared virtual machine the speed changes by 2-4x from
minute to minute (README, "Performance"). Running the two sides back to back keeps each ratio
inside one state of the machine, and every run's share of CPU time stolen by the hypervisor
(`cpu_steal_pct`, from /proc/stat) says which state that was. Rounds in which either side saw more
than --max-steal percent are listed but left out of the "quiet" columns; where no round was quiet,
those columns say so rather than fall back to the noisy ones.

The GEMM floor: in every round the MM-DEGAT batch-64 cell also runs the reference with --floor,
which counts the train step's GFLOP of products and convolutions and times a 2048^3 GEMM on the
same threads. The table gives our train step over that floor.

Install:  pip install -r bench/requirements.txt
Run:      cargo build --release
          python bench/compare.py [--mmdegat target/release/mmdegat] [--rounds 3] [--threads 2]
                                  [--reps 30] [--max-steal 5] [--training]
"""
import argparse, json, os, statistics, subprocess, sys, time

HERE = os.path.dirname(os.path.abspath(__file__))
CELLS = [("mm-degat", 64), ("mm-degat", 15), ("mm-degat", 1), ("cnn-ppo", 64), ("degat-ppo", 64), ("gcn-ppo", 64)]
MODELS = ["mm-degat", "degat-ppo", "cnn-ppo", "gcn-ppo"]


def run(cmd):
    """Runs `cmd` and returns its stdout; stops the whole comparison on a failure."""
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"compare.py: {' '.join(cmd)} failed ({out.returncode}):\n{out.stderr}")
    return out.stdout


def cpu_time():
    """(steal, total) jiffies over all CPUs from /proc/stat, or None off Linux."""
    try:
        with open("/proc/stat") as f:
            v = [int(t) for t in next(l for l in f if l.startswith("cpu ")).split()[1:9]]
        return (v[7], sum(v)) if len(v) == 8 else None
    except (OSError, ValueError, StopIteration):
        return None


def steal_between(a, b):
    """Percent of CPU time stolen between two cpu_time() samples, or None."""
    if a is None or b is None or b[1] <= a[1]:
        return None
    return 100.0 * (b[0] - a[0]) / (b[1] - a[1])


def ours_bench(binary, model, batch, threads, reps):
    line = run([binary, "bench", "--model", model, "--batch", str(batch), "--threads", str(threads), "--reps", str(reps)])
    d = json.loads(line.strip().splitlines()[-1])
    return {"fwd": d["forward_ms"], "train": d["train_step_ms"], "steal": d.get("cpu_steal_pct")}


def parse_torch(text):
    """The reference's printed line -> forward and train-step medians, steal and floor fields."""
    toks = text.split()
    medians = [float(t.split("=", 1)[1]) for t in toks if t.startswith("median=")]
    kv = dict(t.split("=", 1) for t in toks if "=" in t and not t.startswith("median="))
    steal = kv.get("cpu_steal_pct")
    out = {"fwd": medians[0], "train": medians[1], "steal": None if steal in (None, "n/a") else float(steal)}
    if "floor_ms" in kv:
        out["floor_ms"] = float(kv["floor_ms"])
        out["gemm_gflops"] = float(kv["gemm_gflops"])
    return out


def torch_ref(model, batch, threads, reps, floor):
    cmd = [sys.executable, os.path.join(HERE, "torch_reference.py"), "--model", model, "--batch", str(batch),
           "--threads", str(threads), "--reps", str(reps)] + (["--floor"] if floor else [])
    return parse_torch(run(cmd))


def quiet(pairs, max_steal):
    """The (ours, torch) pairs in which both runs stole at most max_steal percent (unknown counts as quiet)."""
    return [(o, t) for o, t in pairs if (o["steal"] or 0.0) <= max_steal and (t["steal"] or 0.0) <= max_steal]


def ratio_text(pairs, key):
    """'best / median' of ours over torch across the pairs, or a dash when there are none."""
    if not pairs:
        return "none quiet"
    r = sorted(o[key] / t[key] for o, t in pairs)
    return f"{r[0]:.2f}x / {statistics.median(r):.2f}x"


def steal_range(pairs):
    s = [x["steal"] for pair in pairs for x in pair if x["steal"] is not None]
    return f"{min(s):.0f}-{max(s):.0f}" if s else "n/a"


def cells(a):
    """The bench cells: every round runs ours then the reference for each cell."""
    results = {c: [] for c in CELLS}
    for rnd in range(1, a.rounds + 1):
        for model, batch in CELLS:
            reps = a.reps * 10 // 3 if batch == 1 else a.reps
            o = ours_bench(a.mmdegat, model, batch, a.threads, reps)
            t = torch_ref(model, batch, a.threads, reps, floor=(model, batch) == ("mm-degat", 64))
            results[(model, batch)].append((o, t))
            print(f"round {rnd} {model} b{batch}: ours fwd {o['fwd']:.3f} train {o['train']:.2f} steal {o['steal']} | "
                  f"torch fwd {t['fwd']:.2f} train {t['train']:.2f} steal {t['steal']}"
                  + (f" | floor {t['floor_ms']:.2f} ms at {t['gemm_gflops']:.0f} GFLOP/s" if "floor_ms" in t else ""),
                  file=sys.stderr, flush=True)
    print(f"{a.rounds} rounds, {a.threads} threads; ratios are ours / PyTorch, best / median over rounds; "
          f"quiet = both runs at most {a.max_steal:g} % steal\n")
    print("| model | batch | forward ms, ours / PyTorch | train step ms, ours / PyTorch | train step ratio, all rounds "
          "| train step ratio, quiet rounds | forward ratio, quiet rounds | steal % |")
    print("|---|---|---|---|---|---|---|---|")
    for (model, batch), pairs in results.items():
        med = lambda side, key: statistics.median(p[side][key] for p in pairs)
        q = quiet(pairs, a.max_steal)
        print(f"| {model} | {batch} | {med(0, 'fwd'):.3g} / {med(1, 'fwd'):.3g} | {med(0, 'train'):.3g} / {med(1, 'train'):.3g} "
              f"| {ratio_text(pairs, 'train')} | {ratio_text(q, 'train')} | {ratio_text(q, 'fwd')} | {steal_range(pairs)} |")
    pairs = results[("mm-degat", 64)]
    floors = sorted(o["train"] / t["floor_ms"] for o, t in pairs)
    qf = sorted(o["train"] / t["floor_ms"] for o, t in quiet(pairs, a.max_steal))
    print(f"\nMM-DEGAT batch-64 train step over the GEMM floor: best {floors[0]:.2f}x, median "
          f"{statistics.median(floors):.2f}x (quiet rounds: {f'{qf[0]:.2f}x best, {statistics.median(qf):.2f}x median' if qf else 'none'}); "
          f"GEMM {min(t['gemm_gflops'] for _, t in pairs):.0f}-{max(t['gemm_gflops'] for _, t in pairs):.0f} GFLOP/s")


def training(a):
    """Training throughput: ours (`bench --training --preset quick`) then torch_training.py, per model."""
    results = {m: [] for m in MODELS}
    for rnd in range(1, a.rounds + 1):
        for model in MODELS:
            s0 = cpu_time()
            o = json.loads(run([a.mmdegat, "bench", "--training", "--preset", "quick", "--model", model, "--actors", "4",
                                "--updates", "6", "--threads", str(a.threads)]).strip().splitlines()[-1])
            s1 = cpu_time()
            t = json.loads(run([sys.executable, os.path.join(HERE, "torch_training.py"), "--model", model, "--actors", "4",
                                "--updates", "5", "--threads", str(a.threads)]).strip().splitlines()[-1])
            s2 = cpu_time()
            o["steal"], t["steal"] = steal_between(s0, s1), steal_between(s1, s2)
            results[model].append((o, t))
            print(f"round {rnd} {model}: ours {o['env_steps_per_s']:.0f} env steps/s | torch {t['env_steps_per_s']:.0f} | "
                  f"steal {o['steal']} / {t['steal']}", file=sys.stderr, flush=True)
    print(f"{a.rounds} rounds, {a.threads} threads, the quick preset, 4 actors; speed-up = ours / PyTorch env steps per "
          f"second, worst / median over rounds; quiet = both runs at most {a.max_steal:g} % steal\n")
    print("| model | env steps/s, ours / PyTorch | speed-up, all rounds | speed-up, quiet rounds | steal % |")
    print("|---|---|---|---|---|")
    for model, pairs in results.items():
        def text(ps):
            if not ps:
                return "none quiet"
            r = sorted(o["env_steps_per_s"] / t["env_steps_per_s"] for o, t in ps)
            return f"{r[0]:.1f}x / {statistics.median(r):.1f}x"
        o_med = statistics.median(o["env_steps_per_s"] for o, _ in pairs)
        t_med = statistics.median(t["env_steps_per_s"] for _, t in pairs)
        print(f"| {model} | {o_med:.0f} / {t_med:.0f} | {text(pairs)} | {text(quiet(pairs, a.max_steal))} | {steal_range(pairs)} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mmdegat", default=os.path.join(HERE, "..", "target", "release", "mmdegat"),
                    help="the mmdegat binary (default: target/release/mmdegat)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=30, help="timed reps per run (ten thirds of it at batch 1)")
    ap.add_argument("--max-steal", type=float, default=5.0, help="steal percent above which a round is not quiet")
    ap.add_argument("--training", action="store_true", help="compare training throughput instead")
    a = ap.parse_args()
    if not os.access(a.mmdegat, os.X_OK):
        sys.exit(f"compare.py: no mmdegat binary at {a.mmdegat} (run cargo build --release, or pass --mmdegat)")
    if a.rounds < 1 or a.reps < 1 or a.threads < 1:
        sys.exit("compare.py: --rounds, --reps and --threads must be at least 1")
    (training if a.training else cells)(a)


if __name__ == "__main__":
    main()
