"""Typed configuration schemas, registered in Hydra's ConfigStore.

Every YAML file of a group extends its schema (``defaults: [<schema>, _self_]``),
so a misspelt field or a wrong type fails when Hydra composes the config, with
Hydra's own message, before any work starts. Values are checked once more by
:func:`validate` (ranges, names), which also serves runs made without Hydra.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf

from tsc.envs.lunar import DEFAULT_EDGES
from tsc.learner import LearnerConfig
from tsc.rl_gate import RLGateConfig
from tsc.trainer import Schedule


@dataclass
class AutomataScenarioConfig:
    """A shared automata scenario (schema in the README): actions and two automata."""

    kind: str = "automata"
    name: str = ""  # defaults to the file's name
    actions: list[str] = MISSING
    control: Any = MISSING
    black_box: Any = MISSING


@dataclass
class LunarScenarioConfig:
    """Lunar Lander shared control (SPEC §2.6). ``operator``: the black box,
    ``heuristic`` (gymnasium's pilot), ``laggy`` or ``noisy`` (``operator_p``: their
    probability, default 0.8 / 0.15); ``edges``: the discretisation's bin edges per
    coordinate (4 edges: 5 bins); ``render``: save a test episode as a GIF."""

    kind: str = "lunar"
    name: str = "lunar"
    operator: str = "heuristic"
    operator_p: Optional[float] = None
    episode_steps: int = 200
    test_episodes: int = 5
    edges: Dict[str, List[float]] = field(default_factory=lambda: {k: list(v) for k, v in DEFAULT_EDGES.items()})
    render: bool = False


@dataclass
class OracleConfig:
    """Who answers a query: ``teacher`` (knows the joint system) or ``expert``
    (knows the black box only); ``error_rate``: probability of a wrong answer."""

    name: str = "teacher"
    error_rate: float = 0.0
    gamma: float = 0.9


@dataclass
class HeuristicConfig(RLGateConfig):
    """When to query. ``beta``: the threshold of entropy (IG > beta) or util
    (keep the learned action iff its probability > beta); ``at_test``: query during
    test too; ``budget``: max queries per execution (-1: unlimited); ``query_cost``:
    subtracted from the RL gate's reward for each query. The RL gate's fields
    (epsilon, alpha, gamma, rewards, variant) come from :class:`RLGateConfig`."""

    name: str = "none"
    at_test: bool = False
    beta: float = 0.0
    budget: int = -1
    query_cost: float = 0.0


@dataclass
class TrainConfig:
    scenario: Any = MISSING
    oracle: OracleConfig = field(default_factory=OracleConfig)
    heuristic: HeuristicConfig = field(default_factory=HeuristicConfig)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    schedule: Schedule = field(default_factory=Schedule)
    seed: int = 0
    num_seeds: int = 5
    logger: str = "csv"
    progress: bool = True
    num_threads: int = 1
    output_dir: Optional[str] = None
    force: bool = False
    rollouts: str = "none"  # none | test | all: save rollouts as memory-mapped TensorDicts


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


def register_configs() -> None:
    OmegaConf.register_new_resolver("tsc_dirname", short_dirname, replace=True)
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(group="scenario", name="automata_schema", node=AutomataScenarioConfig)
    cs.store(group="scenario", name="lunar_schema", node=LunarScenarioConfig)
    cs.store(group="oracle", name="oracle_schema", node=OracleConfig)
    cs.store(group="heuristic", name="heuristic_schema", node=HeuristicConfig)
