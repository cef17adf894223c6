"""The general loop: a batch's executions stepped through TorchRL pieces.

Each step runs the policy — the learner (a ``TensorDictModule``), the query gate
and the action selector — on the env's tensordict, then the domain's
``TransformedEnv.step`` (the oracle's answer is injected by a Transform), then the
learner's and the RL gate's updates. Any domain, learner, gate or oracle written in
Python runs here; rollouts are recorded from its tensordicts.
"""

from __future__ import annotations

from typing import Callable

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tsc.core import HEURISTICS, PEOPLE, Execution, RunResult, stream
from tsc.heuristics import ActionSelector, AlwaysQuery, EntropyGate, NeverQuery, QueryGate, UtilityGate
from tsc.panel import PanelOracle
from tsc.people import PersonOracle, PersonSettings
from tsc.rl_gate import RLGate
from tsc.rng import CounterRNG


class GeneralLoop:
    def __init__(self, trainer):
        self.trainer = trainer
        runs, table = trainer.runs, trainer.table
        present = {r.heuristic for r in runs}
        modules = {name: self._heuristic_module(name) for name in HEURISTICS if name in present}
        self.gate = QueryGate(modules, table.heuristic, table.at_test, table.budget)
        self.selector = ActionSelector(table.uniform, CounterRNG(table.seed))
        self.panel = None
        if trainer.trust is not None:
            self.panel = PanelOracle(trainer.panels, trainer.oracle_tables, table.error_rate, trainer.trust,
                                     trainer.asked, table.seed)
        self.person = None
        if any(r.oracle in PEOPLE for r in runs):
            self.person = PersonOracle(torch.tensor([r.oracle in PEOPLE for r in runs]), [r.seed for r in runs],
                                       trainer.names(), trainer.person or PersonSettings())
        self.policy = TensorDictSequential(
            TensorDictModule(
                trainer.learner,
                in_keys=[trainer.learner.observation_key, "last_action", "failure", "action_mask", "is_init"],
                out_keys=[("learner", "probs"), ("learner", "output"), ("learner", "action")],
            ),
            self.gate,
            *([self.panel] if self.panel is not None else []),
            *([self.person] if self.person is not None else []),
            self.selector,
        )

    def _heuristic_module(self, name: str):
        t = self.trainer
        if name in ("none", "random"):
            return NeverQuery()
        if name == "always":
            return AlwaysQuery()
        if name == "entropy":
            return EntropyGate(t.table.beta)
        if name == "util":
            return UtilityGate(t.table.beta, t.table.weighted, getattr(t.learner, "action_weights", None))
        if t.dqn_gate is not None:  # the trainer's: its network is part of what the batch learns
            return t.dqn_gate
        return RLGate(t.num_states, len(t.runs), t.rl_config, query_cost=t.table.query_cost, rng=CounterRNG(t.seeds),
                      epsilon=t.table.epsilon, q_table=t.q_table)

    def reseed(self, env, phase: str, copies: int) -> None:
        """Restart every random stream from keys of (run seed, ``phase``, copy).

        Called before every execution with the execution's index in ``phase``, so a
        run's draws never depend on how many steps other runs of its batch took
        (Lunar Lander episodes end at different steps)."""
        seeds = self.trainer.seeds
        self.trainer.learner.rng.reseed(stream(seeds, f"{phase}/learner", copies))
        env.base_env.set_stream_keys(stream(seeds, f"{phase}/env", copies))
        env.transform[-1].set_stream_keys(stream(seeds, f"{phase}/oracle", copies))
        self.selector.rng.reseed(stream(seeds, f"{phase}/random", copies))
        self.selector.set_copies(copies)
        if "rl" in self.gate.heuristics:
            self.gate.heuristics["rl"].explore.rng.reseed(stream(seeds, f"{phase}/rl", copies))
        if self.panel is not None:
            self.panel.rng.reseed(stream(seeds, f"{phase}/panel", copies))

    def execute(self, env, steps: int, train: bool, on_step: Callable | None = None) -> Execution:
        """One execution of every copy; a copy that reaches ``done`` stops counting."""
        learner = self.trainer.learner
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
        skip_finished = not self.trainer.reads_finished_copies(on_step)
        for _ in range(steps):
            td = self.policy(td)
            if skip_finished and not alive.all():
                td.set("_step", alive)  # TorchRL's partial steps: an env that can leaves the finished copies be
            td = env.step(td)
            if train:  # on the recorded action: case 3 records one of the control's own
                learner.learn(td["next", "last_action"], td["action_mask"], td["next", "failure"],
                              self.trainer.table.learns & alive)
                if rl is not None:
                    rl.learn(td, (self.gate.kind == HEURISTICS.index("rl")) & alive)
                if self.panel is not None:
                    self.panel.observe(td["next", "failure"], alive)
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
        if train and self.panel is not None:
            self.panel.end()
        return Execution(failures, queries, taken, reward, terminated, landed)

    def train(self, progress: Callable[[int], None] | None = None, on_step: Callable | None = None) -> list[RunResult]:
        t = self.trainer
        env = t.make_env(1, "train")
        results = t.train_results = [RunResult() for _ in t.runs]
        try:
            index = 0
            for epoch in range(t.schedule.epochs):
                failures = torch.zeros(len(t.runs))
                queries = torch.zeros(len(t.runs))
                steps = torch.zeros(len(t.runs))
                for length in t.train_lengths():
                    t.begin_execution(env.base_env, "train", index)
                    self.reseed(env, f"train/{index}", 1)
                    index += 1
                    t.learner.begin(1, train=True)
                    self.gate.begin(1, testing=False)
                    if self.panel is not None:
                        self.panel.begin(1, testing=False)
                    if self.person is not None:
                        self.person.begin(1, "train", index - 1)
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
                t.end_epoch(results, failures.tolist(), queries.tolist(), steps.tolist())
                if progress is not None:
                    progress(epoch)
        finally:
            env.close()
        return results

    @torch.no_grad()
    def test(self, on_step: Callable | None = None) -> list[RunResult]:
        t = self.trainer
        copies, steps = t.test_size()
        env = t.make_env(copies, "test")
        try:
            t.begin_execution(env.base_env, "test", 0)
            t.learner.begin(copies, train=False)
            self.reseed(env, "test", copies)
            self.gate.begin(copies, testing=True)
            if self.panel is not None:
                self.panel.begin(copies, testing=True)
            if self.person is not None:
                self.person.begin(copies, "test", 0)
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                out = self.execute(env, steps, train=False, on_step=on_step)
            t.summarise_test(out, copies)
        finally:
            env.close()
        return t.train_results
