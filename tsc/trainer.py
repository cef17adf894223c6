"""Training and testing a batch of runs.

A *run* is one seed of one configuration (oracle, heuristic, thresholds). All runs
of a batch share the domain, the learner and the schedule and step in lock-step,
each with its own environment copies, learner parameters, gate state and random
streams, so a run's numbers do not depend on which other runs share its batch.

A :class:`Trainer` holds what a batch learns (the learner, its gates' learned state
such as the RL gate's Q-table, the panels' trust) and its domain's hooks; a loop runs it, the one
:func:`tsc.engines.choose` picks for the batch (a native loop where the domain
declares one that fits, else the general TorchRL loop).
"""

from __future__ import annotations

from typing import Any, Callable

import torch

from tsc import engines
from tsc.config import Schedule
from tsc.contract import check_oracle_tables
from tsc.core import MAX_MEMBERS, Execution, RunResult, trust_means
from tsc.gates import GateContext
from tsc.learners import LearnerLayout, learner_for
from tsc.runs import RunSpec, RunTable

__all__ = ["Trainer"]


class Trainer:
    """Learner and gate state for a batch of runs; domains supply the env.

    A domain's trainer sets ``num_states`` (its control states: the discrete view
    the Iosti learner and the tabular RL gate read; None if it has none),
    ``num_actions``, ``observation_size`` (its observation vector's length, or None:
    the control sees only its discrete state) and ``native_loop`` (the native loop
    shape its steps fit: ``"agreement"``, ``"steps"`` or None)."""

    num_states: int | None
    num_actions: int
    observation_size: int | None = None
    native_loop: str | None = None

    def __init__(self, runs: list[RunSpec], schedule: Schedule | None = None, learner: Any = None,
                 run_states: list[int] | None = None, run_offsets: list[int] | None = None, person: Any = None,
                 loop: str = "auto"):
        """``learner``: the learner plug-in's config (None: the default learner);
        ``run_states``, ``run_offsets``: each run's control states in a batch of
        several scenarios (default: all of them, from 0); ``person``: where a
        person's answers come from and go (:class:`tsc.people.PersonSettings`);
        ``loop``: ``auto`` or ``general`` (:mod:`tsc.engines`)."""
        self.runs = runs
        self.schedule = schedule or Schedule()
        self.table = RunTable(runs)
        self.seeds = self.table.seed
        self.person = person
        self.loop_choice = loop
        self.learner_plugin = learner_for(getattr(learner, "name", None))
        self.learner_cfg = learner if learner is not None else self.learner_plugin.schema()
        states = None if self.num_states is None else (run_states or [self.num_states] * len(runs))
        layout = LearnerLayout(seeds=[r.seed for r in runs], num_actions=self.num_actions, num_states=states,
                               offsets=run_offsets or [0] * len(runs), observation_size=self.observation_size,
                               action_names=self.names()["actions"])
        self.learner = self.learner_plugin.make(self.learner_cfg, layout)
        # what each gate learns (the RL gate's Q-table), shared by every loop
        self.gate_state: dict[str, dict[str, Any]] = {}
        for name, gate in self.table.gates.items():
            state = gate.make_state(self.gate_context(name))
            if state is not None:
                self.gate_state[name] = state
        # each panel member's trust (successes, failures after following it) and queries, shared by every loop
        self.panels = [r.oracle_plugin.panel(r.oracle) for r in runs]
        panels = any(p is not None for p in self.panels)
        self.trust = torch.zeros(len(runs), MAX_MEMBERS, 2) if panels else None
        self.asked = torch.zeros(len(runs), MAX_MEMBERS, dtype=torch.long) if panels else None
        self.train_results = [RunResult() for _ in runs]
        self.loops: dict[str, Any] = {}  # the loops built so far, by engine (the general loop's gates keep state)

    def gate_context(self, name: str) -> GateContext:
        """What the gate ``name``'s modules get from this batch."""
        return GateContext(self.table, self.num_states, self.num_actions,
                           getattr(self.learner, "action_weights", None), self.gate_state.get(name))

    def learned_tensors(self) -> list[torch.Tensor]:
        """Every tensor the batch learns, each with a leading run dimension (checked for NaN)."""
        gates = [t for name, state in self.gate_state.items() for t in self.table.gates[name].learned_tensors(state)]
        return [*self.learner.learned_tensors(), *gates]

    def names(self) -> dict[str, list[str]]:
        """Names of actions and states, for people and rollout readers."""
        return {"actions": [str(a) for a in range(self.num_actions)], "control_states": [], "black_box_states": []}

    def oracle_kinds(self) -> torch.Tensor:
        """Each run's answer table, an index into :data:`tsc.core.TABLES` (a panel's:
        its first member's, never read)."""
        return torch.tensor([r.oracle_plugin.answer_table(r.oracle) for r in self.runs])

    def end_epoch(self, results: list[RunResult], failures: list, queries: list, steps: list) -> None:
        """After each training epoch, in every loop: each run's failures, queries and
        steps in it, and the panels' trust so far."""
        for result, f, q, n in zip(results, failures, queries, steps):
            result.train_failure_pct_per_epoch.append(100.0 * f / max(n, 1))
            result.train_queries_per_epoch.append(float(q))
            result.train_steps_per_epoch.append(float(n))
        if self.trust is not None:
            for r, result in enumerate(results):
                if self.panels[r] is not None:
                    result.train_trust_per_epoch.append(trust_means(self.trust[r, :len(self.panels[r].members)]).tolist())

    def reads_finished_copies(self, on_step: Callable | None) -> bool:
        """Whether this batch reads a copy's steps after its execution ended (a copy
        whose episode ended early), so the copy must go on stepping as gymnasium
        autoresets it: a per-step callback (rollouts keep every copy's steps), a gate
        or an oracle that says it does (the DQN gate's replay buffer takes every copy's
        steps; a person is asked about it). Otherwise the loops step only the copies
        still running, with the same numbers."""
        return (on_step is not None
                or any(g.reads_finished_copies(self.gate_context(n)) for n, g in self.table.gates.items())
                or any(o.reads_finished_copies() for o in self.table.oracles.values()))

    def oracle_transform(self, copies: int):
        """The runs' oracles as a TorchRL transform over ``copies`` copies per run."""
        from tsc.envs.oracle import OracleTransform

        return OracleTransform(self.oracle_tables, kind=self.oracle_kinds().repeat_interleave(copies),
                               error_rate=self.table.values("oracle", "error_rate", "float32").repeat_interleave(copies))

    # -- domain hooks ---------------------------------------------------------
    @property
    def oracle_tables(self) -> torch.Tensor:
        """The answer sets of every table of :data:`tsc.core.TABLES`, ``[table, control
        state, black-box state, action]`` (bool)."""
        raise NotImplementedError

    def make_env(self, copies: int, phase: str):
        """A TorchRL env of ``copies`` copies per run (the general loop's)."""
        raise NotImplementedError

    def begin_execution(self, env, phase: str, index: int) -> None:
        """Called before each execution with the base env (the gymnasium domains seed
        their episodes here)."""

    def train_lengths(self) -> list[int]:
        return self.schedule.lengths()

    def test_size(self) -> tuple[int, int]:
        return self.schedule.test_executions, self.schedule.test_steps

    # -- running ----------------------------------------------------------------
    def loop(self, on_step: Callable | None = None):
        """The loop :func:`tsc.engines.choose` picks for this batch, built once."""
        engine = engines.choose(self, on_step)
        if engine.name not in self.loops:
            check_oracle_tables(self)  # both loops index them, the native one unchecked
            self.loops[engine.name] = engine.build(self)
        return self.loops[engine.name]

    def train(self, progress: Callable[[int], None] | None = None, on_step: Callable | None = None) -> list[RunResult]:
        """The training schedule; ``progress(epoch)`` after each epoch, ``on_step(td)``
        after each step (the general loop's tensordict)."""
        return self.loop(on_step).train(progress, on_step)

    @torch.no_grad()
    def test(self, on_step: Callable | None = None) -> list[RunResult]:
        """The frozen learner's test; fills the test fields of :attr:`train_results`."""
        return self.loop(on_step).test(on_step)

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
