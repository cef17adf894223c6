"""``python -m tsc.train scenario=... oracle=... heuristic=...`` (Hydra entry point;
``tsc-train`` once installed)."""

from __future__ import annotations

import gc
import logging
import os
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Glob
from hydra.types import RunMode
from omegaconf import DictConfig

from tsc.boundary import exit_code, run, said
from tsc.config import config_dir
from tsc.core import AnswerError
from tsc.configstore import read_files_checked, register_config_dir, register_configs, register_named
from tsc.experiment import ConfigError, objective_of, run_experiment
from tsc.scenarios import ScenarioError, checked_yaml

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
    except (OSError, MemoryError) as err:  # a fault (a full disk): one line, not Hydra's "Error executing job" too
        if HydraConfig.get().mode != RunMode.RUN:
            raise
        print(f"[tsc] {said(err)}", file=sys.stderr)
        sys.exit(exit_code(err))
    return objective_of(cfg.objective, metrics)


main.__wrapped__.tsc_training = True  # the jobs hydra/launcher=tsc_batched batches (it runs other tasks one by one)


def config_dirs(args: list[str]) -> list[str]:
    """The folders given with ``--config-dir``/``-cd`` (Hydra's own option)."""
    folders = [value for flag, value in zip(args, args[1:]) if flag in ("--config-dir", "-cd")]
    return folders + [a.split("=", 1)[1] for a in args if a.startswith("--config-dir=")]


FLAGS = ("--config-dir", "-cd", "--config-name", "-cn", "--config-path", "-cp")  # Hydra's options that take a value


def parsed_overrides(args: list[str]) -> list:
    """A command line's overrides, as Hydra parses them."""
    given = [a for flag, a in zip(["", *args], args) if "=" in a and not a.startswith("-") and flag not in FLAGS]
    return OverridesParser.create().parse_overrides(given)


def _search_path(args: list[str]) -> list[str]:
    """The config folders of a command line: ``--config-dir``/``-cd``, the file
    entries of ``hydra.searchpath=[...]``, then tsc's own."""
    folders = config_dirs(args)
    for override in parsed_overrides(args):
        if override.key_or_group == "hydra.searchpath" and isinstance(override.value(), list):
            folders += [p[len("file://"):] for p in map(str, override.value()) if p.startswith("file://")]
    return [*folders, config_dir()]


def chosen_files(args: list[str]) -> list[Path]:
    """The config files a command line chooses (``group=name``, a sweep's ``a,b``,
    ``choice(a,b)`` or ``glob(a*)``) in its config folders."""
    folders = _search_path(args)
    files = []
    for override in parsed_overrides(args):
        group = override.key_or_group
        options = {p.stem for folder in folders for p in Path(folder, group).glob("*.yaml")}
        if not options or override.is_delete():
            continue
        value = override.value()
        names = (value.filter(sorted(options)) if isinstance(value, Glob) else list(override.sweep_string_iterator())
                 if override.is_sweep_override() else [str(value)])
        files += [Path(folder, group, f"{name}.yaml") for name in names for folder in folders
                  if Path(folder, group, f"{name}.yaml").exists()]
    return files


def cli() -> None:
    """The console entry point: ``--version``, else Hydra's command line, inside tsc's
    error boundary (:mod:`tsc.boundary`: one line and an exit status, never a traceback)."""
    if "--version" in sys.argv[1:]:
        from tsc import __version__

        print(f"tsc {__version__}")
        return
    # what the imports made (torch's modules, most of the process's objects) lives to the end: the collector
    # skips it from here on, in the sweep's forked workers too, and at exit (about 0.7 s of collections otherwise)
    gc.freeze()
    sys.exit(run("[tsc]", lambda: train(sys.argv[1:])))


def train(args: list[str]) -> None:
    """Hydra's ``main`` on ``args`` (``sys.argv[1:]``), its config folders and the
    learners it names by module registered first, and the files it chooses read
    through the YAML guard (:func:`tsc.scenarios.checked_yaml`): Hydra reads every
    file through it too, but a sweep makes its folder before it composes its jobs."""
    read_files_checked()
    for path in chosen_files(args):
        checked_yaml(path, "scenario file" if path.parent.name == "scenario" else "config file")
    for folder in config_dirs(args):
        register_config_dir(folder)
    register_named(args, _search_path(args))  # learners, gates and oracles named as modules
    user = os.environ.get("HYDRA_FULL_ERROR")
    os.environ["HYDRA_FULL_ERROR"] = "1"  # Hydra raises to tsc's boundary instead of printing a traceback
    try:
        main()
    finally:
        if user is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = user


if __name__ == "__main__":
    cli()
