"""``hydra/launcher=tsc_batched``: a sweep's tsc trainings trained side by side in batches.

Jobs that share a learner and schedule, and differ only in use case (automata over
one action alphabet), seeds, oracle and heuristic settings, become one batched
computation, split into ``n_jobs`` batches (default: one per core). The batches run
in local worker processes (``executor: local``, forked at launch: they compose the
jobs' configs with the launcher, then train), or as submitit jobs (``executor:
submitit_local`` or ``slurm``: one cluster job per batch). Every job still gets its
own Hydra folder, ``.hydra/`` files and ``metrics.json``, identical to what Hydra and
the job alone would write (the configs are composed as ``_jobs`` explains). Jobs
whose ``metrics.json`` is already complete are skipped (unless ``force=true``), a
folder holding another job's results or written by another process is refused, a
job that fails (bad config) fails alone, and a batch whose process is lost (killed,
out of memory, a lost cluster job) loses its own jobs only: each batch writes its
jobs as soon as it has trained them.

Any other task function (an app that is not tsc's training) runs one job at a time,
as Hydra's basic launcher runs it.
"""

# (no ``from __future__ import annotations``: Hydra's plugin scan runs this module outside
# sys.modules, where dataclasses cannot read string annotations)
import logging
import os
import time
from collections import defaultdict
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

from hydra._internal.core_plugins.basic_launcher import BasicLauncher
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, configure_log, filter_overrides, setup_globals
from hydra.experimental.callback import Callback
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig

from hydra_plugins.tsc_launcher import _jobs, _run
from hydra_plugins.tsc_launcher._jobs import Job, Planner
from hydra_plugins.tsc_launcher._pool import ForkPool, SubmititPool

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


ConfigStore.instance().store(group="hydra/launcher", name="tsc_batched", node=BatchedLauncherConf, provider="tsc")


def is_training(task_function: Optional[TaskFunction]) -> bool:
    """Whether a task function is tsc's training (``tsc.train``), whose jobs are batched."""
    return bool(getattr(task_function, "tsc_training", False))


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _train_config(task: DictConfig, choices: dict):
    from tsc.experiment import to_config

    return to_config(task, scenario_file=choices.get("scenario"))


def _has_job_hooks(callbacks) -> bool:
    """Whether a configured callback acts on each job (then each job is composed whole,
    for its hooks)."""
    from tsc.preflight import Preflight  # its job hook writes .hydra/, as the launcher does for each job

    return any(type(c).on_job_start is not Callback.on_job_start or type(c).on_job_end is not Callback.on_job_end
               for c in getattr(callbacks, "callbacks", []) if not isinstance(c, Preflight))


_planner: Optional[Planner] = None  # the launching planner, inherited by the forked workers


def _compose(overrides: list[str], idx: int):
    return _jobs.composed(_planner, overrides, idx)


class BatchedLauncher(Launcher):
    def __init__(self, n_jobs: int = -1, executor: str = "local", submitit: Optional[DictConfig] = None) -> None:
        super().__init__()
        self.n_jobs = n_jobs
        self.executor = executor
        self.submitit = submitit

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        self.config = config
        self.hydra_context = hydra_context
        self.task_function = task_function

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        if not is_training(self.task_function):
            basic = BasicLauncher()
            basic.setup(hydra_context=self.hydra_context, task_function=self.task_function, config=self.config)
            return basic.launch(job_overrides, initial_job_idx)
        setup_globals()
        configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        start = time.perf_counter()
        workers = self._workers(len(job_overrides))
        log.info(f"Launching {len(job_overrides)} jobs as batches (on {workers} workers, {self.executor})")
        jobs = [Job(initial_job_idx + i, list(o)) for i, o in enumerate(job_overrides)]
        for job in jobs:
            log.info(f"\t#{job.idx} : {' '.join(filter_overrides(job.overrides))}")
        self._check_scenario_files(jobs)
        global _planner
        _planner = Planner(self.hydra_context.config_loader, self.config, _train_config,
                           derive=not _has_job_hooks(self.hydra_context.callbacks))
        pool = ForkPool(workers) if self.executor == "local" else SubmititPool(self.executor, self.submitit)
        previous = HydraConfig.instance().cfg
        try:
            outcomes, batches = self._prepare(jobs, pool, workers)
            log.info(f"{len(jobs)} jobs composed and checked in {time.perf_counter() - start:.2f} s: "
                     f"{len(batches)} batches")
            tasks = [(_run.train, (self._batch(batch, len(batches)),)) for batch in batches]
            for batch, result in zip(batches, pool.map(tasks, started=lambda k, pid: _started(batches, k, pid))):
                for k, job in enumerate(batch):
                    outcomes[job.idx] = result if isinstance(result, BaseException) else result[k]
        except BaseException:
            pool.terminate()
            raise
        finally:
            HydraConfig.instance().cfg = previous
        pool.close()
        return [_run.job_return(_planner.bases[job.base] if job.error is None else None, job, outcomes[job.idx])
                for job in jobs]

    def _prepare(self, jobs: list[Job], pool, workers: int) -> tuple[dict[int, Any], list[list[Job]]]:
        """The jobs composed, checked and claimed: the outcomes of those that will not
        train, and the batches of the others."""
        if isinstance(pool, ForkPool):  # the workers compose the bases and probes, then train
            _planner.compose_many = lambda overrides: pool.map([(_compose, (o, jobs[0].idx)) for o in overrides])
        _planner.plan(jobs)
        outcomes = self._claim(jobs)
        steps = {job.idx: _steps(job) for job in jobs if job.idx not in outcomes}  # once each: _split weighs often
        batches = _split(_groups([job for job in jobs if job.idx in steps]), workers,
                         lambda batch: sum(steps[job.idx] for job in batch))
        return outcomes, batches

    def _workers(self, n: int) -> int:
        from tsc.core import ConfigError

        if self.executor not in EXECUTORS:
            raise ConfigError(f"hydra.launcher.executor='{self.executor}' is unknown; choose one of {list(EXECUTORS)}")
        if self.n_jobs == 0 or self.n_jobs < -1:
            raise ConfigError(f"hydra.launcher.n_jobs={self.n_jobs}: give the number of batches to run at once "
                              "(>= 1), or -1 for one per core")
        workers = _cores() if self.n_jobs == -1 else self.n_jobs
        if self.executor == "local" and workers > _cores():
            log.warning(f"hydra.launcher.n_jobs={self.n_jobs}: this machine has {_cores()} cores; "
                        f"running {_cores()} workers")
            workers = _cores()
        return max(1, min(workers, n))

    def _check_scenario_files(self, jobs: list[Job]) -> None:
        """The scenario files the jobs name, read safely before Hydra reads them (equal
        keys, an alias bomb): a job whose file is refused fails alone. Swept values
        (``scenario=glob(du*)``) are known only here."""
        from tsc.scenarios import ScenarioError, check_scenario_file

        folders = [s.path for s in self.config.hydra.runtime.config_sources if s.schema == "file"]
        checked: dict[str, Optional[Exception]] = {}  # scenario name -> why its file is refused (None: it is not)
        for job in jobs:
            for line in job.overrides:
                key, _, name = line.partition("=")
                if key.lstrip("+") != "scenario":
                    continue
                if name not in checked:
                    path = next((p for p in (Path(f, "scenario", f"{name}.yaml") for f in folders) if p.is_file()), None)
                    try:
                        checked[name] = check_scenario_file(path) if path is not None else None
                    except ScenarioError as err:
                        checked[name] = err
                job.error = job.error or checked[name]

    def _claim(self, jobs: list[Job]) -> dict[int, Any]:
        """Each job checked and its folder claimed: the outcomes of those that will not
        train (refused, or skipped: their metrics.json is complete)."""
        from tsc.core import ConfigError
        from tsc.experiment import claim_folder, say, scenario_of, validate
        from tsc.oracles import oracle_for

        outcomes: dict[int, Any] = {}
        for job in jobs:
            if job.error is None:
                base = _planner.bases[job.base]
                HydraConfig.instance().cfg = base.set_job(job)  # the scenario file a message names
                try:
                    validate(job.cfg)
                    scenario_of(job.cfg)
                    if oracle_for(job.cfg.oracle.name).person:
                        raise ConfigError(f"oracle={job.cfg.oracle.name}: a person answers one job at a time, in its "
                                          "own folder: run it with hydra/launcher=basic, not in a batch")
                    done = claim_folder(job.cfg, job.output_dir)  # this job's results, another job's refused
                    job.cfg = replace(job.cfg, output_dir=str(job.output_dir))  # where its logger writes
                except ValueError as err:  # ConfigError, ScenarioError: this job fails alone
                    job.error = err
                else:
                    if done is not None:
                        def skip(done=done) -> float:
                            say(f"[tsc] skipping {job.output_dir}: metrics.json is complete")
                            return _run.value_of(job.cfg, done)

                        outcomes[job.idx] = _run.write(base, job, skip)
            if job.error is not None:
                log.error(f"[tsc] job #{job.idx} fails: {one_line(job.error)}")
                outcomes[job.idx] = job.error
        return outcomes

    def _batch(self, jobs: list[Job], count: int) -> _run.Batch:
        callbacks = self.hydra_context.callbacks if _has_job_hooks(self.hydra_context.callbacks) else None
        progress = jobs[0].cfg.progress and ("lines" if count > 1 else True)  # a batch takes its first job's
        return _run.Batch(jobs, {job.base: _planner.bases[job.base] for job in jobs}, progress, callbacks)


def one_line(err: BaseException) -> str:
    """An error's message on one line (Hydra's span several)."""
    return " ".join(str(err).split()) or type(err).__name__


def _groups(jobs: list[Job]) -> list[list[Job]]:
    """The jobs that can train side by side, together (tsc's ``batch_key``)."""
    from tsc.experiment import batch_key

    groups: dict[str, list[Job]] = defaultdict(list)
    for job in jobs:
        groups[batch_key(job.cfg)].append(job)
    return list(groups.values())


def _steps(job: Job) -> int:
    from tsc.experiment import work_of

    return work_of(job.cfg)


def _started(batches: list[list[Job]], k: int, pid: int) -> None:
    jobs = batches[k]
    log.info(f"\tbatch {k + 1}/{len(batches)}: {len(jobs)} jobs (#{', #'.join(str(j.idx) for j in jobs)}), "
             f"{sum(j.cfg.num_seeds for j in jobs)} runs, on worker {pid}")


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


