"""A single run's checks before Hydra writes anything (a Hydra callback, named in
``conf/config.yaml``).

Hydra makes the run folder, ``.hydra/`` and ``train.log`` before it calls the task;
``on_run_start`` comes before that, with the composed config: a value refused here,
a folder that holds another job's results or that cannot be written leaves nothing
behind, and the folder is locked before Hydra writes into it.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, open_dict, read_write

from tsc.experiment import ConfigError, claim_folder, lock_folder, to_config, validate
from tsc.scenarios import ScenarioError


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
        task = config.copy()
        with read_write(task), open_dict(task):
            del task["hydra"]
        run_dir = str(config.hydra.run.dir)
        try:
            cfg = to_config(task)
            validate(cfg)
            claim_folder(cfg, written_folder(cfg.output_dir, run_dir, config.hydra.job.chdir))
            lock_folder(run_dir)  # Hydra's own folder (.hydra/, train.log), when output_dir is elsewhere
        except (ConfigError, ScenarioError) as err:
            print(f"[tsc] {err}", file=sys.stderr)
            sys.exit(2)
