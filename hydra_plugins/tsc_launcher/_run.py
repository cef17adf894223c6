"""A batch of tsc trainings, run in a worker: trained side by side, then each job
written as Hydra's ``run_job`` writes a job (its folder, ``.hydra/``, the job's log
file, the working folder, the environment, the callbacks), with the files its plan
renders (``_jobs``). A batch writes its jobs as soon as it has trained them, so a
worker lost later takes no finished job with it."""

from __future__ import annotations

import copy
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, JobRuntime, JobStatus, configure_log, env_override
from omegaconf import OmegaConf, open_dict, read_write

from hydra_plugins.tsc_launcher._jobs import Base, Job


@dataclass
class Batch:
    jobs: list[Job]
    bases: dict[int, Base]
    progress: Any  # run_batch's: True (a bar), "lines" or False
    callbacks: Any = None  # Hydra's callbacks, where they have job hooks (then the bases hold whole configs)


@dataclass
class Done:
    value: Any
    working_dir: str
    task_name: str


def value_of(cfg, metrics: dict) -> Any:
    """What the task function returns for a job: its ``objective`` metric(s) (``tsc.train``'s)."""
    from tsc.experiment import objective_of

    return objective_of(cfg.objective, metrics)


def train(batch: Batch) -> list:
    """Each job's :class:`Done` or exception, in order."""
    from tsc.experiment import run_batch

    first = batch.bases[batch.jobs[0].base].root.hydra
    logging.getLogger().handlers.clear()  # progress lines plain, as any worker's (a job's own go through its logging)
    try:
        with env_override(first.job.env_set):
            results = run_batch([job.cfg for job in batch.jobs], progress=batch.progress)
    except Exception as err:  # noqa: BLE001 - the batch's jobs fail together (a diverged seed, ...)
        return [err] * len(batch.jobs)
    return [write(batch.bases[job.base], job, lambda job=job, metrics=metrics: _finish(job, metrics), batch.callbacks)
            for job, metrics in zip(batch.jobs, results)]


def _finish(job: Job, metrics: dict) -> float:
    from tsc.experiment import completed_metrics, finish

    finish(job.cfg, metrics, job.output_dir)
    if completed_metrics(Path(job.output_dir)) is None:
        raise RuntimeError(f"{job.output_dir}/metrics.json was not written")
    return value_of(job.cfg, metrics)


def write(base: Base, job: Job, task: Callable[[], Any], callbacks: Optional[Any] = None) -> Any:
    """What ``run_job`` does for a job around ``task()``: its :class:`Done`, or the
    exception raised."""
    root = base.set_job(job)
    hydra = root.hydra
    out = Path(job.output_dir)
    cwd = os.getcwd()
    try:
        out.mkdir(parents=True, exist_ok=True)
        # Hydra's files: where Hydra puts them, or where tsc's preflight does (output_subdir: null)
        _write_files(out / str(hydra.output_subdir or ".hydra"), base.files(job))
        HydraConfig.instance().cfg = root
        configure_log(hydra.job_logging, hydra.verbose)
        if hydra.job.chdir:
            os.chdir(out)
        with env_override(hydra.job.env_set):
            if callbacks is not None:
                callbacks.on_job_start(config=base.config, task_function=task)
            try:
                done = Done(task(), os.getcwd(), JobRuntime.instance().get("name"))
            except Exception as err:  # noqa: BLE001 - the job's own failure
                done = err
        if callbacks is not None:
            callbacks.on_job_end(config=base.config, job_return=job_return(base, job, done))
        return done
    except OSError as err:  # its folder cannot be written: the other jobs still write theirs
        return OSError(f"could not write its results into {out}: {err.strerror or err}")
    finally:
        os.chdir(cwd)
        configure_log(hydra.hydra_logging, hydra.verbose)


def _write_files(folder: Path, files: dict[str, str]) -> None:
    """Each file whole, never through a link (:mod:`tsc.files`)."""
    from tsc.files import make_folder, write_all

    folder = make_folder(folder)
    write_all({folder / name: text for name, text in files.items()})


def job_return(base: Optional[Base], job: Job, outcome: Any) -> JobReturn:
    """Hydra's record of a job; its configs only where the job was composed whole
    (where callbacks read them), not for the derived jobs."""
    ret = JobReturn(overrides=list(job.task_overrides or job.overrides))
    if isinstance(outcome, Done):
        ret.status, ret.return_value = JobStatus.COMPLETED, outcome.value
        ret.working_dir, ret.task_name = outcome.working_dir, outcome.task_name
    else:
        ret.status, ret.return_value = JobStatus.FAILED, outcome
    if base is not None and base.config is not None:
        ret.cfg = copy.deepcopy(base.config)
        with read_write(ret.cfg), open_dict(ret.cfg):
            del ret.cfg["hydra"]
        ret.hydra_cfg = OmegaConf.masked_copy(base.config, "hydra")
    return ret
