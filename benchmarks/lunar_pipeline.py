"""Lunar Lander: the whole shared-control pipeline vs raw gymnasium stepping.

    python benchmarks/lunar_pipeline.py [--landers 35] [--epochs 3]

The pipeline is a training epoch of the Table II batch (operator, discretisation,
oracle, learner forward and update, gate, RL update), one lander per run; the
baseline steps the same number of gymnasium ``LunarLander-v3`` in a
``SyncVectorEnv`` with random actions, auto-resetting. Both are measured here, now.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import yaml

from tsc.domains.lunar import LunarScenario, LunarTrainer
from tsc.config import Schedule
from tsc.gates import gate_for
from tsc.runs import RunSpec

CONF = Path(__file__).resolve().parents[1] / "conf"

# Table II's columns (conf/experiment/table2.yaml), each with its YAML's defaults
COLUMNS = ["none", "random", "always", "always_test", "entropy", "util", "rl"]


def column_runs(landers: int) -> list[RunSpec]:
    """``landers`` runs, one Table II column after another."""
    runs = []
    for k in range(landers):
        option = yaml.safe_load((CONF / "heuristic" / f"{COLUMNS[k % len(COLUMNS)]}.yaml").read_text())
        option.pop("defaults")
        runs.append(RunSpec(k, gate_for(option["name"]).schema(**option)))
    return runs


def raw_gym(landers: int, steps: int) -> float:
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("LunarLander-v3") for _ in range(landers)])
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    for _ in range(steps):
        envs.step(rng.integers(0, 4, size=landers))
    seconds = time.perf_counter() - start
    envs.close()
    return landers * steps / seconds


def pipeline(landers: int, epochs: int) -> tuple[float, float]:
    runs = column_runs(landers)
    trainer = LunarTrainer(LunarScenario(), runs, Schedule(epochs=epochs))
    start = time.perf_counter()
    results = trainer.train()
    seconds = time.perf_counter() - start
    steps = sum(sum(r.train_steps_per_epoch) for r in results)
    return steps / seconds, steps / landers / epochs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--landers", type=int, default=35)
    parser.add_argument("--epochs", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    ours, mean_steps = pipeline(args.landers, args.epochs)
    base = raw_gym(args.landers, 600)
    print(f"landers: {args.landers}  (episodes of {mean_steps:.0f} steps on average)")
    print(f"pipeline lander-steps/s: {ours:,.0f}")
    print(f"raw gymnasium lander-steps/s: {base:,.0f}")
    print(f"pipeline / raw: {100 * ours / base:.0f} %")


if __name__ == "__main__":
    main()
