"""Wall time, launch phase and peak memory of a whole paper sweep, through the real command line.

    python benchmarks/sweeps.py table1 [--baseline-python <other venv>/bin/python] [--repeats 3]
    python benchmarks/sweeps.py table2
    python benchmarks/sweeps.py table1_50

Runs ``python -m tsc.train -m +experiment=<name>`` (default schedule, 5 seeds) in a
temporary folder, samples the resident memory of its whole process tree (every 0.05 s until
the jobs are claimed, then every 0.5 s),
and prints per run:

- start-up: from the command to the launcher's ``Launching N jobs`` line;
- launch phase: from that line until every job's folder is claimed (its ``.tsc.lock``
  made: each job composed and checked), just before the batches start training;
- the total wall time, the peak total RSS and the number of jobs that wrote metrics.

With ``--baseline-python`` (another install of tsc, an older commit: see
``benchmarks/versus_commit.py``) the same sweep runs with both interpreters in turns,
``--repeats`` times each, so that the machine's load falls on both alike; it prints
the medians and their ratio, checks that both give the same per-seed numbers, and
prints the load average before and after (2 cores shared with other work move these
figures a lot: compare ratios from one run, not figures from different runs).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

PAGE = os.sysconf("SC_PAGE_SIZE")


def tree_rss(root: int) -> int:
    """Resident bytes of ``root`` and all its descendants (from /proc)."""
    children: dict[int, list[int]] = {}
    rss: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            with open(f"/proc/{entry}/statm") as fh:
                rss[int(entry)] = int(fh.read().split()[1]) * PAGE
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(entry))
    total, stack = 0, [root]
    while stack:
        pid = stack.pop()
        total += rss.get(pid, 0)
        stack.extend(children.get(pid, []))
    return total


def load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def run(python: str, experiment: str, out: Path, cwd: Path, overrides: list[str]) -> dict:
    """One sweep: its start-up, launch phase, wall, peak RSS and jobs."""
    cmd = [python, "-m", "tsc.train", "-m", f"+experiment={experiment}", f"hydra.sweep.dir={out}", *overrides]
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    launching, lines = [], []

    def read() -> None:
        for line in proc.stdout:
            lines.append(line)
            if not launching and "] Launching " in line:
                launching.append(time.perf_counter())
                jobs.append(int(line.split("] Launching ")[1].split()[0]))

    jobs: list[int] = []
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    peak, claimed = 0, None
    while proc.poll() is None:
        peak = max(peak, tree_rss(proc.pid))
        if claimed is None and jobs and len(list(out.glob("*/.tsc.lock"))) >= jobs[0]:
            claimed = time.perf_counter()
        # every 0.05 s until the launch phase ends, then every 0.5 s: reading /proc often
        # takes a share of 2 cores that the batches would notice (the RSS is steady while they train)
        time.sleep(0.05 if claimed is None else 0.5)
    wall = time.perf_counter() - start
    reader.join()
    if proc.returncode != 0:
        print("".join(lines[-30:]))
    return {"start-up": launching[0] - start if launching else float("nan"),
            "launch phase": claimed - launching[0] if launching and claimed else float("nan"),
            "total wall": wall, "peak RSS GiB": peak / 2**30, "jobs": len(list(out.glob("*/metrics.json"))),
            "exit": proc.returncode}


def numbers(folder: Path) -> dict:
    return {p.parent.name: json.loads(p.read_text())["test/failure_pct_per_seed"] for p in folder.glob("*/metrics.json")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment", choices=["table1", "table1_50", "table2", "figure3"])
    parser.add_argument("--baseline-python", default=None, help="the interpreter of another install (an older commit)")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("overrides", nargs="*", help="extra overrides passed to tsc.train")
    args = parser.parse_args()
    pythons = {"this checkout": sys.executable}
    if args.baseline_python:
        pythons["baseline"] = args.baseline_python
    print(f"python -m tsc.train -m +experiment={args.experiment} {' '.join(args.overrides)}  "
          f"({os.cpu_count()} cores; load average {load()} before)")
    results: dict[str, list[dict]] = {who: [] for who in pythons}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)  # the commands run here: a checkout's own tsc/ in the working folder would shadow an install
        for k in range(args.repeats):
            for who, python in pythons.items():
                out = tmp / f"{who.replace(' ', '_')}-{k}"
                results[who].append(run(python, args.experiment, out, tmp, args.overrides))
                r = results[who][-1]
                print(f"  {who}, run {k + 1}: " + ", ".join(f"{key} {value:.2f}" if isinstance(value, float)
                                                           else f"{key} {value}" for key, value in r.items()))
        same = len({json.dumps(numbers(tmp / f"{who.replace(' ', '_')}-0"), sort_keys=True) for who in pythons}) == 1
    keys = ["start-up", "launch phase", "total wall", "peak RSS GiB"]
    print(f"{'medians of ' + str(args.repeats):<22}" + "".join(f"{key:>15}" for key in keys) + f"{'jobs':>7}")
    medians = {who: {key: statistics.median(r[key] for r in rs) for key in keys} for who, rs in results.items()}
    for who, m in medians.items():
        print(f"{who:<22}" + "".join(f"{m[key]:>15.2f}" for key in keys) + f"{results[who][0]['jobs']:>7}")
    if "baseline" in medians:
        print(f"{'ratio':<22}" + "".join(f"{medians['this checkout'][k] / medians['baseline'][k]:>14.2f}x" for k in keys))
        print(f"same per-seed numbers: {same}")
    print(f"load average {load()} after")


if __name__ == "__main__":
    main()
