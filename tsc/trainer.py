"""Training and testing a batch of runs (SPEC §2.4 schedule, §2.6 for Lunar Lander).

A *run* is one seed of one configuration (oracle, heuristic, thresholds). All runs
of a batch share the domain and the schedule and step in lock-step, each with its
own environment copies, learner parameters, gate state and random streams, so a
run's numbers do not depend on which other runs share its batch.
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
from tsc.scenarios import ScenarioUnion, SharedAutomata


@dataclass
class Schedule:
    """The paper's schedule: epochs of executions of length 1..max_length, each
    ``repeats`` times; test: ``test_executions`` executions of ``test_steps`` steps.
    (Lunar Lander: one episode per epoch; its scenario sets episode and test sizes.)"""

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
    train_steps_per_epoch: list[float] = field(default_factory=list)
    test_failure_pct: float = 0.0
    test_queries_per_execution: float = 0.0
    test_queries_per_200_steps: float = 0.0
    test_total_reward: float = 0.0
    test_outcomes: dict[str, int] = field(default_factory=dict)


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
    """Learner, gate and policy for a batch of runs; domains supply the env."""

    num_states: int
    num_actions: int

    def __init__(self, runs: list[RunSpec], schedule: Schedule | None = None, learner: LearnerConfig | None = None,
                 rl: RLGateConfig | None = None):
        for run in runs:
            if run.heuristic not in HEURISTICS:
                raise ValueError(f"unknown heuristic '{run.heuristic}'; choose one of {HEURISTICS}")
            if run.oracle not in ORACLES:
                raise ValueError(f"unknown oracle '{run.oracle}'; choose one of {ORACLES}")
        self.runs = runs
        self.schedule = schedule or Schedule()
        self.seeds = torch.tensor([r.seed for r in runs], dtype=torch.int64)
        self.rl_config = rl or RLGateConfig()
        self.learner = make_learner(getattr(self, "run_states", self.num_states), self.num_actions,
                                    [r.seed for r in runs], learner, getattr(self, "run_offsets", None))
        kinds = torch.tensor([HEURISTICS.index(r.heuristic) for r in runs])
        present = {r.heuristic for r in runs}
        modules = {name: self._heuristic_module(name) for name in HEURISTICS if name in present}
        self.gate = QueryGate(modules, kinds, torch.tensor([r.at_test for r in runs]),
                              torch.tensor([r.budget for r in runs]))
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
        self.train_results = [RunResult() for _ in runs]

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
            self.num_states, len(self.runs), self.rl_config, **extra,
            query_cost=torch.tensor([r.query_cost for r in self.runs]),
            rng=CounterRNG(self.seeds), epsilon=torch.tensor([r.epsilon for r in self.runs]),
        )

    def per_copy(self, values: list, copies: int) -> torch.Tensor:
        return torch.tensor(values).repeat_interleave(copies)

    # -- domain hooks ---------------------------------------------------------
    def make_env(self, copies: int, phase: str) -> TransformedEnv:
        raise NotImplementedError

    def begin_execution(self, env: TransformedEnv, phase: str, index: int) -> None:
        """Called before each execution (Lunar Lander seeds its landers here)."""

    def train_lengths(self) -> list[int]:
        return self.schedule.lengths()

    def test_size(self) -> tuple[int, int]:
        return self.schedule.test_executions, self.schedule.test_steps

    def fused_loop(self, on_step: Callable | None):
        """The native loop for this batch (``learner.engine=fused``), or None: the
        general loop below. Domains whose steps are all native override it."""
        return None

    # -- the loop ---------------------------------------------------------------
    def reseed(self, env: TransformedEnv, phase: str, copies: int) -> None:
        """Restart every random stream from keys of (run seed, ``phase``, copy).

        Called before every execution with the execution's index in ``phase``, so a
        run's draws never depend on how many steps other runs of its batch took
        (Lunar Lander episodes end at different steps)."""
        self.learner.rng.reseed(stream(self.seeds, f"{phase}/learner", copies))
        env.base_env.set_stream_keys(stream(self.seeds, f"{phase}/env", copies))
        env.transform[-1].set_stream_keys(stream(self.seeds, f"{phase}/oracle", copies))
        self.selector.rng.reseed(stream(self.seeds, f"{phase}/random", copies))
        self.selector.set_copies(copies)
        if "rl" in self.gate.heuristics:
            self.gate.heuristics["rl"].explore.rng.reseed(stream(self.seeds, f"{phase}/rl", copies))

    def execute(self, env: TransformedEnv, steps: int, train: bool, on_step: Callable | None = None) -> Execution:
        """One execution of every copy; a copy that reaches ``done`` stops counting."""
        td = env.reset()
        n = env.batch_size[0]
        failures = torch.zeros(n, dtype=torch.long)
        queries = torch.zeros(n, dtype=torch.long)
        taken = torch.zeros(n, dtype=torch.long)
        reward = torch.zeros(n)
        alive = torch.ones(n, dtype=torch.bool)
        terminated = torch.zeros(n, dtype=torch.bool)
        landed = torch.zeros(n, dtype=torch.bool)
        rl = self.gate.heuristics["rl"] if "rl" in self.gate.heuristics else None
        reports_landing = "landed" in env.observation_spec.keys()
        for _ in range(steps):
            td = self.policy(td)
            td = env.step(td)
            if train:  # on the recorded action: case 3 records one of the control's own (SPEC §2.1)
                self.learner.learn(td["next", "last_action"], td["action_mask"], td["next", "failure"],
                                   self.learns & alive)
                if rl is not None:
                    rl.learn(td, (self.gate.kind == HEURISTICS.index("rl")) & alive)
            failures += (td["next", "failure"] & alive).long()
            queries += (td["gate", "query"] & alive).long()
            taken += alive.long()
            reward += td["next", "reward"].squeeze(-1) * alive
            if on_step is not None:
                on_step(td)
            terminated |= alive & td["next", "terminated"].squeeze(-1)
            if reports_landing:
                landed |= alive & td["next", "landed"]
            alive = alive & ~td["next", "done"].squeeze(-1)
            if not alive.any():
                break
            td = td["next"]
        return Execution(failures, queries, taken, reward, terminated, landed)

    def train(self, progress: Callable[[int], None] | None = None, on_step: Callable | None = None) -> list[RunResult]:
        loop = self.fused_loop(on_step)
        if loop is not None:
            return loop.train(progress)
        env = self.make_env(1, "train")
        results = self.train_results = [RunResult() for _ in self.runs]
        index = 0
        for epoch in range(self.schedule.epochs):
            failures = torch.zeros(len(self.runs))
            queries = torch.zeros(len(self.runs))
            steps = torch.zeros(len(self.runs))
            for length in self.train_lengths():
                self.begin_execution(env, "train", index)
                self.reseed(env, f"train/{index}", 1)
                index += 1
                self.learner.begin(1, train=True)
                self.gate.begin(1, testing=False)
                annotate = None
                if on_step is not None:
                    def annotate(td, epoch=epoch, execution=index - 1):
                        n = td.batch_size
                        td.set("epoch", torch.full(n, epoch))
                        td.set("execution", torch.full(n, execution))
                        on_step(td)
                out = self.execute(env, length, train=True, on_step=annotate)
                failures += out.failures
                queries += out.queries
                steps += out.steps
            for r, result in enumerate(results):
                result.train_failure_pct_per_epoch.append(100.0 * float(failures[r]) / max(float(steps[r]), 1.0))
                result.train_queries_per_epoch.append(float(queries[r]))
                result.train_steps_per_epoch.append(float(steps[r]))
            if progress is not None:
                progress(epoch)
        env.close()
        return results

    @torch.no_grad()
    def test(self, on_step: Callable | None = None) -> list[RunResult]:
        loop = self.fused_loop(on_step)
        if loop is not None:
            return loop.test()
        copies, steps = self.test_size()
        env = self.make_env(copies, "test")
        self.begin_execution(env, "test", 0)
        self.learner.begin(copies, train=False)
        self.reseed(env, "test", copies)
        self.gate.begin(copies, testing=True)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            out = self.execute(env, steps, train=False, on_step=on_step)
        self.summarise_test(env, out, copies)
        env.close()
        return self.train_results

    def summarise_test(self, env: TransformedEnv, out: Execution, copies: int) -> None:
        shape = (len(self.runs), copies)
        taken = out.steps.view(shape).double().clamp(min=1)
        per_exec = 100.0 * out.failures.view(shape).double() / taken
        queries = out.queries.view(shape).double()
        for r, result in enumerate(self.train_results):
            result.test_failure_pct = float(per_exec[r].mean())
            result.test_queries_per_execution = float(queries[r].mean())
            result.test_queries_per_200_steps = float((queries[r] / taken[r] * 200).mean())
            result.test_total_reward = float(out.reward.view(shape)[r].double().mean())


class AutomataTrainer(Trainer):
    """The automata domain (agreement protocol): SPEC §2.1–2.4.

    ``scenario`` is one scenario for every run, or a list with one per run: runs of
    different use cases (same action alphabet) then train in one batch over the
    disjoint union of their automata, each run in its own part, with its own input
    layout, so it computes what it computes alone."""

    def __init__(self, scenario: SharedAutomata | list[SharedAutomata], runs: list[RunSpec],
                 schedule: Schedule | None = None, learner: LearnerConfig | None = None, teacher_gamma: float = 0.9,
                 rl: RLGateConfig | None = None):
        self.initial = None
        if isinstance(scenario, list):
            parts = list({repr(s): s for s in scenario}.values())  # distinct scenarios, in order
            union = ScenarioUnion.of(parts)
            part = [[repr(p) for p in parts].index(repr(s)) for s in scenario]
            self.run_states = [len(parts[k].control.states) for k in part]
            self.run_offsets = [union.control_offset[k] for k in part]
            control, black_box = union.initial_states()
            self.initial = ([control[k] for k in part], [black_box[k] for k in part])
            scenario = union.union
        self.scenario = scenario
        self.teacher_gamma = teacher_gamma
        self.num_states = len(scenario.control.states)
        self.num_actions = len(scenario.actions)
        super().__init__(runs, schedule, learner, rl)

    def make_env(self, copies: int, phase: str = "train") -> TransformedEnv:
        initial = {}
        if self.initial is not None:
            initial = {"initial_control": self.per_copy(self.initial[0], copies),
                       "initial_black_box": self.per_copy(self.initial[1], copies)}
        base = SharedAutomataEnv(self.scenario, batch_size=len(self.runs) * copies, **initial)
        oracle = OracleTransform.for_scenario(
            self.scenario,
            kind=self.per_copy([ORACLES.index(r.oracle) for r in self.runs], copies),
            error_rate=self.per_copy([r.error_rate for r in self.runs], copies),
            gamma=self.teacher_gamma,
        )
        return TransformedEnv(base, Compose(InitTracker(), oracle))

    def fused_loop(self, on_step: Callable | None):
        from tsc import fused

        return fused.automata_loop(self, on_step)
