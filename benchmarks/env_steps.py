"""Automata env steps/s at N = 1, 1e2, 1e4, 1e5 copies vs a plain-Python dict loop.

    python benchmarks/env_steps.py [--seconds 2]

The baseline implements the same agreement-protocol step with dicts
and ``random``, one environment at a time; both run in this process, now.
"""

from __future__ import annotations

import argparse
import random
import time
from pathlib import Path

import torch
import yaml

from tsc.envs import SharedAutomataEnv
from tsc.scenarios import parse_scenario

ROOT = Path(__file__).resolve().parents[1]


def load(name="strategy"):
    raw = yaml.safe_load((ROOT / "conf" / "scenario" / f"{name}.yaml").read_text())
    raw.pop("defaults", None)
    return parse_scenario(raw, name)


def python_steps(scenario, n: int, seconds: float) -> float:
    ctl, bb = scenario.control.transitions, scenario.black_box.transitions
    states = [[scenario.control.initial, scenario.black_box.initial, None] for _ in range(n)]
    rng = random.Random(0)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for state in states:
            c, e, _ = state
            a = "a"  # the same fixed policy in both: exercises all three step cases
            if a in ctl[c] and a in bb[e]:  # 1: both move
                state[0], state[1], state[2] = ctl[c][a], bb[e][a], a
            elif a in ctl[c]:  # 2: the black box moves by its own uniform choice
                state[1], state[2] = bb[e][rng.choice(list(bb[e]))], a
            else:  # 3: the control records one of its own actions; the black box executes a if it can
                state[2] = rng.choice(list(ctl[c]))
                state[1] = bb[e][a] if a in bb[e] else bb[e][rng.choice(list(bb[e]))]
        steps += n
    return steps / (time.perf_counter() - start)


def torch_steps(scenario, n: int, seconds: float) -> float:
    env = SharedAutomataEnv(scenario, batch_size=n)
    td = env.reset()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        td["action"] = torch.zeros(n, dtype=torch.long)  # always "a", as in the baseline
        td = env.step(td)["next"]
        steps += n
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    scenario = load()
    print(f"{'N':>8} {'tsc env steps/s':>18} {'python dict steps/s':>20} {'ratio':>8}")
    for n in (1, 100, 10_000, 100_000):
        ours = torch_steps(scenario, n, args.seconds)
        base = python_steps(scenario, n, args.seconds)
        print(f"{n:>8} {ours:>18,.0f} {base:>20,.0f} {ours / base:>7.1f}x")


if __name__ == "__main__":
    main()
