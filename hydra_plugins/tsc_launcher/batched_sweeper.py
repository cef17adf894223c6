"""``hydra/sweeper=tsc_batched``: Hydra's basic sweeper, with grids, and one line for a
sweep's outcome (tsc's default sweeper, whatever the launcher).

Its ``grids`` add sweeps together instead of crossing them: each named grid (a
mapping like ``params``) is crossed with ``params`` and the command line, and the sweep
runs the jobs of every grid (``+experiment=tradeoff``: each gate with its own knob's
values).

For tsc's training it also:

- refuses ``output_dir`` (one folder for every job: each job writes its own) and locks
  the sweep folder, so a second sweep into it is refused while this one runs;
- skips the pre-pass that composes every job before launching when the launcher is
  ``tsc_batched`` (it composes and checks each job itself, and a bad job fails alone);
  with another launcher a job that cannot be composed stops the sweep before any job
  runs, naming it;
- runs every job, then, if any failed (or wrote no ``metrics.json``), prints one line
  naming each with its error and exits 2 (1 where a failure is not a bad value: a lost
  worker, a full disk). Errors of the sweep itself (a folder it cannot write, Ctrl-C)
  are one line too.

Any other app gets Hydra's basic sweeper's behaviour, grids included.
"""

# (no ``from __future__ import annotations``: see batched_launcher)
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper, BasicSweeperConf
from hydra.core.config_store import ConfigStore
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.utils import JobReturn, JobStatus, filter_overrides
from hydra.errors import HydraException
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig, OmegaConf

from hydra_plugins.tsc_launcher.batched_launcher import BatchedLauncher, is_training, one_line


@dataclass
class BatchedSweeperConf(BasicSweeperConf):
    """Hydra's basic sweeper, with ``grids``. ``max_batch_size`` (Hydra's): jobs
    launched at a time (null: all); ``params`` (Hydra's): the sweep, a value list per
    key, crossed with the command line's."""

    _target_: str = "hydra_plugins.tsc_launcher.batched_sweeper.BatchedSweeper"
    # named sweeps whose jobs are added together, each crossed with params and the command line
    grids: Dict[str, Any] = field(default_factory=dict)


ConfigStore.instance().store(group="hydra/sweeper", name="tsc_batched", node=BatchedSweeperConf, provider="tsc")


class SweepFailed(SystemExit):
    """The sweep's one line was printed; the exit status is its code."""


class BatchedSweeper(BasicSweeper):
    def __init__(self, max_batch_size: Optional[int], params: Optional[Dict[str, str]] = None,
                 grids: Optional[Dict[str, Dict[str, str]]] = None) -> None:
        super().__init__(max_batch_size, params)
        self.grids = grids or {}
        self.arguments: list[str] = []
        self.training = False
        self.validated = 0  # jobs composed by the pre-pass so far (their numbers)

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        super().setup(hydra_context=hydra_context, task_function=task_function, config=config)
        self.training = is_training(task_function)

    def validate_batch_is_legal(self, batch: Sequence[Sequence[str]]) -> None:
        """Hydra's pre-pass (every job composed before any runs), but for the batched
        launcher, which composes and checks each job itself."""
        if isinstance(self.launcher, BatchedLauncher) and self.training:
            return
        if not self.training:
            return super().validate_batch_is_legal(batch)
        for overrides in batch:
            try:
                super().validate_batch_is_legal([overrides])
            except HydraException as err:
                raise HydraException(f"job #{self.validated} ({' '.join(overrides)}): {one_line(err)}") from None
            self.validated += 1

    def sweep(self, arguments: list[str]) -> Any:
        self.arguments = list(arguments)  # the command line's, which win over a grid's
        if not self.training:
            return super().sweep(arguments)
        try:
            return self._sweep_trainings(arguments)
        except KeyboardInterrupt:
            _stop("[tsc] interrupted: the jobs that finished keep their results (running the sweep again "
                  "skips them)", 130)
        except (ValueError, HydraException, OSError) as err:  # ConfigError, a composition error, a folder
            _stop(f"[tsc] {one_line(err)}", 1 if isinstance(err, OSError) else 2)

    def _sweep_trainings(self, arguments: list[str]) -> list:
        """Hydra's basic sweep, with tsc's checks, every job run, and the failures named."""
        from tsc.experiment import lock_folder

        parser = OverridesParser.create(config_loader=self.hydra_context.config_loader)
        self.overrides = self.split_arguments(parser.parse_overrides([*self._parse_config(), *arguments]),
                                              self.max_batch_size)
        _refuse_output_dir(self.config, [job for batch in self.overrides for job in batch])
        sweep_dir = Path(str(self.config.hydra.sweep.dir))
        lock_folder(sweep_dir)  # another sweep into this folder is refused while this one runs
        OmegaConf.save(self.config, sweep_dir / "multirun.yaml")
        returns: list[Sequence[JobReturn]] = []
        failed: list[tuple[int, Sequence[str], BaseException]] = []
        done = 0
        while not self.is_done():
            batch = self.get_job_batch()
            self.validate_batch_is_legal(batch)
            results = self.launcher.launch(batch, initial_job_idx=done)
            failed += _failures(results, batch, done)
            done += len(batch)
            returns.append(results)
        if failed:
            user = all(isinstance(err, (ValueError, HydraException)) for _, _, err in failed)
            _stop(f"[tsc] {len(failed)} of {done} jobs failed: "
                  + "; ".join(f"#{i} ({' '.join(filter_overrides(o))}): {one_line(err)}" for i, o, err in failed),
                  2 if user else 1)
        return returns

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


def _stop(line: str, code: int) -> None:
    print(line, file=sys.stderr)
    sys.stderr.flush()
    raise SweepFailed(code)


def _refuse_output_dir(config: DictConfig, jobs: list[Sequence[str]]) -> None:
    from tsc.core import ConfigError

    named = [line for job in jobs for line in job if line.partition("=")[0].lstrip("+~") == "output_dir"]
    value = OmegaConf.select(config, "output_dir", default=None)
    if value is not None or named:
        raise ConfigError(f"{named[0] if named else f'output_dir={value}'}: a sweep writes each job into its own "
                          "folder under hydra.sweep.dir; set hydra.sweep.dir=<folder> instead of output_dir")


def _failures(results: Sequence[JobReturn], batch: Sequence[Sequence[str]], first: int) -> list:
    """The jobs that failed, or completed without a complete ``metrics.json``."""
    from tsc.experiment import completed_metrics

    failed = []
    for k, (ret, overrides) in enumerate(zip(results, batch)):
        if ret.status != JobStatus.COMPLETED:
            failed.append((first + k, overrides, ret._return_value))
        elif ret.hydra_cfg is not None and completed_metrics(Path(ret.hydra_cfg.hydra.runtime.output_dir)) is None:
            failed.append((first + k, overrides, RuntimeError(f"{ret.hydra_cfg.hydra.runtime.output_dir} holds no "
                                                              "complete metrics.json")))
    return failed
