"""This checkout against another install of tsc (an older commit), side by side.

    python benchmarks/versus_commit.py --baseline-python <other venv>/bin/python [--repeats 5] [--table1]

Times the same commands with both interpreters, alternating so that the machine's
noise falls on both alike (wall clock of whole processes, Python's start-up and
every import included), and prints the medians and their ratio:

- the default job, ``python -m tsc.train`` (the lock, the teacher, Always Train,
  5 seeds, the paper's schedule);
- start-up: the same with ``schedule.epochs=0`` and one test step;
- with ``--table1``: the Table I sweep, ``python -m tsc.train -m +experiment=table1``.

Make the baseline install with, e.g., ``git worktree add ../base <commit>`` and a
venv there (``pip install torch==2.13.0 && pip install -e ../base``). Each run writes
into a temporary folder; the script checks that both report the same numbers.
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

JOBS = {
    "default job": ["progress=false"],
    "start-up": ["progress=false", "schedule.epochs=0", "schedule.test_executions=1", "schedule.test_steps=1"],
}


def timed(python: str, args: list[str], cwd: Path) -> float:
    start = time.perf_counter()
    subprocess.run([python, "-m", "tsc.train", *args], check=True, capture_output=True, text=True, cwd=cwd)
    return time.perf_counter() - start


def numbers(folder: Path) -> list:
    return sorted(json.loads(p.read_text())["test/failure_pct_per_seed"] for p in folder.rglob("metrics.json"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-python", required=True, help="the interpreter of the other install")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--table1", action="store_true", help="also the Table I sweep (about 15 s a run)")
    args = parser.parse_args()
    pythons = {"this checkout": sys.executable, "baseline": args.baseline_python}
    jobs = dict(JOBS)
    if args.table1:
        jobs["Table I sweep"] = ["-m", "+experiment=table1"]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        seconds = {(job, who): [] for job in jobs for who in pythons}
        for k in range(args.repeats):
            for job, overrides in jobs.items():
                for who, python in pythons.items():
                    folder = tmp / f"{who}-{job}-{k}".replace(" ", "_")
                    where = "hydra.sweep.dir" if overrides[0] == "-m" else "hydra.run.dir"
                    seconds[job, who].append(timed(python, [*overrides, f"{where}={folder}"], tmp))
        for job in jobs:
            same = numbers(tmp / f"this_checkout-{job}-0".replace(" ", "_")) == numbers(
                tmp / f"baseline-{job}-0".replace(" ", "_"))
            ours, theirs = (statistics.median(seconds[job, who]) for who in pythons)
            print(f"{job}: this checkout {ours:.2f} s, baseline {theirs:.2f} s (medians of {args.repeats}); "
                  f"ratio {ours / theirs:.2f}; same numbers: {same}")


if __name__ == "__main__":
    main()
