"""Why the RL gate does not rescue a stuck seed on the Combination lock (RL Train+Test).

    python docs/results/rl_gate_trace.py [--seeds 100 119] [--out docs/results]

Trains Combination lock / teacher / rl with queries at test (the paper's "RL
Train+Test") for each seed, and records, per epoch, the gate's Q-values at the
control states g0, g1, g2 (where the letters a, b, a are decided) and how often it
queried there in training; then tests each seed and counts the queries per state.
Prints a table per seed (stuck = test failure above 50 %) and writes
``rl_gate_lock.png``: Q(g, query) - Q(g, learned) over training, stuck seeds in red.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
import yaml

from tsc.domains.automata import AutomataTrainer
from tsc.scenarios import parse_scenario
from tsc.runs import RunSpec

ROOT = Path(__file__).resolve().parents[2]
DECISIONS = ("g0", "g1", "g2")


def lock():
    raw = yaml.safe_load((ROOT / "conf/scenario/combination_lock.yaml").read_text())
    raw.pop("defaults", None)
    return parse_scenario(raw, "combination_lock")


def trace(seeds: list[int]):
    scenario = lock()
    states = [scenario.control.states.index(g) for g in DECISIONS]
    trainer = AutomataTrainer(scenario, [RunSpec(seed=s, heuristic="rl", at_test=True) for s in seeds])
    n = len(seeds)
    queried = torch.zeros(trainer.schedule.epochs, n, len(states))
    visits = torch.zeros_like(queried)
    epoch = [0]

    def count(into_q, into_v, td):
        control = td["control_state"].view(n, -1)
        query = td["gate", "query"].view(n, -1)
        for k, g in enumerate(states):
            at = control == g
            into_v[:, k] += at.sum(-1)
            into_q[:, k] += (at & query).sum(-1)

    q_values = []

    def after_epoch(e):
        q_values.append(trainer.gate_state["rl"]["q_table"][:, :, states].clone())  # [seed, {learned, query}, state]
        epoch[0] = e + 1

    # the general loop, to see every step (its numbers equal the fused loop's)
    trainer.train(progress=after_epoch,
                  on_step=lambda td: count(queried[min(epoch[0], len(queried) - 1)], visits[min(epoch[0], len(queried) - 1)], td))
    test_q, test_v = torch.zeros(n, len(states)), torch.zeros(n, len(states))
    results = trainer.test(on_step=lambda td: count(test_q, test_v, td))
    return results, torch.stack(q_values), queried, visits, test_q, test_v


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs=2, default=[100, 119], metavar=("FIRST", "LAST"))
    parser.add_argument("--out", type=Path, default=ROOT / "docs/results")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = list(range(args.seeds[0], args.seeds[1] + 1))
    results, q, queried, visits, test_q, test_v = trace(seeds)
    print(f"{'seed':>5} {'test fail %':>11} | final Q(g, learned) / Q(g, query) at " + ", ".join(DECISIONS)
          + " | training query rate at g0 g1 g2 (last 10 epochs) | test query rate at g0 g1 g2")
    last = slice(-10, None)
    for i, seed in enumerate(seeds):
        finals = "  ".join(f"{q[-1, i, 0, k]:7.1f}/{q[-1, i, 1, k]:7.1f}" for k in range(len(DECISIONS)))
        train_rate = queried[last, i].sum(0) / visits[last, i].sum(0).clamp(min=1)
        test_rate = test_q[i] / test_v[i].clamp(min=1)
        stuck = results[i].test_failure_pct > 50
        print(f"{seed:>5} {results[i].test_failure_pct:>10.2f}{'*' if stuck else ' '} | {finals} | "
              + " ".join(f"{v:.2f}" for v in train_rate.tolist()) + " | "
              + " ".join(f"{v:.2f}" for v in test_rate.tolist()))
    print("* stuck (failure above 50 %)")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(DECISIONS), figsize=(4.2 * len(DECISIONS), 3.3), sharey=True)
    for k, (ax, g) in enumerate(zip(axes, DECISIONS)):
        for i in range(len(seeds)):
            stuck = results[i].test_failure_pct > 50
            ax.plot(range(1, len(q) + 1), (q[:, i, 1, k] - q[:, i, 0, k]).tolist(), color="tab:red" if stuck else
                    "tab:blue", alpha=0.8 if stuck else 0.35, lw=1.5 if stuck else 1)
        ax.axhline(0, color="grey", lw=0.6)
        ax.set_title(f"at {g}")
        ax.set_xlabel("training epoch")
    axes[0].set_ylabel("Q(query) - Q(learned)")
    fig.suptitle("RL gate on the Combination lock (teacher): red = seeds stuck at test, blue = the others")
    fig.tight_layout()
    path = args.out / "rl_gate_lock.png"
    fig.savefig(path, dpi=110)
    print(f"plot: {path}")


if __name__ == "__main__":
    main()
