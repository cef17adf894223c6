"""The README's main command, ``python -m tsc.train``, end to end, against today's engine.

    python benchmarks/default_job.py [--repeats 3]

Times, as whole commands in fresh processes (wall clock, including Python's
start-up and every import):

- the default job: the Combination lock, the teacher, Always Train, 5 seeds, the
  paper's schedule, training and test (median of ``--repeats``);
- start-up: the same command with ``schedule.epochs=0`` and one test step;
- the baseline, measured once in the same run: the default job with
  ``learner.engine=forward`` (the previous default engine).

Each run writes into a temporary folder; the script checks that both engines
report the same test failure.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run(folder: Path, *overrides: str) -> tuple[float, dict]:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "tsc.train", f"hydra.run.dir={folder}", "progress=false", *overrides],
                   check=True, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    return seconds, json.loads((folder / "metrics.json").read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        default = [run(tmp / f"default{i}") for i in range(args.repeats)]
        startup = [run(tmp / f"startup{i}", "schedule.epochs=0", "schedule.test_executions=1", "schedule.test_steps=1")[0]
                   for i in range(args.repeats)]
        base_seconds, base_metrics = run(tmp / "forward", "learner.engine=forward")
    seconds = statistics.median(s for s, _ in default)
    metrics = default[0][1]
    same = metrics["test/failure_pct_per_seed"] == base_metrics["test/failure_pct_per_seed"]
    print("python -m tsc.train (lock, teacher, Always Train, 5 seeds, training + test)")
    print(f"  fused engine (default): {seconds:.2f} s wall (median of {args.repeats}; "
          f"training {metrics['time/train_seconds']:.2f} s)")
    print(f"  start-up (epochs=0, one test step): {statistics.median(startup):.2f} s wall")
    print(f"  learner.engine=forward: {base_seconds:.2f} s wall (training {base_metrics['time/train_seconds']:.2f} s)")
    print(f"  ratio: {base_seconds / seconds:.1f}x; test failure {metrics['test/failure_pct']:.2f} % in both: {same}")


if __name__ == "__main__":
    main()
