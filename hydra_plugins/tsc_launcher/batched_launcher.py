"""``hydra/launcher=tsc_batched``: a sweep's jobs trained side by side in one batch.

Jobs that share a learner and schedule, and differ only in use case (automata over
one action alphabet), seeds, oracle and heuristic settings, become one batched
computation, split into one batch per process (``n_jobs``, default: one per core).
Every job still gets its own Hydra folder and ``metrics.json``, identical to what the job computes alone. Jobs whose
``metrics.json`` is already complete are skipped (unless ``force=true``), and a job
that fails (bad config) fails alone.
"""


import logging
import os
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, configure_log, filter_overrides, run_job, setup_globals
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig, open_dict, read_write

log = logging.getLogger(__name__)


@dataclass
class BatchedLauncherConf:
    _target_: str = "hydra_plugins.tsc_launcher.batched_launcher.BatchedLauncher"
    # processes running batches in parallel; -1: one per core. Groups of compatible
    # jobs are split until every process has a batch.
    n_jobs: int = -1


ConfigStore.instance().store(group="hydra/launcher", name="tsc_batched", node=BatchedLauncherConf, provider="tsc")


def _run_group(cfgs: list, progress: bool) -> Any:
    from tsc.experiment import run_batch

    try:
        return run_batch(cfgs, progress=progress)
    except Exception as err:  # noqa: BLE001 - reported per job below
        return err


def _split(groups: list[list], workers: int) -> list[list]:
    """Split the largest groups (by jobs) until there is a batch for every worker:
    fewer, larger batches amortise the per-step cost; one per worker keeps all busy."""
    groups = sorted(groups, key=len, reverse=True)
    while len(groups) < workers and len(groups[0]) > 1:
        largest = groups.pop(0)
        half = (len(largest) + 1) // 2
        groups = sorted(groups + [largest[:half], largest[half:]], key=len, reverse=True)
    return groups


class BatchedLauncher(Launcher):
    def __init__(self, n_jobs: int = -1) -> None:
        super().__init__()
        self.n_jobs = n_jobs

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

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        from tsc.experiment import batch_key, completed_metrics, finish, scenario_of, to_config, validate

        setup_globals()
        configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        Path(str(self.config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
        log.info(f"Launching {len(job_overrides)} jobs as batches ({self.n_jobs} processes)")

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
            except ValueError as err:  # ConfigError, ScenarioError: this job fails alone
                outcomes[i] = err
                continue
            done = None if cfg.force else completed_metrics(output_dir)
            if done is not None:
                outcomes[i] = ("skipped", done)
                continue
            groups[batch_key(cfg)].append((i, cfg))

        workers = self.n_jobs if self.n_jobs > 0 else (os.cpu_count() or 1)
        group_list = _split(list(groups.values()), workers)
        tasks = [[cfg for _, cfg in group] for group in group_list]
        n_jobs = min(len(tasks), workers)
        if n_jobs > 1 and len(tasks) > 1:
            from joblib import Parallel, delayed

            results = Parallel(n_jobs=min(n_jobs, len(tasks)))(delayed(_run_group)(t, "lines") for t in tasks)
        else:
            results = [_run_group(t, True) for t in tasks]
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
                    print(f"[tsc] skipping {HydraConfig.get().runtime.output_dir}: metrics.json is complete")
                    return outcome[1]["test/failure_pct"]
                _, cfg, metrics = outcome
                return finish(cfg, metrics, HydraConfig.get().runtime.output_dir)["test/failure_pct"]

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
