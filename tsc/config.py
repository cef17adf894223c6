"""Typed configuration schemas (registered in Hydra's ConfigStore by
:func:`tsc.configstore.register_configs`).

Every YAML file of a group extends its schema (``defaults: [<schema>, _self_]``),
so a misspelt field or a wrong type fails when Hydra composes the config, with
Hydra's own message, before any work starts. Values are checked once more by
:func:`tsc.experiment.validate` (ranges, names), which also serves runs made
without Hydra. A scenario's schema is its domain's, a learner's its plug-in's.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, List, Optional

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


@dataclass
class RLGateConfig:
    """Q-learning of the query decision (the paper's values)."""

    epsilon: float = 0.05  # the RL gate's exploration: probability of a random query decision in training
    alpha: float = 0.5  # the RL gate's learning rate (tabular Q-learning; dqn: Adam's)
    gamma: float = 0.9  # the RL gate's discount
    reward_success: float = 50.0  # the RL gate's reward for a step that succeeded
    reward_failure: float = -0.3  # the RL gate's reward for a step that failed
    reward_streak: float = 50.0  # the RL gate's bonus for streak_length successes in a row
    streak_length: int = 5  # successes in a row that earn reward_streak
    variant: str = "tabular"  # tabular (the paper's) | dqn (MLP, replay buffer, target network)


@dataclass
class OracleConfig:
    """Who answers a query: ``teacher`` (knows the joint system), ``expert`` (knows
    the black box only) or ``human`` (a person, asked in the terminal);
    ``error_rate``: probability of a wrong answer. A person: ``sees`` ``all`` (the
    black box's state too, as the teacher) or ``control`` (what the control sees);
    ``answers``: a file of answers, one per line, instead of the terminal."""

    name: str = "teacher"
    error_rate: float = 0.0
    gamma: float = 0.9  # the teacher's discount: it answers the action of highest value in the joint system
    sees: str = "all"
    answers: Optional[str] = None
    # a panel (name: panel) of members, or one oracle whose trust is learned (decline: true);
    # tsc.oracles.PanelSpec says what each field does
    members: List[str] = field(default_factory=lambda: ["teacher", "expert"])
    chooser: str = "trust"
    horizon: int = 5  # a panel: steps after a member's answer that judge it (its trust)
    decline: bool = False
    memory: float = 1.0
    explore: float = 1.0  # a panel (chooser: trust): the weight of the exploration bonus (UCB) in training
    # drifting (name: drifting, or a panel member): answers as `first`, then after `after` queries as `then`
    first: str = "teacher"
    then: str = "adversary"
    after: int = 300


@dataclass
class HeuristicConfig(RLGateConfig):
    """When to query. ``beta``: the threshold of entropy (IG > beta) or util
    (keep the learned action iff its probability > beta); ``at_test``: query during
    test too; ``budget``: max queries per execution (-1: unlimited); ``query_cost``:
    subtracted from the RL gate's reward for each query; ``weighted`` (util): ask when
    the expected cost of the learned action being wrong, the other actions'
    probabilities times their ``learner.action_weights``, is at least 1 - beta (with
    every weight 1 that is util's own rule). The RL gate's fields
    (epsilon, alpha, gamma, rewards, variant) come from :class:`RLGateConfig`."""

    name: str = "none"
    at_test: bool = False
    beta: float = 0.0
    budget: int = -1
    query_cost: float = 0.0
    weighted: bool = False

    def rl_config(self) -> RLGateConfig:
        """The RL gate's part of this config."""
        return RLGateConfig(**{f.name: getattr(self, f.name) for f in fields(RLGateConfig)})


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
    oracle: OracleConfig = field(default_factory=OracleConfig)  # who answers a query (conf/oracle/)
    heuristic: HeuristicConfig = field(default_factory=HeuristicConfig)  # when to query: the gate (conf/heuristic/)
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
