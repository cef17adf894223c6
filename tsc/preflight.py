"""A run's checks before Hydra writes anything, and Hydra's own files written the
safe way (a Hydra callback, named in ``conf/config.yaml``).

Hydra makes the run folder and ``train.log`` before it calls the task;
``on_run_start`` comes before that, with the composed config: a value refused here,
a folder that holds another job's results, that cannot be written or that holds a
link or a special file (:func:`tsc.files.check_folder`) leaves nothing behind, and
the folder is locked before anything is written into it. ``on_multirun_start``
checks a sweep's folder the same way. ``train.log`` is a :class:`tsc.files.LogFile`
and ``.hydra/`` (the composed config, Hydra's config, the overrides) is written here,
in ``on_job_start``, through :mod:`tsc.files` (``hydra.output_subdir`` is null, so
Hydra does not write it itself): whole files, never through a link.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf, open_dict, read_write

from tsc.experiment import ConfigError, claim_folder, lock_folder, to_config, validate
from tsc.files import FileError, check_folder, make_folder, write_atomic
from tsc.scenarios import ScenarioError

HYDRA_FILES = ".hydra"


def _refuse(err: Exception) -> None:
    print(f"[tsc] {err}", file=sys.stderr)
    sys.exit(2)


def _task(config: DictConfig) -> DictConfig:
    task = config.copy()
    with read_write(task), open_dict(task):
        del task["hydra"]
    return task


def written_folder(output_dir: str | None, run_dir: str, chdir: bool | None) -> str:
    """The folder a run writes into: ``output_dir`` or the run folder; a relative
    ``output_dir`` is taken in the run folder when Hydra changes into it
    (``hydra.job.chdir=true``), as the task then writes it."""
    if not output_dir:
        return run_dir
    return str(Path(run_dir) / output_dir) if chdir and not Path(output_dir).is_absolute() else output_dir


class Preflight(Callback):
    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        HydraConfig.instance().cfg = config  # scenario errors name the file, as in the task (run_job sets it again)
        run_dir = str(config.hydra.run.dir)
        try:
            cfg = to_config(_task(config))
            validate(cfg)
            written = written_folder(cfg.output_dir, run_dir, config.hydra.job.chdir)
            for folder in {run_dir, written}:
                check_folder(folder)
            claim_folder(cfg, written)
            lock_folder(run_dir)  # Hydra's own folder (.hydra/, train.log), when output_dir is elsewhere
        except (ConfigError, ScenarioError, FileError) as err:
            _refuse(err)

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        try:
            check_folder(str(config.hydra.sweep.dir))
        except FileError as err:
            _refuse(err)

    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        try:  # Hydra would only warn of an error raised here, and go on
            folder = make_folder(Path(config.hydra.runtime.output_dir) / HYDRA_FILES)
            for name, node in (("config.yaml", _task(config)), ("hydra.yaml", HydraConfig.instance().cfg),
                               ("overrides.yaml", config.hydra.overrides.task)):
                write_atomic(folder / name, OmegaConf.to_yaml(node))
        except FileError as err:
            _refuse(err)
