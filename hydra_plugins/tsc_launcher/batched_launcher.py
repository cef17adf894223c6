"""``hydra/launcher=tsc_batched``: a sweep's jobs trained side by side in batches.

Jobs that share a learner and schedule, and differ only in use case (automata over
one action alphabet), seeds, oracle and heuristic settings, become one batched
computation, split into ``n_jobs`` batches (default: one per core). The batches run
in local worker processes (``executor: local``, started while the jobs' configs are
composed), or as submitit jobs (``executor: submitit_local`` or ``slurm``: one
cluster job per batch). Every job still gets its own Hydra folder and
``metrics.json``, identical to what the job computes alone. Jobs whose
``metrics.json`` is already complete are skipped (unless ``force=true``), a folder
holding another job's results or written by another process is refused, and a job
that fails (bad config) or a batch that fails (a lost cluster job) fails alone.

``hydra/sweeper=tsc_batched`` is Hydra's basic sweeper without its pre-pass that
composes every job once more before launching: this launcher composes and checks
each job itself. Its ``grids`` add sweeps together instead of crossing them: each
named grid (a mapping like ``params``) is crossed with ``params`` and the command
line, and the sweep runs the jobs of every grid (``+experiment=tradeoff``: each
gate with its own knob's values).
"""


import logging
import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper, BasicSweeperConf
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.utils import JobReturn, configure_log, filter_overrides, run_job, setup_globals
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig, OmegaConf, open_dict, read_write

log = logging.getLogger(__name__)

EXECUTORS = ("local", "submitit_local", "slurm")


@dataclass
class SubmititConf:
    """Where and how submitit runs the batches (``executor: submitit_local|slurm``)."""

    folder: str = "${hydra.sweep.dir}/.submitit/%j"  # submitit's logs and pickles, a folder per cluster job
    timeout_min: int = 60  # a batch's time limit, in minutes
    cpus_per_task: int = 1  # the fused loop's threads per batch
    mem_gb: int = 4  # a batch's memory
    partition: Optional[str] = None  # SLURM
    array_parallelism: int = 64  # SLURM: batches running at once
    additional_parameters: Dict[str, Any] = field(default_factory=dict)  # SLURM: e.g. {account: ...}


@dataclass
class BatchedLauncherConf:
    _target_: str = "hydra_plugins.tsc_launcher.batched_launcher.BatchedLauncher"
    # batches; -1: one per core. Groups of compatible jobs are split until there is
    # a batch for each.
    n_jobs: int = -1
    executor: str = "local"  # local | submitit_local | slurm
    submitit: SubmititConf = field(default_factory=SubmititConf)  # with executor submitit_local or slurm


class BatchedSweeper(BasicSweeper):
    def __init__(self, max_batch_size: Optional[int], params: Optional[Dict[str, str]] = None,
                 grids: Optional[Dict[str, Dict[str, str]]] = None) -> None:
        super().__init__(max_batch_size, params)
        self.grids = grids or {}
        self.arguments: list[str] = []

    def validate_batch_is_legal(self, batch: Sequence[Sequence[str]]) -> None:
        """Skipped: the batched launcher composes and checks every job (a bad job fails alone)."""

    def sweep(self, arguments: list[str]) -> Any:
        self.arguments = list(arguments)  # the command line's, which win over a grid's
        return super().sweep(arguments)

    def split_arguments(self, overrides: list, max_batch_size: Optional[int]) -> list[list[list[str]]]:
        """Without grids, Hydra's cartesian product; with grids, the jobs of every grid,
        each crossed with ``params`` and the command line (a key set in several places:
        the command line's value, then the grid's, then ``params``'), each job once."""
        if not self.grids:
            return BasicSweeper.split_arguments(overrides, max_batch_size)
        parser = OverridesParser.create(config_loader=self.hydra_context.config_loader)
        params, command_line = parser.parse_overrides(self._parse_config()), parser.parse_overrides(self.arguments)
        jobs, seen = [], set()
        for grid in self.grids.values():
            mine = parser.parse_overrides([f"{key}={value}" for key, value in grid.items()])
            for job in BasicSweeper.split_arguments([*params, *mine, *command_line], None)[0]:
                if tuple(sorted(job)) not in seen:
                    seen.add(tuple(sorted(job)))
                    jobs.append(job)
        return [jobs] if max_batch_size is None else list(self.split_overrides_to_chunks(jobs, max_batch_size))


@dataclass
class BatchedSweeperConf(BasicSweeperConf):
    """Hydra's basic sweeper, with ``grids``. ``max_batch_size`` (Hydra's): jobs
    launched at a time (null: all); ``params`` (Hydra's): the sweep, a value list per
    key, crossed with the command line's."""

    _target_: str = "hydra_plugins.tsc_launcher.batched_launcher.BatchedSweeper"
    # named sweeps whose jobs are added together, each crossed with params and the command line
    grids: Dict[str, Any] = field(default_factory=dict)


ConfigStore.instance().store(group="hydra/launcher", name="tsc_batched", node=BatchedLauncherConf, provider="tsc")
ConfigStore.instance().store(group="hydra/sweeper", name="tsc_batched", node=BatchedSweeperConf, provider="tsc")


def _warm() -> None:
    """A worker's imports, done while the launcher composes the jobs."""
    import tsc.experiment  # noqa: F401
    import tsc.engines.fused  # noqa: F401


def _run_group(cfgs: list, progress: Any) -> Any:
    from tsc.experiment import run_batch

    try:
        return run_batch(cfgs, progress=progress)
    except Exception as err:  # noqa: BLE001 - reported per job below
        return err


def _halves(group: list, work) -> list[list]:
    """A group's jobs in two halves of about equal work, each in the group's order."""
    halves = ([], [])
    for job in sorted(group, key=lambda j: work([j]), reverse=True):  # the heavier job to the lighter half
        min(halves, key=lambda h: work(h) if h else 0).append(job)
    return [sorted(h, key=group.index) for h in halves]


def _makespan(groups: list[list], workers: int, work) -> float:
    """The busiest worker's work when the batches start largest first on ``workers``."""
    loads = [0.0] * workers
    for g in sorted(groups, key=work, reverse=True):
        loads[loads.index(min(loads))] += work(g)
    return max(loads)


def _split(groups: list[list], workers: int, work=len) -> list[list]:
    """Split groups (``work``: of a group) into halves of about equal work while there
    are fewer batches than workers, or while a split shortens the busiest worker's
    share: fewer, larger batches amortise the per-step cost; balanced ones keep every
    worker busy to the end. Largest first, the order the pool starts them in."""
    groups = sorted(groups, key=work, reverse=True)
    while True:
        splittable = [i for i, g in enumerate(groups) if len(g) > 1]
        if not splittable:
            return groups
        if len(groups) < workers:
            i = splittable[0]
            groups = sorted(groups[:i] + groups[i + 1:] + _halves(groups[i], work), key=work, reverse=True)
            continue
        now = _makespan(groups, workers, work)
        for i in splittable:
            candidate = groups[:i] + groups[i + 1:] + _halves(groups[i], work)
            if _makespan(candidate, workers, work) < now:
                groups = sorted(candidate, key=work, reverse=True)
                break
        else:
            return groups


class _LocalPool:
    """Worker processes (loky), started at once so their imports overlap the
    composition of the jobs' configs."""

    def __init__(self, workers: int):
        from joblib.externals.loky import get_reusable_executor

        self.executor = get_reusable_executor(max_workers=workers)
        self.warming = [self.executor.submit(_warm) for _ in range(workers)]

    def run(self, tasks: list[list]) -> list:
        if len(tasks) == 1:
            return [_run_group(tasks[0], True)]
        futures = [self.executor.submit(_run_group, t, "lines") for t in tasks]
        return [f.result() for f in futures]


class _SubmititPool:
    """One submitit job per batch (locally, or on SLURM)."""

    def __init__(self, kind: str, conf: DictConfig):
        import submitit

        cluster = "local" if kind == "submitit_local" else "slurm"
        self.executor = submitit.AutoExecutor(folder=str(conf.folder), cluster=cluster)
        params = {"timeout_min": conf.timeout_min, "cpus_per_task": conf.cpus_per_task, "mem_gb": conf.mem_gb,
                  "name": "tsc_batch"}
        if cluster == "slurm":
            params.update(slurm_partition=conf.partition, slurm_array_parallelism=conf.array_parallelism,
                          slurm_additional_parameters=OmegaConf.to_container(conf.additional_parameters))
        self.executor.update_parameters(**params)

    def run(self, tasks: list[list]) -> list:
        jobs = self.executor.map_array(_run_group, tasks, ["lines"] * len(tasks))
        log.info(f"submitted {len(jobs)} batches: {', '.join(str(j.job_id) for j in jobs)}")
        results = []
        for job in jobs:
            try:
                results.append(job.result())
            except Exception as err:  # noqa: BLE001 - a lost batch fails its jobs alone
                results.append(err)
        return results


class BatchedLauncher(Launcher):
    def __init__(self, n_jobs: int = -1, executor: str = "local", submitit: Optional[DictConfig] = None) -> None:
        super().__init__()
        if executor not in EXECUTORS:
            raise ValueError(f"hydra.launcher.executor='{executor}' is unknown; choose one of {list(EXECUTORS)}")
        self.n_jobs = n_jobs
        self.executor = executor
        self.submitit = submitit

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        self.config = config
        self.hydra_context = hydra_context
        self.task_function = task_function

    def _task_config(self, overrides: Sequence[str], idx: int) -> DictConfig:
        sweep_config = self.hydra_context.config_loader.load_sweep_config(self.config, list(overrides))
        with open_dict(sweep_config):
            sweep_config.hydra.job.id = idx
            sweep_config.hydra.job.num = idx
        return sweep_config

    def _pool(self, workers: int):
        if self.executor == "local":
            return _LocalPool(workers)
        return _SubmititPool(self.executor, self.submitit)

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        from tsc.experiment import (batch_key, claim_folder, finish, objective_of, say, scenario_of, to_config, validate,
                                    work_of)

        setup_globals()
        configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        Path(str(self.config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
        workers = self.n_jobs if self.n_jobs > 0 else (os.cpu_count() or 1)
        log.info(f"Launching {len(job_overrides)} jobs as batches (on {workers} workers, {self.executor})")
        pool = self._pool(min(workers, len(job_overrides)))

        sweep_configs, outcomes, groups = [], {}, defaultdict(list)
        for i, overrides in enumerate(job_overrides):
            idx = initial_job_idx + i
            log.info(f"\t#{idx} : {' '.join(filter_overrides(overrides))}")
            sweep_config = self._task_config(overrides, idx)
            sweep_configs.append(sweep_config)
            HydraConfig.instance().set_config(sweep_config)
            output_dir = Path(str(sweep_config.hydra.sweep.dir)) / str(sweep_config.hydra.sweep.subdir)
            task_cfg = sweep_config.copy()
            with read_write(task_cfg), open_dict(task_cfg):
                del task_cfg["hydra"]
            try:
                cfg = to_config(task_cfg)
                validate(cfg)
                scenario_of(cfg)
                done = claim_folder(cfg, output_dir)  # this job's results, another job's refused
                cfg.output_dir = str(output_dir)  # where its logger writes, from the worker that trains it
            except ValueError as err:  # ConfigError, ScenarioError: this job fails alone
                outcomes[i] = err
                continue
            if done is not None:
                outcomes[i] = ("skipped", done)
                continue
            groups[batch_key(cfg)].append((i, cfg))

        steps = {i: work_of(cfg) for group in groups.values() for i, cfg in group}  # once per job: _split sums them often
        group_list = _split(list(groups.values()), workers, lambda g: sum(steps[i] for i, _ in g)) if groups else []
        results = pool.run([[cfg for _, cfg in group] for group in group_list]) if group_list else []
        for group, result in zip(group_list, results):
            for k, (i, cfg) in enumerate(group):
                outcomes[i] = result if isinstance(result, BaseException) else ("computed", cfg, result[k])

        returns, errors = [], []
        for i, sweep_config in enumerate(sweep_configs):
            outcome = outcomes[i]

            def task(_cfg: DictConfig, outcome=outcome) -> float:
                if isinstance(outcome, BaseException):
                    raise outcome
                if outcome[0] == "skipped":
                    say(f"[tsc] skipping {HydraConfig.get().runtime.output_dir}: metrics.json is complete")
                    return objective_of(_cfg.objective, outcome[1])
                _, cfg, metrics = outcome
                return objective_of(cfg.objective, finish(cfg, metrics, HydraConfig.get().runtime.output_dir))

            try:
                returns.append(run_job(hydra_context=self.hydra_context, task_function=task, config=sweep_config,
                                       job_dir_key="hydra.sweep.dir", job_subdir_key="hydra.sweep.subdir"))
            except OSError as err:  # its folder cannot be made: the other jobs still write theirs
                log.error(f"job #{initial_job_idx + i} could not write its results: {err}")
                errors.append(err)
            configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        if errors:
            raise errors[0]
        return returns
