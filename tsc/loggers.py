"""Live logging through TorchRL's loggers (:mod:`torchrl.record.loggers`).

Each job is one logged run (:class:`JobLog`): its composed config as
hyper-parameters when it starts, its training scalars (``train/failure_pct``,
``train/queries``, means over its seeds) at the end of every epoch while it trains,
and its test metrics, the domain's included (Lunar Lander's landings, highway's
crashes and lane changes), once it is tested. Jobs trained side by side in one batch
each get their own run. ``metrics.json`` holds every number either way; a logger is
for watching curves.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf
from torchrl.record.loggers import CSVLogger, MLFlowLogger, TensorboardLogger, WandbLogger

from tsc.config import LoggerConfig, TrainConfig
from tsc.stats import scalars, seed_mean

FOLDER = "tsc"  # the csv and tensorboard logs' folder in the run folder


def flat(tree: Any, prefix: str = "") -> dict[str, Any]:
    """A nested mapping as ``{"a.b": leaf}``: numbers, booleans and strings as they
    are, anything else (lists, null) as JSON text, which every backend takes."""
    if isinstance(tree, dict):
        return {k: v for key, value in tree.items() for k, v in flat(value, f"{prefix}{key}.").items()}
    leaf = tree if isinstance(tree, (bool, int, float, str)) else json.dumps(tree, default=str)
    return {prefix.rstrip("."): leaf}


def make_logger(cfg: LoggerConfig, folder: Path):
    """The TorchRL logger of a job whose run folder is ``folder`` (None for ``backend: none``)."""
    if cfg.backend == "none":
        return None
    name = cfg.name or folder.name
    if cfg.backend == "csv":
        return CSVLogger(exp_name=FOLDER, log_dir=str(folder))
    if cfg.backend == "tensorboard":
        return TensorboardLogger(exp_name=FOLDER, log_dir=str(folder))
    if cfg.backend == "wandb":  # WANDB_MODE=offline keeps the run in <folder>/wandb
        return WandbLogger(exp_name=name, save_dir=str(folder), project=cfg.project, group=cfg.group,
                           reinit="create_new")  # jobs of one batch log side by side, each its own run
    uri = os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{folder.resolve() / 'mlflow.db'}"
    return MLflowRun(exp_name=cfg.project, tracking_uri=uri, run_name=name, group=cfg.group)


class MLflowRun(MLFlowLogger):
    """TorchRL's MLflow logger, named and tagged with its group, logging through
    MLflow's client to its own run rather than to the process's one active run, so
    the jobs of a batch log side by side; the run ends when the logger shuts down."""

    MAX_BATCH = 100  # params per request (MLflow's limit)

    def __init__(self, exp_name: str, tracking_uri: str, run_name: str, group: str | None = None):
        self.run_name, self.group, self.tracking_uri = run_name, group, tracking_uri
        super().__init__(exp_name=exp_name, tracking_uri=tracking_uri)

    def _create_experiment(self):
        import mlflow

        self.client = mlflow.MlflowClient(tracking_uri=self.tracking_uri)
        found = self.client.get_experiment_by_name(self._mlflow_kwargs["name"])
        self.id = found.experiment_id if found else self.client.create_experiment(**self._mlflow_kwargs)
        return self.client.create_run(self.id, run_name=self.run_name, tags={"group": self.group} if self.group else None)

    def log_scalar(self, name: str, value: float, step: int | None = None) -> None:
        self.log_metrics({name: value}, step=step)

    def log_metrics(self, metrics: dict[str, float], step: int | None = None, **kwargs) -> dict[str, float]:
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        self.client.log_batch(self.experiment.info.run_id, metrics=[Metric(k, float(v), now, step or 0)
                                                                    for k, v in metrics.items()])
        return metrics

    def log_hparams(self, cfg: dict[str, Any]) -> None:
        from mlflow.entities import Param

        params = [Param(k, str(v)) for k, v in cfg.items()]
        for start in range(0, len(params), self.MAX_BATCH):
            self.client.log_batch(self.experiment.info.run_id, params=params[start:start + self.MAX_BATCH])

    def shutdown(self, timeout: float | None = None) -> None:
        if not self._service_shutdown:
            self.client.set_terminated(self.experiment.info.run_id)
            self._service_shutdown = True


class JobLog:
    """One job's logged run: its config when made, then :meth:`epoch` and :meth:`test`."""

    def __init__(self, cfg: TrainConfig, folder: Path):
        self.logger = make_logger(cfg.logger, folder)
        config = OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)
        self.logger.log_hparams(config if cfg.logger.backend == "wandb" else flat(config))  # wandb nests its own

    def epoch(self, epoch: int, results: list) -> None:
        """The epoch just trained, from the job's seeds' results (``RunResult``)."""
        self.logger.log_metrics({
            "train/failure_pct": seed_mean([r.train_failure_pct_per_epoch[epoch] for r in results]),
            "train/queries": seed_mean([r.train_queries_per_epoch[epoch] for r in results]),
        }, step=epoch)

    def test(self, metrics: dict[str, Any], step: int) -> None:
        """The job's single-number metrics (its test's, the domain's, its totals),
        at the step after its last epoch."""
        self.logger.log_metrics(scalars(metrics), step=step)

    def close(self) -> None:
        self.logger.shutdown()
