"""Training and testing a batch of runs (SPEC §2.4 schedule).

A *run* is one seed of one configuration (oracle, heuristic, thresholds). All runs
of a batch share the domain and the schedule and step in lock-step, each with its
own environment copies, learner parameters, gate state and random streams, so a
run's numbers do not depend on which other runs share its batch.

A :class:`Trainer` holds what a batch learns (the learner, the RL gate's Q-table)
and its domain's hooks; a loop runs it: the native fused loop where the domain has
one (:mod:`tsc.fused`), else the general TorchRL loop (:mod:`tsc.loop`), built on
first use so that a fused run never imports TorchRL.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable

import torch

from tsc.config import HEURISTICS, RLGateConfig, Schedule
from tsc.learner import LearnerConfig, make_learner
from tsc.oracles import COMPOSITE, MAX_MEMBERS, ORACLES, PanelSpec
from tsc.rng import derive_keys, stream_id

__all__ = ["Execution", "RunResult", "RunSpec", "Schedule", "Trainer", "stream"]


@dataclass
class RunSpec:
    """One run: a seed and the oracle/heuristic settings it is trained with."""

    seed: int
    oracle: str = "teacher"
    heuristic: str = "none"
    beta: float = 0.0
    at_test: bool = False
    budget: int = -1
    query_cost: float = 0.0
    error_rate: float = 0.0
    epsilon: float = 0.05
    panel: PanelSpec | None = None  # a panel of oracles, or one whose trust is learned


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


def stream(seeds: torch.Tensor, name: str, copies: int = 1) -> torch.Tensor:
    """Per-copy keys for a named stream: depend on the run's seed and copy index only."""
    copy = torch.arange(copies).repeat(len(seeds))
    return derive_keys(seeds.repeat_interleave(copies), stream_id(name), copy)


@dataclass
class Execution:
    """What one execution of every copy produced (flat over runs x copies)."""

    failures: torch.Tensor
    queries: torch.Tensor
    steps: torch.Tensor
    reward: torch.Tensor
    terminated: torch.Tensor  # the episode ended by itself (not by the step limit)
    landed: torch.Tensor  # ... and the lander came to rest (Lunar Lander)


class Trainer:
    """Learner and gate state for a batch of runs; domains supply the env."""

    num_states: int
    num_actions: int

    def __init__(self, runs: list[RunSpec], schedule: Schedule | None = None, learner: LearnerConfig | None = None,
                 rl: RLGateConfig | None = None):
        for run in runs:
            if run.heuristic not in HEURISTICS:
                raise ValueError(f"unknown heuristic '{run.heuristic}'; choose one of {HEURISTICS}")
            if run.oracle not in ORACLES + COMPOSITE:
                raise ValueError(f"unknown oracle '{run.oracle}'; choose one of {ORACLES + COMPOSITE}")
        self.runs = runs
        self.schedule = schedule or Schedule()
        self.seeds = torch.tensor([r.seed for r in runs], dtype=torch.int64)
        self.rl_config = rl or RLGateConfig()
        self.learner = make_learner(getattr(self, "run_states", self.num_states), self.num_actions,
                                    [r.seed for r in runs], learner, getattr(self, "run_offsets", None))
        self.learns = torch.tensor([r.heuristic != "random" for r in runs])
        self.uniform = torch.tensor([r.heuristic == "random" for r in runs])  # the Random baseline's runs
        # the RL gate's Q-table [run, {learned, query}, control state], shared by both loops
        tabular = self.rl_config.variant == "tabular" and any(r.heuristic == "rl" for r in runs)
        self.q_table = torch.zeros(len(runs), 2, self.num_states) if tabular else None
        # each panel member's trust (successes, failures after following it) and queries, shared by both loops
        self.panels = [r.panel for r in runs]
        panels = any(p is not None for p in self.panels)
        self.trust = torch.zeros(len(runs), MAX_MEMBERS, 2) if panels else None
        self.asked = torch.zeros(len(runs), MAX_MEMBERS, dtype=torch.long) if panels else None
        self.train_results = [RunResult() for _ in runs]

    def names(self) -> dict[str, list[str]]:
        """Names of actions and states, for people and rollout readers."""
        return {"actions": [str(a) for a in range(self.num_actions)], "control_states": [], "black_box_states": []}

    def oracle_kinds(self) -> torch.Tensor:
        """Each run's oracle table (a panel's: its first member's, never read)."""
        return torch.tensor([p.tables()[0][0] if p is not None else ORACLES.index(r.oracle)
                             for r, p in zip(self.runs, self.panels)])

    def end_epoch(self, results: list[RunResult], failures: list, queries: list, steps: list) -> None:
        """After each training epoch, in every loop: each run's failures, queries and
        steps in it, and the panels' trust so far."""
        for result, f, q, n in zip(results, failures, queries, steps):
            result.train_failure_pct_per_epoch.append(100.0 * f / max(n, 1))
            result.train_queries_per_epoch.append(float(q))
            result.train_steps_per_epoch.append(float(n))
        if self.trust is not None:
            from tsc.panel import trust_means

            for r, result in enumerate(results):
                if self.panels[r] is not None:
                    result.train_trust_per_epoch.append(trust_means(self.trust[r, :len(self.panels[r].members)]).tolist())

    def per_copy(self, values: list, copies: int) -> torch.Tensor:
        return torch.tensor(values).repeat_interleave(copies)

    def oracle_transform(self, copies: int):
        """The runs' oracles as a TorchRL transform over ``copies`` copies per run."""
        from tsc.envs.oracle import OracleTransform

        return OracleTransform(self.oracle_tables, kind=self.oracle_kinds().repeat_interleave(copies),
                               error_rate=self.per_copy([r.error_rate for r in self.runs], copies))

    # -- domain hooks ---------------------------------------------------------
    def make_env(self, copies: int, phase: str):
        """A TorchRL env of ``copies`` copies per run (the general loop's)."""
        raise NotImplementedError

    def begin_execution(self, env, phase: str, index: int) -> None:
        """Called before each execution with the base env (Lunar Lander seeds its
        landers here)."""

    def train_lengths(self) -> list[int]:
        return self.schedule.lengths()

    def test_size(self) -> tuple[int, int]:
        return self.schedule.test_executions, self.schedule.test_steps

    def fused_loop(self, on_step: Callable | None):
        """The native loop for this batch (``learner.engine=fused``), or None: the
        general loop. Domains whose steps can all run natively override it."""
        return None

    @cached_property
    def general(self):
        """The general loop: TorchRL env, TensorDictModule policy and gates."""
        from tsc.loop import GeneralLoop

        return GeneralLoop(self)

    @property
    def gate(self):
        return self.general.gate

    # -- running ----------------------------------------------------------------
    def train(self, progress: Callable[[int], None] | None = None, on_step: Callable | None = None) -> list[RunResult]:
        """The training schedule; ``progress(epoch)`` after each epoch, ``on_step(td)``
        after each step (the general loop's tensordict)."""
        loop = self.fused_loop(on_step) or self.general
        return loop.train(progress, on_step)

    @torch.no_grad()
    def test(self, on_step: Callable | None = None) -> list[RunResult]:
        """The frozen learner's test; fills the test fields of :attr:`train_results`."""
        loop = self.fused_loop(on_step) or self.general
        return loop.test(on_step)

    def summarise_test(self, out: Execution, copies: int) -> None:
        shape = (len(self.runs), copies)
        taken = out.steps.view(shape).double().clamp(min=1)
        per_exec = 100.0 * out.failures.view(shape).double() / taken
        queries = out.queries.view(shape).double()
        for r, result in enumerate(self.train_results):
            result.test_failure_pct = float(per_exec[r].mean())
            result.test_queries_per_execution = float(queries[r].mean())
            result.test_queries_per_200_steps = float((queries[r] / taken[r] * 200).mean())
            result.test_total_reward = float(out.reward.view(shape)[r].double().mean())
