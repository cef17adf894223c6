"""Typed configuration schemas (registered in Hydra's ConfigStore by
:func:`tsc.configstore.register_configs`).

Every YAML file of a group extends its schema (``defaults: [<schema>, _self_]``),
so a misspelt field or a wrong type fails when Hydra composes the config, with
Hydra's own message, before any work starts. Values are checked once more by
:func:`tsc.experiment.validate` (ranges, names), which also serves runs made
without Hydra. A scenario's schema is its domain's; a learner's, a gate's (the
``heuristic`` group) and an oracle's are their plug-ins' (:mod:`tsc.learners`,
:mod:`tsc.gates`, :mod:`tsc.oracles`).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from omegaconf import MISSING


@dataclass
class Schedule:
    """The paper's schedule: epochs of executions of length 1..max_length, each
    ``repeats`` times; test: ``test_executions`` executions of ``test_steps`` steps.
    (Lunar Lander: one episode per epoch; its scenario sets episode and test sizes.)"""

    epochs: int = 40  # training epochs (Lunar Lander, highway: one episode per copy each)
    max_length: int = 19  # the longest training execution: an epoch runs lengths 1 .. max_length
    repeats: int = 4
    test_executions: int = 100
    test_steps: int = 200

    def lengths(self) -> list[int]:
        return [n for n in range(1, self.max_length + 1) for _ in range(self.repeats)]


DEFAULTS = {"learner": "iosti", "heuristic": "none", "oracle": "teacher"}  # a TrainConfig's plug-ins when None


@dataclass
class LoggerConfig:
    """Where a job's scalars go while it trains: a TorchRL logger
    (:mod:`torchrl.record.loggers`), one logged run per job, with the composed config
    as its hyper-parameters. ``project``, ``group`` and ``name`` are wandb's and MLflow's
    (MLflow: the experiment, a ``group`` tag, the run's name); the csv and tensorboard
    logs go into the run folder's ``tsc/``."""

    backend: str = "none"  # none | csv | tensorboard | wandb | mlflow (conf/logger/ has one option each)
    project: str = "tsc"  # the wandb project, or the MLflow experiment, the runs are logged under
    group: Optional[str] = None  # the runs' group (wandb's run group, an MLflow tag), e.g. a sweep's name; null: none
    name: Optional[str] = None  # the logged run's name; null: its run folder's name


METRIC = "test/failure_pct"  # what a job is judged by, unless ``objective`` says otherwise


@dataclass
class TrainConfig:
    """One job: a scenario, an oracle, a heuristic (gate) and a learner, trained on
    ``num_seeds`` seeds (``seed``, ``seed + 1``, ...) and tested."""

    scenario: Any = MISSING  # the shared system: a conf/scenario/ file, typed by its domain's schema (kind)
    oracle: Any = None  # who answers a query (conf/oracle/): the oracle plug-in's config (tsc.oracles); None: the teacher
    heuristic: Any = None  # when to query (conf/heuristic/): the gate plug-in's config (tsc.gates); None: No Oracle
    learner: Any = None  # the learner plug-in's config (tsc.learners); None: the default, learner=iosti
    schedule: Schedule = field(default_factory=Schedule)  # how long to train and test
    seed: int = 0  # the first run's seed; run k of the job uses seed + k, and the same seed gives the same numbers
    num_seeds: int = 5  # independent runs (learners) of the job, trained side by side; its numbers are their mean ± std
    logger: LoggerConfig = field(default_factory=LoggerConfig)  # conf/logger/: logger=wandb, logger.project=...
    # the metric, or list of metrics, the Hydra task function returns (what a sweeper such as Optuna optimises),
    # by its metrics.json name: objective=[test/failure_pct,train/queries_per_200_steps]
    objective: Any = METRIC
    progress: bool = True  # a progress bar, and a line every 5 s (also in train.log); false: the summary line only
    num_threads: int = 1  # torch's and the fused loop's threads per process (the learner is tiny: 1 is fastest)
    env_workers: int = 1  # processes stepping a gymnasium domain's copies (highway, Lunar); 1: the training process
    output_dir: Optional[str] = None  # the run folder; null: Hydra's
    force: bool = False  # re-run a job whose folder already holds its complete metrics.json
    rollouts: str = "none"  # none | test | all: save rollouts as memory-mapped TensorDicts
    checkpoint: bool = True  # write checkpoint.pt: every seed's learner and gate, for tsc.evaluate and tsc.play
    loop: str = "auto"  # auto: the fastest engine that can run the batch (tsc.engines); general: the TorchRL loop

    def __post_init__(self) -> None:
        if isinstance(self.logger, str):  # TrainConfig(logger="csv"): a backend by its name, as on the command line
            self.logger = LoggerConfig(backend=self.logger)


def config_dir() -> str:
    """The Hydra config folder: ``tsc/conf`` in an installed wheel, the top-level
    ``conf/`` of a source checkout (and of an editable install)."""
    package = Path(__file__).resolve().parent
    for folder in (package / "conf", package.parent / "conf"):
        if (folder / "config.yaml").is_file():
            return str(folder)
    raise FileNotFoundError(f"tsc's Hydra configs are missing: neither {package / 'conf'} nor {package.parent / 'conf'} "
                            "holds config.yaml; reinstall tsc (pip install tsc-shared-control, or pip install -e . in a checkout)")


MAX_DIRNAME = 120


def short_dirname(name: str) -> str:
    """A job folder name from Hydra's ``override_dirname`` that the file system takes:
    names over 120 characters (a list of bin edges, say) keep their first 100
    characters and gain a hash of the whole, so distinct jobs keep distinct folders
    and a re-run finds the same one."""
    if len(name) <= MAX_DIRNAME:
        return name
    digest = hashlib.sha1(name.encode()).hexdigest()[:12]
    return f"{name[:100]}~{digest}"
