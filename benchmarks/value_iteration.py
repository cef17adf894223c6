"""The teacher's value iteration on a large random automaton: torch against native.

    python benchmarks/value_iteration.py [--states 2000] [--seed 0] [--threads N]

The control and the black box have ``--states`` states each (2000: 4,000,000 joint
states) and three actions; each state enables a random non-empty set of actions, each
to a random state (as ``tests/test_oracles.py`` builds them). It times
``tsc.oracles.teacher_values`` twice in this process, on the native sweeps
(``tsc/csrc/fused.cpp``) and on the torch path (the reference, used when the native
module is not built), checks they give the same values bit for bit, and prints both
times and the ratio. Progress lines (every ``PROGRESS_EVERY`` seconds) go to stderr.
It imports the tsc of the checkout it is in (build its native module first:
``python setup.py build_ext --inplace``).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this checkout's tsc (and its native module), not another one installed

from tsc import native, oracles  # noqa: E402
from tsc.scenarios import SharedAutomata, random_automata  # noqa: E402


def timed(scenario: SharedAutomata, use_native: bool) -> tuple[float, float, torch.Tensor]:
    """``teacher_values`` on one path: wall-clock seconds, CPU seconds (all threads), the values."""
    available = native.available
    native.available = lambda: use_native and available()
    try:
        start, cpu = time.perf_counter(), time.process_time()
        q = oracles.teacher_values(scenario)
        return time.perf_counter() - start, time.process_time() - cpu, q
    finally:
        native.available = available


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=2000, help="states of each automaton")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="torch's and the native sweeps' threads")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.threads:
        torch.set_num_threads(args.threads)
    if not native.available():
        raise SystemExit(f"the native module of {ROOT} is not built: python setup.py build_ext --inplace")
    scenario = random_automata(args.states, args.states, seed=args.seed)
    n = args.states
    print(f"value iteration over {n} x {n} = {n * n:,} joint states, 3 actions, gamma 0.9, tol 1e-10, "
          f"{torch.get_num_threads()} threads, torch CPU capability {torch.backends.cpu.get_cpu_capability()}")
    native_s, native_cpu, q_native = timed(scenario, True)
    print(f"native: {native_s:.2f} s (CPU {native_cpu:.2f} s)", flush=True)
    torch_s, torch_cpu, q_torch = timed(scenario, False)
    print(f"torch:  {torch_s:.2f} s (CPU {torch_cpu:.2f} s)", flush=True)
    same = torch.equal(q_native, q_torch)
    finite = q_torch > float("-inf")
    tables = (torch.equal(oracles._best(q_native), oracles._best(q_torch))
              and torch.equal(oracles._worst(q_native), oracles._worst(q_torch)))
    print(f"same values bit for bit: {same} (largest difference "
          f"{(q_native[finite] - q_torch[finite]).abs().max().item():.1e}); "
          f"same teacher and adversary tables: {tables}")
    print(f"torch / native: {torch_s / native_s:.1f}x (CPU time: {torch_cpu / native_cpu:.1f}x)")


if __name__ == "__main__":
    main()
