"""Training and testing a batch of runs on one automata scenario (SPEC §2.4 schedule).

A *run* is one seed of one configuration (oracle, heuristic, thresholds). All runs
of a batch share the scenario and the schedule and step in lock-step, each with its
own environment copy, learner parameters, gate state and random streams, so a run's
numbers do not depend on which other runs share its batch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tsc.envs import SharedAutomataEnv
from tsc.heuristics import HEURISTICS, ActionSelector, AlwaysQuery, EntropyGate, NeverQuery, QueryGate, UtilityGate
from tsc.learner import LearnerConfig, make_learner
from tsc.oracles import ORACLES, OracleTransform
from tsc.rl_gate import DQNGate, RLGate, RLGateConfig
from tsc.rng import CounterRNG, derive_keys, stream_id
from tsc.scenarios import SharedAutomata


@dataclass
class Schedule:
    """The paper's schedule: epochs of executions of length 1..max_length, each
    ``repeats`` times; test: ``test_executions`` executions of ``test_steps`` steps."""

    epochs: int = 40
    max_length: int = 19
    repeats: int = 4
    test_executions: int = 100
    test_steps: int = 200

    def lengths(self) -> list[int]:
        return [n for n in range(1, self.max_length + 1) for _ in range(self.repeats)]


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


@dataclass
class RunResult:
    train_failure_pct_per_epoch: list[float] = field(default_factory=list)
    train_queries_per_epoch: list[float] = field(default_factory=list)
    test_failure_pct: float = 0.0
    test_queries_per_execution: float = 0.0
    test_failure_pct_per_execution: list[float] = field(default_factory=list)


def _stream(seeds: torch.Tensor, name: str, copies: int = 1) -> torch.Tensor:
    """Per-copy keys for a named stream: depend on the run's seed and copy index only."""
    copy = torch.arange(copies).repeat(len(seeds))
    return derive_keys(seeds.repeat_interleave(copies), stream_id(name), copy)


class AutomataTrainer:
    """Builds env, oracle, learner and gate for a batch of runs; trains and tests."""

    def __init__(self, scenario: SharedAutomata, runs: list[RunSpec], schedule: Schedule | None = None,
                 learner: LearnerConfig | None = None, teacher_gamma: float = 0.9, rl: RLGateConfig | None = None):
        for run in runs:
            if run.heuristic not in HEURISTICS:
                raise ValueError(f"unknown heuristic '{run.heuristic}'; choose one of {HEURISTICS}")
            if run.oracle not in ORACLES:
                raise ValueError(f"unknown oracle '{run.oracle}'; choose one of {ORACLES}")
        self.scenario = scenario
        self.runs = runs
        self.schedule = schedule or Schedule()
        self.teacher_gamma = teacher_gamma
        self.seeds = torch.tensor([r.seed for r in runs], dtype=torch.int64)
        self.rl_config = rl or RLGateConfig()
        self.learner = make_learner(len(scenario.control.states), len(scenario.actions), [r.seed for r in runs], learner)
        kinds = torch.tensor([HEURISTICS.index(r.heuristic) for r in runs])
        present = {r.heuristic for r in runs}
        modules = {name: self._heuristic_module(name) for name in HEURISTICS if name in present}
        self.gate = QueryGate(modules, kinds, torch.tensor([r.at_test for r in runs]), torch.tensor([r.budget for r in runs]))
        self.learns = torch.tensor([r.heuristic != "random" for r in runs])
        self.selector = ActionSelector(torch.tensor([r.heuristic == "random" for r in runs]), CounterRNG(self.seeds))
        self.policy = TensorDictSequential(
            TensorDictModule(
                self.learner,
                in_keys=["control_state", "last_action", "failure", "action_mask", "is_init"],
                out_keys=[("learner", "probs"), ("learner", "output"), ("learner", "action")],
            ),
            self.gate,
            self.selector,
        )

    def _heuristic_module(self, name: str):
        if name in ("none", "random"):
            return NeverQuery()
        if name == "always":
            return AlwaysQuery()
        beta = torch.tensor([r.beta for r in self.runs])
        if name == "entropy":
            return EntropyGate(beta)
        if name == "util":
            return UtilityGate(beta)
        cls = DQNGate if self.rl_config.variant == "dqn" else RLGate
        extra = {"seed": int(self.seeds[0])} if cls is DQNGate else {}
        return cls(
            len(self.scenario.control.states), len(self.runs), self.rl_config, **extra,
            query_cost=torch.tensor([r.query_cost for r in self.runs]),
            rng=CounterRNG(self.seeds), epsilon=torch.tensor([r.epsilon for r in self.runs]),
        )

    def make_env(self, copies: int) -> TransformedEnv:
        n = len(self.runs) * copies
        base = SharedAutomataEnv(self.scenario, batch_size=n)
        oracle = OracleTransform(
            self.scenario,
            kind=torch.tensor([ORACLES.index(r.oracle) for r in self.runs]).repeat_interleave(copies),
            error_rate=torch.tensor([r.error_rate for r in self.runs]).repeat_interleave(copies),
            gamma=self.teacher_gamma,
        )
        return TransformedEnv(base, Compose(InitTracker(), oracle))

    def _reseed(self, env: TransformedEnv, phase: str, copies: int) -> None:
        env.base_env.set_stream_keys(_stream(self.seeds, f"{phase}/env", copies))
        env.transform[-1].set_stream_keys(_stream(self.seeds, f"{phase}/oracle", copies))
        self.selector.rng.reseed(_stream(self.seeds, f"{phase}/random", copies))
        self.selector.copies = copies
        if "rl" in self.gate.heuristics:
            self.gate.heuristics["rl"].explore.rng.reseed(_stream(self.seeds, f"{phase}/rl", copies))

    def _execute(self, env: TransformedEnv, steps: int, train: bool, on_step: Callable | None = None):
        """One execution (of every copy): returns failures and queries per copy."""
        td = env.reset()
        failures = torch.zeros(env.batch_size, dtype=torch.long)
        queries = torch.zeros(env.batch_size, dtype=torch.long)
        for _ in range(steps):
            td = self.policy(td)
            td = env.step(td)
            if train:
                self.learner.learn(td["action"], td["action_mask"], td["next", "failure"], self.learns)
                if "rl" in self.gate.heuristics:
                    self.gate.heuristics["rl"].learn(td, self.gate.kind == HEURISTICS.index("rl"))
            failures += td["next", "failure"].long()
            queries += td["gate", "query"].long()
            if on_step is not None:
                on_step(td)
            td = td["next"]
        return failures, queries

    def train(self, progress: Callable[[int], None] | None = None) -> list[RunResult]:
        env = self.make_env(1)
        self._reseed(env, "train", 1)
        self.learner.rng.reseed(_stream(self.seeds, "train/learner"))
        results = [RunResult() for _ in self.runs]
        self.train_results_so_far = results
        steps_per_epoch = sum(self.schedule.lengths())
        for epoch in range(self.schedule.epochs):
            epoch_failures = torch.zeros(len(self.runs))
            epoch_queries = torch.zeros(len(self.runs))
            for length in self.schedule.lengths():
                self.learner.begin(1, train=True)
                self.gate.begin(1, testing=False)
                failures, queries = self._execute(env, length, train=True)
                epoch_failures += failures
                epoch_queries += queries
            for r, result in enumerate(results):
                result.train_failure_pct_per_epoch.append(100.0 * float(epoch_failures[r]) / steps_per_epoch)
                result.train_queries_per_epoch.append(float(epoch_queries[r]))
            if progress is not None:
                progress(epoch)
        self.train_results = results
        return results

    @torch.no_grad()
    def test(self) -> list[RunResult]:
        copies = self.schedule.test_executions
        env = self.make_env(copies)
        self._reseed(env, "test", copies)
        self.learner.begin(copies, keys=_stream(self.seeds, "test/learner", copies), train=False)
        self.gate.begin(copies, testing=True)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            failures, queries = self._execute(env, self.schedule.test_steps, train=False)
        per_exec = 100.0 * failures.view(len(self.runs), copies).double() / self.schedule.test_steps
        queries = queries.view(len(self.runs), copies).double()
        results = getattr(self, "train_results", [RunResult() for _ in self.runs])
        for r, result in enumerate(results):
            result.test_failure_pct = float(per_exec[r].mean())
            result.test_queries_per_execution = float(queries[r].mean())
            result.test_failure_pct_per_execution = per_exec[r].tolist()
        return results
