"""Wall time and peak memory of a whole paper sweep, through the real command line.

    python benchmarks/sweeps.py table1 [--out outputs/bench_table1]
    python benchmarks/sweeps.py table2
    python benchmarks/sweeps.py table1_50

Runs ``python -m tsc.train -m +experiment=<name>`` (default schedule, 5 seeds) and
samples the resident memory of its whole process tree every 0.1 s; prints the wall
seconds, the peak total RSS and the number of jobs that wrote metrics.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment", choices=["table1", "table1_50", "table2", "figure3"])
    parser.add_argument("--out", default=None)
    parser.add_argument("overrides", nargs="*", help="extra overrides passed to tsc.train")
    args = parser.parse_args()
    out = Path(args.out or f"outputs/bench_{args.experiment}_{time.strftime('%Y%m%d-%H%M%S')}")
    cmd = [sys.executable, "-m", "tsc.train", "-m", f"+experiment={args.experiment}", f"hydra.sweep.dir={out}",
           *args.overrides]
    print(" ".join(cmd[1:]))
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    peak = 0
    while proc.poll() is None:
        peak = max(peak, tree_rss(proc.pid))
        time.sleep(0.1)
    wall = time.perf_counter() - start
    stderr = proc.stderr.read()
    jobs = len(list(out.glob("*/metrics.json")))
    if proc.returncode != 0:
        print(stderr[-3000:])
    print(f"experiment: {args.experiment}  jobs with metrics: {jobs}  exit: {proc.returncode}")
    print(f"wall seconds: {wall:.1f}")
    print(f"peak RSS of the process tree: {peak / 2**30:.2f} GiB")
    print(f"sweep folder: {out}")


if __name__ == "__main__":
    main()
