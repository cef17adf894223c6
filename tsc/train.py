"""``python -m tsc.train scenario=... oracle=... heuristic=...`` (Hydra entry point;
``tsc-train`` once installed)."""

from __future__ import annotations

import logging
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from tsc.config import config_dir
from tsc.configstore import named_learners, register_configs, register_learner
from tsc.experiment import ConfigError, run_experiment
from tsc.learners import learner_for
from tsc.scenarios import ScenarioError

register_configs()


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="config")
def main(cfg: DictConfig) -> float:
    output_dir = cfg.output_dir or HydraConfig.get().runtime.output_dir
    try:
        metrics = run_experiment(cfg, output_dir)
    except (ConfigError, ScenarioError) as err:
        if HydraConfig.get().mode != RunMode.RUN:
            raise  # a sweep's job fails alone, reported by its launcher
        logging.getLogger("tsc").error(f"[tsc] {err}")
        sys.exit(2)
    return metrics["test/failure_pct"]


def cli() -> None:
    """The console entry point: ``--version``, else Hydra's command line (a learner
    named by module path is registered as a ``learner`` option first)."""
    if "--version" in sys.argv[1:]:
        from importlib.metadata import version

        print(f"tsc {version('tsc')}")
        return
    try:
        for name in named_learners(sys.argv[1:]):
            register_learner(learner_for(name))
    except ConfigError as err:
        print(f"[tsc] {err}", file=sys.stderr)
        sys.exit(2)
    main()


if __name__ == "__main__":
    cli()
