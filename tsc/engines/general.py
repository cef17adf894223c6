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

from tsc.core import Execution, RunResult, stream
from tsc.gates import ActionSelector, QueryGate
from tsc.oracles import OracleContext
from tsc.oracles.panel import PanelOracle
from tsc.rng import CounterRNG


class GeneralLoop:
    """Every gate's and oracle's reference module (:meth:`tsc.gates.Gate.module`,
    :meth:`tsc.oracles.Oracle.module`) on TorchRL's env and transforms."""

    def __init__(self, trainer):
        self.trainer = trainer
        table = trainer.table
        gates = {name: gate.module(trainer.gate_context(name)) for name, gate in table.gates.items()}
        self.gate = QueryGate(gates, table.gate_index, table.at_test, table.budget)
        self.selector = ActionSelector(table.uniform, CounterRNG(table.seed))
        self.panel = None
        if trainer.trust is not None:
            self.panel = PanelOracle(trainer.panels, trainer.oracle_tables,
                                     table.values("oracle", "error_rate", "float32"), trainer.trust, trainer.asked,
                                     table.seed)
        context = OracleContext(table, trainer.names(), trainer.person)
        oracles = [oracle.module(context) for oracle in table.oracles.values()]
        self.oracles = [module for module in oracles if module is not None]
        self.policy = TensorDictSequential(
            TensorDictModule(
                trainer.learner,
                in_keys=[trainer.learner.observation_key, "last_action", "failure", "action_mask", "is_init"],
                out_keys=[("learner", "probs"), ("learner", "output"), ("learner", "action")],
            ),
            self.gate,
            *([self.panel] if self.panel is not None else []),
            *self.oracles,
            self.selector,
        )
        # the streams the gates' and oracles' modules draw from, by name
        self.streams = [(name, rng) for module in (*gates.values(), *self.oracles)
                        for name, rng in getattr(module, "streams", {}).items()]
        self.learning = [(index, module) for index, module in enumerate(gates.values()) if hasattr(module, "learn")]

    def reseed(self, env, phase: str, copies: int) -> None:
        """Restart every random stream from keys of (run seed, ``phase``, copy).

        Called before every execution with the execution's index in ``phase``, so a
        run's draws never depend on how many steps other runs of its batch took
        (Lunar Lander episodes end at different steps)."""
        seeds = self.trainer.seeds
        env.base_env.set_stream_keys(stream(seeds, f"{phase}/env", copies))
        env.transform[-1].set_stream_keys(stream(seeds, f"{phase}/oracle", copies))
        self.reseed_policy(phase, copies)

    def reseed_policy(self, phase: str, copies: int) -> None:
        """Restart the policy's streams (the learner's, the gates', the oracles' modules')."""
        seeds = self.trainer.seeds
        self.trainer.learner.rng.reseed(stream(seeds, f"{phase}/learner", copies))
        self.selector.rng.reseed(stream(seeds, f"{phase}/random", copies))
        self.selector.set_copies(copies)
        for name, rng in self.streams:
            rng.reseed(stream(seeds, f"{phase}/{name}", copies))
        if self.panel is not None:
            self.panel.rng.reseed(stream(seeds, f"{phase}/panel", copies))

    def begin(self, copies: int, phase: str, execution: int) -> None:
        """A new execution: every module's per-execution state restarts."""
        testing = phase == "test"
        self.trainer.learner.begin(copies, train=not testing)
        self.gate.begin(copies, testing=testing)
        if self.panel is not None:
            self.panel.begin(copies, testing=testing)
        for module in self.oracles:
            if hasattr(module, "begin"):
                module.begin(copies, phase, execution)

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
        reports_landing = "landed" in env.observation_spec.keys()
        skip_finished = not self.trainer.reads_finished_copies(on_step)
        for _ in range(steps):
            if self.panel is not None:
                self.panel.running = alive  # a finished copy's queries count for nothing
            td = self.policy(td)
            if skip_finished and not alive.all():
                td.set("_step", alive)  # TorchRL's partial steps: an env that can leaves the finished copies be
            td = env.step(td)
            if train:  # on the recorded action: case 3 records one of the control's own
                learner.learn(td["next", "last_action"], td["action_mask"], td["next", "failure"],
                              self.trainer.table.learns & alive)
                for index, module in self.learning:
                    module.learn(td, self.gate.uses(index) & alive)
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
                    self.begin(1, "train", index)
                    index += 1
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
            self.begin(copies, "test", 0)
            self.reseed(env, "test", copies)
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                out = self.execute(env, steps, train=False, on_step=on_step)
            t.summarise_test(out, copies)
        finally:
            env.close()
        return t.train_results
