"""The vocabulary every layer of tsc shares: names, limits and the per-run types.

This module imports nothing of tsc's but :mod:`tsc.rng`. The limits the native
engine also knows (``tsc/csrc/fused.cpp``) are defined here once: ``setup.py``
compiles them into the native module (as macros read from this file), the module
exports the values it was built with, and :mod:`tsc.native` refuses a module whose
values differ (a test checks it too).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from tsc.rng import derive_keys, stream_id

# -- names --------------------------------------------------------------------
# The query heuristics, in the order of their per-run index (the native enum's).
HEURISTICS = ("none", "random", "always", "entropy", "util", "rl")
ORACLES = ("teacher", "expert", "adversary", "human")  # one answer table each
TABLES = ("teacher", "expert", "adversary")  # oracles that are answer tables
PEOPLE = ("human",)  # oracles that are people: asked only when the gate queries (tsc.people)
COMPOSITE = ("drifting", "panel")  # oracles made of table oracles (tsc.panel)
CHOOSERS = ("trust", "uniform")
# The random streams of an execution, in the order the native engine reads their ids.
STREAMS = ("learner", "env", "oracle", "random", "rl", "panel")

# -- limits (compiled into the native engine) ---------------------------------
NATIVE_ABI = 6  # the native module's interface version
MAX_MEMBERS = 4  # oracles in a panel
MAX_HORIZON = 32  # steps a followed answer is judged over
MAX_ACTIONS = 16  # the control's actions the native loops handle
MAX_HIDDEN = 64  # the largest learner hidden size the native loops handle


class ConfigError(ValueError):
    """A config value outside what the experiment accepts (exit status 2)."""


class AnswerError(RuntimeError):
    """A person's run that cannot go on: the answers stopped, or do not belong to it.
    The message is one line saying what and how to go on; ``exit_code`` is the exit
    status for it (2: bad or missing input)."""

    exit_code = 2


class AnswersInterrupted(AnswerError):
    """The person stopped the run (Ctrl-C)."""

    exit_code = 130


@dataclass(frozen=True)
class PanelSpec:
    """Several oracles and how the control deals with them (one member: a single
    oracle whose trust is learned, e.g. to decline it).

    ``members``: table oracles or ``drifting`` (``drift``: answer as ``first`` for the
    first ``after`` queries to it, then as ``then``). When the gate queries, the
    ``chooser`` picks whom to ask: ``trust`` — the member with the highest trust, plus
    an exploration bonus in training (UCB, weight ``explore``) — or ``uniform``.
    Trust is learned from what happens after following a member: the steps
    succeeded and failed among the ``horizon`` steps from its answer on, added to a
    Beta(1, 1) prior, older evidence weighed by ``memory`` per new judgement; frozen at
    test. With ``decline``, the control does not follow a member whose trust is below
    one half (it acts on its own, and the query still counts)."""

    members: tuple[str, ...]
    chooser: str = "trust"
    horizon: int = 5
    decline: bool = False
    memory: float = 1.0
    explore: float = 1.0
    drift: tuple[str, str, int] = ("teacher", "adversary", 300)

    def tables(self) -> list[tuple[int, int, int]]:
        """Per member: (its first table, its table after the drift, queries before it; -1: never)."""
        first, then, after = self.drift
        return [(TABLES.index(first), TABLES.index(then), after) if m == "drifting" else (TABLES.index(m), TABLES.index(m), -1)
                for m in self.members]


@dataclass
class RunSpec:
    """One run: a seed and the oracle/heuristic settings it is trained with (built
    from a config by :func:`tsc.experiment.run_specs`, whose checks it has passed)."""

    seed: int
    oracle: str = "teacher"
    heuristic: str = "none"
    beta: float = 0.0
    at_test: bool = False
    budget: int = -1
    query_cost: float = 0.0
    error_rate: float = 0.0
    epsilon: float = 0.05
    weighted: bool = False  # util: weigh a wrong answer by the learner's action_weights
    panel: PanelSpec | None = None  # a panel of oracles, or one whose trust is learned

    def __post_init__(self):
        if self.heuristic not in HEURISTICS:
            raise ConfigError(f"heuristic.name='{self.heuristic}' is unknown; choose one of {list(HEURISTICS)}")
        if self.oracle not in ORACLES + COMPOSITE:
            raise ConfigError(f"oracle.name='{self.oracle}' is unknown; choose one of {list(ORACLES + COMPOSITE)}")


@dataclass(frozen=True)
class RunTable:
    """The per-run settings of a batch as tensors, built once and read by every loop."""

    seed: torch.Tensor
    heuristic: torch.Tensor  # index into HEURISTICS
    beta: torch.Tensor
    at_test: torch.Tensor
    budget: torch.Tensor
    query_cost: torch.Tensor
    error_rate: torch.Tensor
    epsilon: torch.Tensor
    learns: torch.Tensor  # the run's learner is trained (not the Random baseline)
    uniform: torch.Tensor  # the run acts uniformly at random (the Random baseline)
    weighted: torch.Tensor  # util weighs a wrong answer by the learner's action_weights

    @classmethod
    def of(cls, runs: list[RunSpec]) -> "RunTable":
        def floats(name: str) -> torch.Tensor:
            return torch.tensor([getattr(r, name) for r in runs], dtype=torch.float32)

        return cls(seed=torch.tensor([r.seed for r in runs], dtype=torch.int64),
                   heuristic=torch.tensor([HEURISTICS.index(r.heuristic) for r in runs]),
                   beta=floats("beta"), at_test=torch.tensor([r.at_test for r in runs]),
                   budget=torch.tensor([r.budget for r in runs]), query_cost=floats("query_cost"),
                   error_rate=floats("error_rate"), epsilon=floats("epsilon"),
                   learns=torch.tensor([r.heuristic != "random" for r in runs]),
                   uniform=torch.tensor([r.heuristic == "random" for r in runs]),
                   weighted=torch.tensor([r.weighted for r in runs]))

    def per_copy(self, name: str, copies: int) -> torch.Tensor:
        """A setting repeated for each of the ``copies`` copies of every run."""
        return getattr(self, name).repeat_interleave(copies)


@dataclass
class RunResult:
    train_failure_pct_per_epoch: list[float] = field(default_factory=list)
    train_queries_per_epoch: list[float] = field(default_factory=list)
    train_steps_per_epoch: list[float] = field(default_factory=list)
    test_failure_pct: float = 0.0
    test_queries_per_execution: float = 0.0
    test_queries_per_200_steps: float = 0.0
    test_total_reward: float = 0.0
    test_outcomes: dict[str, int] = field(default_factory=dict)
    train_trust_per_epoch: list[list[float]] = field(default_factory=list)  # per epoch, each member's trust


@dataclass
class Execution:
    """What one execution of every copy produced (flat over runs x copies)."""

    failures: torch.Tensor
    queries: torch.Tensor
    steps: torch.Tensor
    reward: torch.Tensor
    terminated: torch.Tensor  # the episode ended by itself (not by the step limit)
    landed: torch.Tensor  # ... and the lander came to rest (Lunar Lander)


def trust_means(trust: torch.Tensor) -> torch.Tensor:
    """A panel member's trust: the mean of its Beta(1 + successes, 1 + failures),
    ``trust[..., member, (successes, failures)] -> [..., member]``."""
    return (trust[..., 0].double() + 1) / (trust[..., 0].double() + trust[..., 1].double() + 2)


def stream(seeds: torch.Tensor, name: str, copies: int = 1) -> torch.Tensor:
    """Per-copy keys for a named stream: depend on the run's seed and copy index only."""
    copy = torch.arange(copies).repeat(len(seeds))
    return derive_keys(seeds.repeat_interleave(copies), stream_id(name), copy)


def stream_ids(phase: str) -> list[int]:
    """The ids of an execution's streams (:data:`STREAMS`, in order) in ``phase``."""
    return [stream_id(f"{phase}/{name}") for name in STREAMS]
