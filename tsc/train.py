"""``python -m tsc.train scenario=... oracle=... heuristic=...`` (Hydra entry point)."""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from tsc.config import register_configs
from tsc.experiment import run_experiment

CONFIG_DIR = str(Path(__file__).resolve().parents[1] / "conf")

register_configs()


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")
def main(cfg: DictConfig) -> float:
    output_dir = cfg.output_dir or HydraConfig.get().runtime.output_dir
    metrics = run_experiment(cfg, output_dir)
    return metrics["test/failure_pct"]


if __name__ == "__main__":
    main()
