"""Training throughput of the fused engine against today's Python engine, R runs batched.

    python benchmarks/training.py [--epochs 40] [--baseline-epochs 1] [--threads 1] [--plot FILE]

A run is one seed of Strategy with a mix of heuristics (none, random, always,
entropy, util, rl); run-steps/s counts one training step of one run. Each
measurement runs in a fresh subprocess (its peak RSS is its own): the fused engine
(``learner.engine=fused``, the default) over ``--epochs`` epochs of the paper's
schedule, and the baseline measured in the same run, ``learner.engine=forward``
(the previous default: the general TorchRL loop with forward sensitivities) over
``--baseline-epochs`` (its cost per step does not change across epochs). Fused
timings are the best of three.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time


def child(runs: int, epochs: int, engine: str, threads: int) -> None:
    from pathlib import Path

    import torch
    import yaml

    from tsc.domains.automata import AutomataTrainer
    from tsc.learners.iosti import IostiConfig as LearnerConfig
    from tsc.scenarios import parse_scenario
    from tsc.config import Schedule
    from tsc.gates import builtin_gates
    from tsc.runs import RunSpec

    torch.set_num_threads(threads)
    raw = yaml.safe_load((Path(__file__).resolve().parents[1] / "conf/scenario/strategy.yaml").read_text())
    raw.pop("defaults", None)
    scenario = parse_scenario(raw, "strategy")
    gates = [g.name for g in builtin_gates() if g.native]  # every gate the native loop runs, in turn
    specs = [RunSpec(k, gates[k % len(gates)]) for k in range(runs)]
    schedule = Schedule(epochs=epochs)
    trainer = AutomataTrainer(scenario, specs, schedule, LearnerConfig(engine=engine))
    start = time.perf_counter()
    trainer.train()
    seconds = time.perf_counter() - start
    steps = runs * epochs * sum(schedule.lengths())
    print(json.dumps({"seconds": seconds, "run_steps": steps,
                      "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))


def measure(runs: int, epochs: int, engine: str, threads: int) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", str(runs), "--epochs", str(epochs), "--engine", engine,
                          "--threads", str(threads)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=40)
    parser.add_argument("--baseline-epochs", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1, help="threads of the fused engine")
    parser.add_argument("--runs", type=int, nargs="*", default=[1, 5, 40, 240])
    parser.add_argument("--plot", default=None, help="also draw run-steps/s against R into this PNG")
    parser.add_argument("--child", type=int, default=None)
    parser.add_argument("--engine", default="fused")
    args = parser.parse_args()
    if args.child is not None:
        return child(args.child, args.epochs, args.engine, args.threads)
    print(f"{'R':>5} {'fused run-steps/s':>18} {'peak RSS MB':>12} {'forward run-steps/s':>20} {'peak RSS MB':>12} "
          f"{'ratio':>7}")
    rows = []
    for runs in args.runs:
        fused = min((measure(runs, args.epochs, "fused", args.threads) for _ in range(3)), key=lambda m: m["seconds"])
        base = measure(runs, args.baseline_epochs, "forward", 1)
        rate, base_rate = fused["run_steps"] / fused["seconds"], base["run_steps"] / base["seconds"]
        rows.append((runs, rate, base_rate))
        print(f"{runs:>5} {rate:>18,.0f} {fused['peak_rss_mb']:>12.0f} {base_rate:>20,.0f} {base['peak_rss_mb']:>12.0f} "
              f"{rate / base_rate:>6.0f}x")
    if args.plot:
        plot(rows, args.plot, args.threads)


def plot(rows: list[tuple[int, float, float]], path: str, threads: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    ax.plot([r[0] for r in rows], [r[1] for r in rows], "o-", label=f"fused engine ({threads} thread)")
    ax.plot([r[0] for r in rows], [r[2] for r in rows], "s--", label="forward engine (previous default)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("runs R in one process")
    ax.set_ylabel("training run-steps / s")
    ax.set_title("Training throughput (Strategy)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"plot: {path}")


if __name__ == "__main__":
    main()
