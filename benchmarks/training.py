"""Training throughput: R runs batched in one computation vs the same runs one after another.

    python benchmarks/training.py [--epochs 1] [--plot docs/performance_throughput.png]

Each measurement runs in a fresh subprocess (so its peak RSS is its own). A run is
one seed of Strategy with a mix of heuristics (none, random, always, entropy, util,
rl); run-steps/s counts one training step of one run. "One after another" trains
the same runs with R = 1 each; for R > 8 it is timed on the first 8 runs and
scaled by R / 8 (the per-run time is constant).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

HEURISTICS = ["none", "random", "always", "entropy", "util", "rl"]


def child(runs: int, epochs: int, offset: int = 0) -> None:
    import torch

    from tsc.scenarios import parse_scenario
    from tsc.domains.automata import AutomataTrainer
    from tsc.trainer import RunSpec, Schedule
    import yaml
    from pathlib import Path

    torch.set_num_threads(1)
    raw = yaml.safe_load((Path(__file__).resolve().parents[1] / "conf/scenario/strategy.yaml").read_text())
    raw.pop("defaults", None)
    scenario = parse_scenario(raw, "strategy")
    specs = [RunSpec(seed=offset + k, heuristic=HEURISTICS[(offset + k) % 6], beta=0.5) for k in range(runs)]
    schedule = Schedule(epochs=epochs)
    trainer = AutomataTrainer(scenario, specs, schedule)
    start = time.perf_counter()
    trainer.train()
    seconds = time.perf_counter() - start
    steps = runs * epochs * sum(schedule.lengths())
    print(json.dumps({"seconds": seconds, "run_steps": steps,
                      "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))


def measure(runs: int, epochs: int, offset: int = 0) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", str(runs), "--epochs", str(epochs), "--offset", str(offset)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=1)
    parser.add_argument("--plot", default=None)
    parser.add_argument("--child", type=int, default=None)
    parser.add_argument("--offset", type=int, default=0)
    args = parser.parse_args()
    if args.child is not None:
        return child(args.child, args.epochs, args.offset)
    rows = []
    print(f"{'R':>5} {'batched run-steps/s':>20} {'peak RSS MB':>12} {'one-by-one run-steps/s':>23} {'peak RSS MB':>12} {'ratio':>7}")
    for runs in (1, 5, 40, 240):
        batched = measure(runs, args.epochs)
        timed = min(runs, 8)
        singles = [measure(1, args.epochs, offset=k) for k in range(timed)]
        seq_seconds = sum(s["seconds"] for s in singles) * runs / timed
        seq_rate = batched["run_steps"] / seq_seconds
        rate = batched["run_steps"] / batched["seconds"]
        single_rss = max(s["peak_rss_mb"] for s in singles)
        rows.append({"R": runs, "batched": rate, "sequential": seq_rate, "rss": batched["peak_rss_mb"], "rss1": single_rss})
        print(f"{runs:>5} {rate:>20,.0f} {batched['peak_rss_mb']:>12.0f} {seq_rate:>23,.0f} {single_rss:>12.0f} {rate / seq_rate:>6.1f}x")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5.5, 3.6))
        ax.plot([r["R"] for r in rows], [r["batched"] for r in rows], "o-", label="batched (one process)")
        ax.plot([r["R"] for r in rows], [r["sequential"] for r in rows], "s--", label="one after another")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("runs R")
        ax.set_ylabel("training run-steps / s")
        ax.set_title("Training throughput (Strategy, 1 thread)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"plot: {args.plot}")


if __name__ == "__main__":
    main()
