"""Lunar Lander: the whole shared-control pipeline vs raw gymnasium stepping.

    python benchmarks/lunar_pipeline.py [--landers 35] [--epochs 5]

The pipeline is training epochs of the Table II batch (operator, discretisation,
oracle, learner forward and update, gate, RL update), one lander per run; the
baseline steps the same number of gymnasium ``LunarLander-v3`` in a
``SyncVectorEnv`` with random actions, auto-resetting. The two take turns: after
each training epoch, raw gymnasium steps as many lander-steps as that epoch took,
so a busy machine slows both alike. Both are timed in wall-clock and in this
process's CPU seconds (which other processes on the machine disturb less); the
figures are medians over the epochs, the first (which builds the loop) left out.
The last line digests the trained numbers, to compare commits.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import yaml

from tsc.config import Schedule
from tsc.domains.lunar import LunarScenario, LunarTrainer
from tsc.gates import gate_for
from tsc.runs import RunSpec

CONF = Path(__file__).resolve().parents[1] / "conf"

# Table II's columns (conf/experiment/table2.yaml), each with its YAML's defaults
COLUMNS = ["none", "random", "always", "always_test", "entropy", "util", "rl"]
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def column_runs(landers: int) -> list[RunSpec]:
    """``landers`` runs, one Table II column after another."""
    runs = []
    for k in range(landers):
        option = yaml.safe_load((CONF / "heuristic" / f"{COLUMNS[k % len(COLUMNS)]}.yaml").read_text())
        option.pop("defaults")
        runs.append(RunSpec(k, gate_for(option["name"]).schema(**option)))
    return runs


def clocks() -> dict[str, float]:
    return {name: clock() for name, clock in CLOCKS.items()}


def since(start: dict[str, float]) -> dict[str, float]:
    return {name: clock() - start[name] for name, clock in CLOCKS.items()}


class RawGym:
    """``landers`` gymnasium landers in a ``SyncVectorEnv``, random actions."""

    def __init__(self, landers: int):
        self.envs = gym.vector.SyncVectorEnv([lambda: gym.make("LunarLander-v3") for _ in range(landers)])
        self.envs.reset(seed=0)
        self.rng = np.random.default_rng(0)
        self.landers = landers

    def seconds(self, lander_steps: int) -> dict[str, float]:
        actions = [self.rng.integers(0, 4, size=self.landers) for _ in range(max(1, lander_steps // self.landers))]
        start = clocks()
        for action in actions:
            self.envs.step(action)
        return since(start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--landers", type=int, default=35)
    parser.add_argument("--epochs", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    runs = column_runs(args.landers)
    trainer = LunarTrainer(LunarScenario(), runs, Schedule(epochs=args.epochs))
    raw = RawGym(args.landers)
    measured = []  # per epoch: lander-steps, the pipeline's seconds, raw gymnasium's seconds

    def after_epoch(epoch: int) -> None:
        steps = int(sum(r.train_steps_per_epoch[epoch] for r in trainer.train_results))
        measured.append((steps, since(started), raw.seconds(steps)))
        started.update(clocks())

    started = clocks()
    results = trainer.train(progress=after_epoch)
    kept = measured[1:] or measured
    print(f"landers: {args.landers}, epochs timed: {len(kept)} (episodes of "
          f"{statistics.mean(s for s, _, _ in kept) / args.landers:.0f} steps on average)")
    for clock in CLOCKS:
        ours = statistics.median(s / p[clock] for s, p, _ in kept)
        base = statistics.median((s // args.landers * args.landers) / r[clock] for s, _, r in kept)
        ratio = statistics.median((s / p[clock]) / ((s // args.landers * args.landers) / r[clock]) for s, p, r in kept)
        print(f"{clock:>4}: pipeline {ours:,.0f} lander-steps/s, raw gymnasium {base:,.0f}, "
              f"pipeline / raw {100 * ratio:.0f} %")
    numbers = [(r.train_failure_pct_per_epoch, r.train_queries_per_epoch, r.train_steps_per_epoch) for r in results]
    print(f"trained numbers digest: {hashlib.sha256(json.dumps(numbers).encode()).hexdigest()[:16]}")


if __name__ == "__main__":
    main()
