"""Ours against PyTorch, cell by cell, alternating: the table of the "Current figures" section of docs/PERFORMANCE.md.

What it is: a driver for the two benchmarks this directory pairs. For every round and every cell
(a model and a batch size) it runs `mmdegat bench` (src/cli/bench.rs) and then
`bench/torch_reference.py` on the same model, batch and threads, so both see the machine in the
same state. With --training it instead alternates `mmdegat bench --training --preset quick` and
`bench/torch_training.py` per model. Each pair of runs is printed on stderr and appended, as one
JSON line, to the --raw file; at the end a Markdown table goes to stdout. `--summarise FILE`
prints the table of an earlier raw file without running anything.

Why it alternates and what "quiet" means: on a shared virtual machine the speed changes by 2-4x
from minute to minute (docs/PERFORMANCE.md, "Current figures"), and not the same way for both programs. Running
the two sides back to back keeps each ratio inside one state of the machine, and two measures of
the machine itself say which state that was:
- steal: each run's share of CPU time that the hypervisor gave to other guests
  (`cpu_steal_pct`, from /proc/stat);
- GEMM scaling: in every round the MM-DEGAT batch-64 reference runs with --floor, which times
  PyTorch's 2048^3 GEMM on 1 thread and on the benchmark's threads. Near 2x on 2 threads means
  each thread had a core of its own; much less means the threads shared a core (with each other
  or with another guest), which slows PyTorch's spinning thread pool far more than ours.
A round is quiet when both runs of a cell stole at most --max-steal percent and its GEMM scaled
by at least --min-scaling (default 0.9 x threads). The "quiet" columns use only quiet rounds;
where no round was quiet they say so rather than fall back to the noisy ones. The criteria are
measures of the machine, taken before any ratio is seen, never of the ratios themselves.

The GEMM floor: the same --floor run counts the train step's GFLOP of products and convolutions;
over the GEMM's rate that is the least time the step's dense arithmetic could take. The table
gives our MM-DEGAT batch-64 train step over it.

Install:  pip install -r bench/requirements.txt
Run:      cargo build --release
          python bench/compare.py [--mmdegat target/release/mmdegat] [--rounds 3] [--threads 2]
                                  [--reps 30] [--max-steal 5] [--min-scaling 1.8] [--raw FILE]
                                  [--training]
          python bench/compare.py --summarise FILE [--max-steal 5] [--min-scaling 1.8]
          python bench/compare.py --check     (self-checks of the quiet criterion and the table's
                                              arithmetic; the standard library only)
"""
import argparse, json, os, statistics, subprocess, sys

HERE = os.path.dirname(os.path.abspath(__file__))
CELLS = [("mm-degat", 64), ("mm-degat", 15), ("mm-degat", 1), ("cnn-ppo", 64), ("degat-ppo", 64), ("gcn-ppo", 64)]
MODELS = ["mm-degat", "degat-ppo", "cnn-ppo", "gcn-ppo"]
FLOOR_CELL = ("mm-degat", 64)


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


def pct(steal):
    """A steal percentage for the progress lines."""
    return "n/a" if steal is None else f"{steal:.1f} %"


def ours_bench(binary, model, batch, threads, reps):
    """One `mmdegat bench` run: forward and train-step medians (ms) and its steal."""
    line = run([binary, "bench", "--model", model, "--batch", str(batch), "--threads", str(threads), "--reps", str(reps)])
    d = json.loads(line.strip().splitlines()[-1])
    return {"fwd": d["forward_ms"], "train": d["train_step_ms"], "steal": d.get("cpu_steal_pct")}


def parse_torch(text):
    """The reference's printed lines -> forward and train-step medians, steal and the floor fields."""
    toks = text.split()
    medians = [float(t.split("=", 1)[1]) for t in toks if t.startswith("median=")]
    kv = dict(t.split("=", 1) for t in toks if "=" in t and not t.startswith("median="))
    steal = kv.get("cpu_steal_pct")
    out = {"fwd": medians[0], "train": medians[1], "steal": None if steal in (None, "n/a") else float(steal)}
    for key in ("floor_ms", "gemm_gflops", "gemm_gflops_1_thread"):
        if key in kv:
            out[key] = float(kv[key])
    return out


def torch_ref(model, batch, threads, reps, floor):
    cmd = [sys.executable, os.path.join(HERE, "torch_reference.py"), "--model", model, "--batch", str(batch),
           "--threads", str(threads), "--reps", str(reps)] + (["--floor"] if floor else [])
    return parse_torch(run(cmd))


def gemm_probe(threads):
    """PyTorch's 2048^3 GEMM rate on `threads` threads and on 1 (GFLOP/s): the round's GEMM scaling."""
    out = parse_kv(run([sys.executable, os.path.join(HERE, "torch_reference.py"), "--gemm-only", "--threads", str(threads)]))
    return {"gemm_gflops": float(out["gemm_gflops"]), "gemm_gflops_1_thread": float(out["gemm_gflops_1_thread"])}


def parse_kv(text):
    """The key=value tokens of a printed line."""
    return dict(t.split("=", 1) for t in text.split() if "=" in t)


def record(raw, rec):
    """Appends one pair of runs to the raw file (so an interrupted comparison keeps what it measured)."""
    if raw:
        with open(raw, "a") as f:
            f.write(json.dumps(rec) + "\n")


def measure_cells(a):
    recs = []
    for rnd in range(1, a.rounds + 1):
        for model, batch in CELLS:
            reps = a.reps * 10 // 3 if batch == 1 else a.reps
            o = ours_bench(a.mmdegat, model, batch, a.threads, reps)
            t = torch_ref(model, batch, a.threads, reps, floor=(model, batch) == FLOOR_CELL)
            rec = {"kind": "cell", "round": rnd, "threads": a.threads, "model": model, "batch": batch, "ours": o, "torch": t}
            recs.append(rec)
            record(a.raw, rec)
            print(f"round {rnd} {model} b{batch}: ours fwd {o['fwd']:.3f} train {o['train']:.2f} steal {pct(o['steal'])} | "
                  f"torch fwd {t['fwd']:.2f} train {t['train']:.2f} steal {pct(t['steal'])}"
                  + (f" | floor {t['floor_ms']:.2f} ms, GEMM {t['gemm_gflops']:.0f} GFLOP/s "
                     f"({t['gemm_gflops_1_thread']:.0f} on 1 thread)" if "floor_ms" in t else ""),
                  file=sys.stderr, flush=True)
    return recs


def measure_training(a):
    recs = []
    for rnd in range(1, a.rounds + 1):
        gemm = gemm_probe(a.threads)
        print(f"round {rnd}: GEMM {gemm['gemm_gflops']:.0f} GFLOP/s ({gemm['gemm_gflops_1_thread']:.0f} on 1 thread)",
              file=sys.stderr, flush=True)
        for model in MODELS:
            s0 = cpu_time()
            o = json.loads(run([a.mmdegat, "bench", "--training", "--preset", "quick", "--model", model, "--actors", "4",
                                "--updates", "6", "--threads", str(a.threads)]).strip().splitlines()[-1])
            s1 = cpu_time()
            t = json.loads(run([sys.executable, os.path.join(HERE, "torch_training.py"), "--model", model, "--actors", "4",
                                "--updates", "5", "--threads", str(a.threads)]).strip().splitlines()[-1])
            s2 = cpu_time()
            o["steal"], t["steal"] = steal_between(s0, s1), steal_between(s1, s2)
            rec = {"kind": "training", "round": rnd, "threads": a.threads, "model": model, "ours": o, "torch": t, "gemm": gemm}
            recs.append(rec)
            record(a.raw, rec)
            print(f"round {rnd} {model}: ours {o['env_steps_per_s']:.0f} env steps/s | torch {t['env_steps_per_s']:.0f} | "
                  f"steal {pct(o['steal'])} / {pct(t['steal'])}", file=sys.stderr, flush=True)
    return recs


def is_quiet(rec, scaling, a):
    """Both runs at most --max-steal (unknown counts as quiet) and the round's GEMM scaling (where known) enough."""
    calm = all((rec[side]["steal"] or 0.0) <= a.max_steal for side in ("ours", "torch"))
    s = scaling.get(rec["round"])
    return calm and (s is None or s >= min_scaling(a, rec["threads"]))


def min_scaling(a, threads):
    """The least GEMM speed-up over 1 thread of a quiet round: --min-scaling, or 0.9 x threads."""
    return a.min_scaling if a.min_scaling is not None else 0.9 * threads


def ratios(recs, key, invert=False):
    """Sorted ours / torch ratios of `key` (torch / ours with invert, for rates)."""
    return sorted((r["torch"][key] / r["ours"][key]) if invert else (r["ours"][key] / r["torch"][key]) for r in recs)


def text(rs, fmt="{:.2f}x"):
    """'best / median / worst' of sorted ratios, or a note when there are none."""
    if not rs:
        return "none quiet"
    return f"{fmt.format(rs[0])} / {fmt.format(statistics.median(rs))} / {fmt.format(rs[-1])}"


def steal_range(recs):
    s = [r[side]["steal"] for r in recs for side in ("ours", "torch") if r[side]["steal"] is not None]
    return f"{min(s):.0f}-{max(s):.0f}" if s else "n/a"


def summarise(recs, a):
    if not recs:
        sys.exit("compare.py: no measurements to summarise")
    cells = [r for r in recs if r["kind"] == "cell"]
    train = [r for r in recs if r["kind"] == "training"]
    # The GEMM scaling of each round: from its floor cell, or from the training rounds' probe.
    scaling = {r["round"]: r["torch"]["gemm_gflops"] / r["torch"]["gemm_gflops_1_thread"]
               for r in cells if "gemm_gflops_1_thread" in r["torch"]}
    scaling_train = {r["round"]: r["gemm"]["gemm_gflops"] / r["gemm"]["gemm_gflops_1_thread"] for r in train if "gemm" in r}
    rounds = sorted({r["round"] for r in recs})
    print(f"{len(rounds)} rounds; milliseconds and env steps/s are medians of the quiet rounds; ratios are ours / PyTorch, "
          f"best / median / worst over rounds (speed-ups: worst / median / best); quiet = both runs at most "
          f"{a.max_steal:g} % steal and the round's GEMM at least {min_scaling(a, recs[0]['threads']):g}x its 1-thread rate\n")
    for name, sc in (("", scaling), ("training ", scaling_train)):
        if sc:
            print(f"GEMM scaling per {name}round: " + ", ".join(f"{k}: {v:.2f}x" for k, v in sorted(sc.items())) + "\n")
    if cells:
        print("| model | batch | forward ms, ours / PyTorch | train step ms, ours / PyTorch | train step ratio, quiet rounds "
              "| forward ratio, quiet rounds | train step ratio, all rounds | quiet rounds | steal % |")
        print("|---|---|---|---|---|---|---|---|---|")
        for model, batch in CELLS:
            rs = [r for r in cells if (r["model"], r["batch"]) == (model, batch)]
            if not rs:
                continue
            q = [r for r in rs if is_quiet(r, scaling, a)]
            ms = q or rs  # milliseconds: medians of the quiet rounds, or of all where none was quiet
            med = lambda side, key: statistics.median(r[side][key] for r in ms)
            print(f"| {model} | {batch} | {med('ours', 'fwd'):.3g} / {med('torch', 'fwd'):.3g} "
                  f"| {med('ours', 'train'):.3g} / {med('torch', 'train'):.3g} | {text(ratios(q, 'train'))} "
                  f"| {text(ratios(q, 'fwd'))} | {text(ratios(rs, 'train'))} | {len(q)} of {len(rs)} | {steal_range(rs)} |")
        fl = [r for r in cells if (r["model"], r["batch"]) == FLOOR_CELL and "floor_ms" in r["torch"]]
        if fl:
            over = lambda rs: sorted(r["ours"]["train"] / r["torch"]["floor_ms"] for r in rs)
            q = [r for r in fl if is_quiet(r, scaling, a)]
            g = [r["torch"]["gemm_gflops"] for r in fl]
            gq = [r["torch"]["gemm_gflops"] for r in q] or g
            print(f"\nMM-DEGAT batch-64 train step over the GEMM floor, best / median / worst: quiet rounds {text(over(q))}, "
                  f"all rounds {text(over(fl))}; GEMM {min(gq):.0f}-{max(gq):.0f} GFLOP/s on {fl[0]['threads']} threads "
                  f"in the quiet rounds ({min(g):.0f}-{max(g):.0f} in all)")
    if train:
        print("\n| model | env steps/s, ours / PyTorch | speed-up, quiet rounds | speed-up, all rounds | quiet rounds "
              "| steal % |")
        print("|---|---|---|---|---|---|")
        for model in MODELS:
            rs = [r for r in train if r["model"] == model]
            if not rs:
                continue
            q = [r for r in rs if is_quiet(r, scaling_train, a)]
            ms = q or rs
            o = statistics.median(r["ours"]["env_steps_per_s"] for r in ms)
            t = statistics.median(r["torch"]["env_steps_per_s"] for r in ms)
            inv = lambda rs: sorted(r["ours"]["env_steps_per_s"] / r["torch"]["env_steps_per_s"] for r in rs)
            print(f"| {model} | {o:.0f} / {t:.0f} | {text(inv(q), '{:.1f}x')} | {text(inv(rs), '{:.1f}x')} "
                  f"| {len(q)} of {len(rs)} | {steal_range(rs)} |")


def check():
    """Self-checks of the quiet criterion and the table arithmetic on made-up records (no torch,
    no binary needed): python bench/compare.py --check."""
    a = argparse.Namespace(max_steal=5.0, min_scaling=None)
    run = lambda steal_o, steal_t, rnd, ours=10.0, torch_ms=40.0: {
        "kind": "cell", "round": rnd, "threads": 2, "model": "mm-degat", "batch": 64,
        "ours": {"fwd": ours / 3, "train": ours, "steal": steal_o},
        "torch": {"fwd": torch_ms / 3, "train": torch_ms, "steal": steal_t}}
    scaling = {1: 1.95, 2: 1.5, 3: 2.0}
    assert is_quiet(run(0.0, 4.9, 1), scaling, a) and is_quiet(run(5.0, 5.0, 3), scaling, a), "at most 5 % is quiet"
    assert not is_quiet(run(5.1, 0.0, 1), scaling, a), "steal above the bound on our side"
    assert not is_quiet(run(0.0, 30.0, 1), scaling, a), "steal above the bound on PyTorch's side"
    assert not is_quiet(run(0.0, 0.0, 2), scaling, a), "a round whose GEMM scaled 1.5x on 2 threads"
    assert is_quiet(run(None, None, 4), scaling, a), "no steal figure and no probe count as quiet"
    assert min_scaling(a, 2) == 1.8 and min_scaling(a, 1) == 0.9
    assert min_scaling(argparse.Namespace(min_scaling=1.5), 2) == 1.5
    rs = [run(0, 0, 1, 10, 40), run(0, 0, 3, 12, 30), run(0, 0, 2, 5, 50)]
    assert ratios(rs, "train") == [0.1, 0.25, 0.4]
    assert text(ratios(rs, "train")) == "0.10x / 0.25x / 0.40x" and text([]) == "none quiet"
    assert steal_range([run(1.0, 3.0, 1), run(None, 7.4, 2)]) == "1-7"
    assert parse_torch("forward_ms median=1.50  train_step_ms median=4.25  cpu_steal_pct=n/a\n"
                       "floor train_step_gflop=4.394  gemm_gflops=200.0  floor_ms=21.97  gemm_gflops_1_thread=101.0") == {
        "fwd": 1.5, "train": 4.25, "steal": None, "floor_ms": 21.97, "gemm_gflops": 200.0, "gemm_gflops_1_thread": 101.0}
    assert steal_between((10, 1000), (60, 1200)) == 25.0 and steal_between((10, 1000), (10, 1000)) is None
    print("compare.py: all checks passed")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mmdegat", default=os.path.join(HERE, "..", "target", "release", "mmdegat"),
                    help="the mmdegat binary (default: target/release/mmdegat)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=30, help="timed reps per run (ten thirds of it at batch 1)")
    ap.add_argument("--max-steal", type=float, default=5.0, help="steal percent above which a round is not quiet")
    ap.add_argument("--min-scaling", type=float, default=None,
                    help="least GEMM speed-up over 1 thread for a quiet round (default 0.9 x threads)")
    ap.add_argument("--raw", help="append every pair of runs to this file as JSON lines")
    ap.add_argument("--summarise", metavar="FILE", help="print the table of an earlier --raw file and exit")
    ap.add_argument("--training", action="store_true", help="compare training throughput instead")
    ap.add_argument("--check", action="store_true", help="run the self-checks and exit")
    a = ap.parse_args()
    if a.check:
        check()
        return
    if a.summarise:
        try:
            with open(a.summarise) as f:
                recs = [json.loads(l) for l in f if l.strip()]
        except (OSError, ValueError) as e:
            sys.exit(f"compare.py: cannot read {a.summarise}: {e}")
        try:
            summarise(recs, a)
        except (KeyError, TypeError, ZeroDivisionError) as e:
            sys.exit(f"compare.py: {a.summarise} is not a compare.py --raw file ({type(e).__name__}: {e})")
        return
    if not os.access(a.mmdegat, os.X_OK):
        sys.exit(f"compare.py: no mmdegat binary at {a.mmdegat} (run cargo build --release, or pass --mmdegat)")
    if a.rounds < 1 or a.reps < 1 or a.threads < 1:
        sys.exit("compare.py: --rounds, --reps and --threads must be at least 1")
    summarise((measure_training if a.training else measure_cells)(a), a)


if __name__ == "__main__":
    main()
