"""``python -m tsc.train scenario=... oracle=... heuristic=...`` (Hydra entry point)."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from tsc.config import register_configs
from tsc.experiment import ConfigError, run_experiment
from tsc.scenarios import ScenarioError

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "conf")

register_configs()


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")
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


if __name__ == "__main__":
    main()
