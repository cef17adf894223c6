"""Closed-loop failure % and reward of simple fuel-system policies (no learning).

What a control could reach on Lunar Lander with the information it has, to read
Table II against: the operator alone (always inject), a control that copies the
operator's need of the step before (what the learner's input, last action and the
±1 failure sign, tells it), and controls that withhold a needed firing at random.

    python docs/results/lunar_reference_policies.py            # 50 episodes of 200 steps
"""

from __future__ import annotations

import argparse

from collections import Counter

import gymnasium as gym
import numpy as np
import torch
from gymnasium.envs.box2d.lunar_lander import heuristic

from tsc.envs.lunar import DiscretizeTransform

DISCRETIZE = DiscretizeTransform()  # the default bins
OPERATOR = "operator alone (always inject)"


def episode(policy, seed: int, rng: np.random.Generator, steps: int, visits: Counter | None = None):
    env = gym.make("LunarLander-v3")
    obs, _ = env.reset(seed=seed)
    total, failures, changes, last_need = 0.0, 0, 0, True
    for t in range(steps):
        if visits is not None:
            visits[int(DISCRETIZE._apply_transform(torch.as_tensor(obs[:6])))] += 1
        wanted = heuristic(env.unwrapped, obs)
        need = wanted != 0
        inject = policy(need, last_need, rng)
        failures += inject != need
        obs, reward, terminated, _, _ = env.step(wanted if inject else 0)  # the restriction protocol
        total += reward
        changes += t > 0 and need != last_need
        last_need = need
        if terminated:
            break
    env.close()
    return 100.0 * failures / (t + 1), total, 100.0 * changes / (t + 1)


def withholding(p: float):
    """Inject iff the operator fires, but withhold a needed firing with probability p."""
    return lambda need, last, rng: need and rng.random() >= p


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args()
    policies = {
        OPERATOR: lambda need, last, rng: True,
        "copy the operator's last need": lambda need, last, rng: last,
        **{f"withhold a needed firing, p={p}": withholding(p) for p in (0.05, 0.1, 0.2, 0.5)},
        "uniform random": lambda need, last, rng: bool(rng.random() < 0.5),
    }
    visits: Counter = Counter()  # control states of the operator's own flights
    print(f"{'policy':36s} {'failure %':>10s} {'reward':>16s} {'need changes %':>15s}")
    for name, policy in policies.items():
        rng = np.random.default_rng(0)
        counted = visits if name == OPERATOR else None
        fail, reward, change = np.array([episode(policy, 10_000 + k, rng, args.steps, counted)
                                         for k in range(args.episodes)]).T
        print(f"{name:36s} {fail.mean():10.1f} {reward.mean():8.1f} ± {reward.std():5.1f} {change.mean():15.1f}")
    top2 = sum(n for _, n in visits.most_common(2)) / sum(visits.values())
    print(f"\noperator alone: {len(visits)} distinct control states at the default bins; the 2 most visited "
          f"hold {100 * top2:.1f} % of steps")


if __name__ == "__main__":
    main()
