"""``python -m tsc.train scenario=... oracle=... heuristic=...`` (Hydra entry point;
``tsc-train`` once installed)."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from tsc.config import config_dir
from tsc.core import AnswerError
from tsc.configstore import register_config_dir, register_configs, register_named
from tsc.experiment import ConfigError, objective_of, run_experiment
from tsc.scenarios import ScenarioError, check_scenario_file

register_configs()


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="config")
def main(cfg: DictConfig) -> float | list[float]:
    """One job; returns its ``objective`` (``test/failure_pct`` unless set), what a sweeper optimises."""
    output_dir = cfg.output_dir or HydraConfig.get().runtime.output_dir
    try:
        metrics = run_experiment(cfg, output_dir)
    except (ConfigError, ScenarioError) as err:
        if HydraConfig.get().mode != RunMode.RUN:
            raise  # a sweep's job fails alone, reported by its launcher
        logging.getLogger("tsc").error(f"[tsc] {err}")
        sys.exit(2)
    except AnswerError as err:  # a person's run that stopped: where, and how to resume, without a traceback
        logging.getLogger("tsc").error(f"[tsc] {err}")
        sys.exit(err.exit_code)
    return objective_of(cfg.objective, metrics)


main.__wrapped__.tsc_training = True  # the jobs hydra/launcher=tsc_batched batches (it runs other tasks one by one)


def config_dirs(args: list[str]) -> list[str]:
    """The folders given with ``--config-dir``/``-cd`` (Hydra's own option)."""
    folders = [value for flag, value in zip(args, args[1:]) if flag in ("--config-dir", "-cd")]
    return folders + [a.split("=", 1)[1] for a in args if a.startswith("--config-dir=")]


def _search_path(args: list[str]) -> list[str]:
    """The config folders of a command line: ``--config-dir``/``-cd``, the file
    entries of ``hydra.searchpath=[...]``, then tsc's own."""
    folders = config_dirs(args)
    for arg in args:
        if arg.startswith("hydra.searchpath="):
            folders += [p.strip()[len("file://"):] for p in arg.split("=", 1)[1].strip("[]").split(",")
                        if p.strip().startswith("file://")]
    return [*folders, config_dir()]


def check_scenario_files(args: list[str]) -> None:
    """The scenario files a command line names (``scenario=a`` or a sweep's ``a,b``),
    checked before Hydra reads them: Hydra takes equal keys silently or with a long
    traceback, and expands an alias bomb until memory runs out."""
    names = [n for a in args if a.startswith("scenario=") for n in a.split("=", 1)[1].split(",")]
    for folder in _search_path(args):
        for name in names:
            path = Path(folder) / "scenario" / f"{name}.yaml"
            if path.is_file():
                check_scenario_file(path)


def cli() -> None:
    """The console entry point: ``--version``, else Hydra's command line (a learner,
    gate or oracle named by module path is registered as an option of its group first)."""
    if "--version" in sys.argv[1:]:
        from tsc import __version__

        print(f"tsc {__version__}")
        return
    try:
        check_scenario_files(sys.argv[1:])
        for folder in config_dirs(sys.argv[1:]):
            register_config_dir(folder)
        register_named(sys.argv[1:])
    except (ConfigError, ScenarioError) as err:
        print(f"[tsc] {err}", file=sys.stderr)
        sys.exit(2)
    main()


if __name__ == "__main__":
    cli()
