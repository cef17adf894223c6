"""Decisions per second of the gymnasium domains' copies, in one process and split over
worker processes (``env_workers``), side by side in one run, with the ratios; on
highway, with tsc's fast traffic (``scenario.fast_traffic=true``, the default) and
with highway-env untouched (``false``), and the ratio of the two.

A decision is one copy's step of the restriction protocol: the black box's wish (and,
on highway, the teacher's verdict on it), the control's choice (here: allow every wish)
and the simulator's step; every copy steps every step (a finished episode starts
another). Start-up (building the copies; the first parallel env also starts the
forkserver, which imports tsc and the simulator once) is timed apart. Every variant
is measured in turns, ``--repeats`` times, and the medians printed, with the machine's
load average and a control: a pure-Python loop split over as many processes, against
one process (what the cores free of other work can give). Last, the schedule the
learned lane-change control needs (``+experiment=highway_learned``): its decisions,
training and test, at most (an episode ends at a crash), and the wall time they take
at the measured rates in one process and on ``--workers`` cores.

    python benchmarks/env_throughput.py                    # highway (if installed) and Lunar, 10 copies, 2 workers
    python benchmarks/env_throughput.py --copies 5 --workers 2 --domains highway
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import time
from functools import partial

import torch


def domains(names: list[str]) -> dict:
    """name -> (make(copies, workers), the allowing action, an episode's steps)."""
    from tsc.envs.lunar import INJECT, LunarSharedEnv

    out = {}
    if "highway" in names and importlib.util.find_spec("highway_env") is not None:
        from tsc.envs.highway import ALLOW

        for name, fast in (("highway", True), ("untouched", False)):  # scenario.fast_traffic
            out[name] = (partial(highway, fast=fast), ALLOW, 30)
    if "lunar" in names:
        out["lunar"] = (lambda n, w: LunarSharedEnv(n, max_steps=200, workers=w), INJECT, 200)
    return out


def highway(copies: int, workers: int, fast: bool):
    from tsc.envs.highway import HighwaySharedEnv

    return HighwaySharedEnv(copies, max_steps=30, workers=workers, fast_traffic=fast)


def busy(n: int) -> int:
    total = 0
    for i in range(n):
        total += i * i
    return total


def control(workers: int, n: int = 3_000_000) -> float:
    """How much faster ``workers`` processes run ``workers`` busy loops than one process does."""
    import multiprocessing

    with multiprocessing.get_context("forkserver").Pool(workers) as pool:
        pool.map(busy, [1] * workers)  # started
        start = time.perf_counter()
        pool.map(busy, [n] * workers)
        split = time.perf_counter() - start
    start = time.perf_counter()
    busy(n * workers)
    return (time.perf_counter() - start) / split


def cpu_seconds(env) -> float:
    """CPU time so far of this process and of the env's worker processes (Linux's /proc)."""
    total = time.process_time()
    for process in getattr(env.copies, "processes", []):
        with open(f"/proc/{process.pid}/stat") as stat:
            fields = stat.read().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime
    return total


def measure(make, allow: int, copies: int, workers: int, steps: int) -> tuple[float, float, float]:
    """(decisions per second, CPU milliseconds per decision, seconds to build the copies)."""
    start = time.perf_counter()
    env = make(copies, workers)
    built = time.perf_counter() - start
    try:
        env.set_episode_seeds(list(range(copies)))
        seen = env.start()
        control = torch.full((copies,), allow, dtype=torch.long)
        taken = torch.zeros(copies, dtype=torch.long)
        start, cpu = time.perf_counter(), cpu_seconds(env)
        for _ in range(steps):
            taken += 1
            seen = env.advance(control, seen, taken)
        decisions = copies * steps
        return decisions / (time.perf_counter() - start), 1e3 * (cpu_seconds(env) - cpu) / decisions, built
    finally:
        env.close()


def preset_decisions(preset: str = "highway_learned") -> dict[str, int]:
    """Each column's decisions, all seeds, training and test (at most), of a preset
    whose columns are the ``+<preset>`` config group (composed as the sweep does)."""
    from hydra import compose, initialize_config_dir

    from tsc.config import config_dir
    from tsc.configstore import register_configs
    from tsc.experiment import to_config, work_of

    register_configs()
    with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
        sweep = compose(config_name="config", overrides=[f"+experiment={preset}"], return_hydra_config=True)
        columns = str(sweep.hydra.sweeper.params[f"+{preset}"]).split(",")
        return {c: work_of(to_config(compose(config_name="config", overrides=[f"+{preset}={c}", f"+experiment={preset}"])))
                for c in columns}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--copies", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--domains", nargs="+", default=["highway", "lunar"])
    parser.add_argument("--steps", type=int, default=None, help="steps per measure (default: one episode's)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"{args.copies} copies, median of {args.repeats}; decisions/s, CPU ms per decision (all processes), "
          f"start-up; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"{'domain':9} {'1 process':>27} {f'{args.workers} workers':>27} {'ratio':>6}")
    variants = domains(args.domains)
    runs = {name: {1: [], args.workers: []} for name in variants}
    for _ in range(args.repeats):  # every variant in turns
        for name, (make, allow, episode) in variants.items():
            for workers, measured in runs[name].items():
                measured.append(measure(make, allow, args.copies, workers, args.steps or episode))
    first = next(iter(runs.values()))[args.workers][0][2] if runs else 0.0
    rates = {}
    for name, measured in runs.items():
        (alone, cpu_alone, built_alone), (split, cpu_split, built_split) = (
            [statistics.median(column) for column in zip(*m)] for m in measured.values())
        rates[name] = alone, split, cpu_alone
        print(f"{name:9} {alone:8,.0f} {cpu_alone:7.2f} ms {built_alone:5.1f} s "
              f"{split:8,.0f} {cpu_split:7.2f} ms {built_split:5.1f} s {split / alone:5.2f}x", flush=True)
    print(f"the first parallel start-up (the forkserver's imports) {first:.1f} s; "
          f"load average at the end {os.getloadavg()[0]:.1f}")
    print(f"control: a Python loop in {args.workers} processes runs {control(args.workers):.2f}x as fast as in one")
    if "highway" in rates:
        (fast, fast_split, fast_cpu), (plain, plain_split, plain_cpu) = rates["highway"], rates["untouched"]
        print(f"fast traffic (scenario.fast_traffic=true) against highway-env untouched: {fast / plain:.2f}x the "
              f"decisions/s in 1 process, {fast_split / plain_split:.2f}x on {args.workers} workers, "
              f"{plain_cpu / fast_cpu:.2f}x less CPU per decision")
        columns = preset_decisions()
        total = sum(columns.values())
        print(f"the schedule the learned control needs (+experiment=highway_learned): {total:,} decisions at most "
              f"({', '.join(f'{c} {n:,}' for c, n in columns.items())}):")
        for name in ("highway", "untouched"):
            alone = rates[name][0]
            print(f"  {name}: {total / alone / 60:.1f} min at {alone:,.0f} decisions/s in one process, "
                  f"{total / alone / 60 / args.workers:.1f} min on {args.workers} free cores (a batch per core)")


if __name__ == "__main__":
    main()
