"""The Lunar Lander domain's trainer (SPEC §2.6): one episode of up to 200 steps per
epoch, test episodes with the frozen learner, rewards and outcomes."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
from torchrl.envs import Compose, InitTracker, TransformedEnv

from tsc.envs.lunar import DEFAULT_EDGES, DiscretizeTransform, LunarSharedEnv, Operator
from tsc.learner import LearnerConfig
from tsc.oracles import ORACLES, OracleTransform
from tsc.rl_gate import RLGateConfig
from tsc.rng import derive_keys, stream_id
from tsc.trainer import Execution, RunSpec, Schedule, Trainer


@dataclass
class LunarScenario:
    """The Lunar Lander scenario: operator model, episode and test sizes, bins."""

    name: str = "lunar"
    operator: str = "heuristic"
    operator_p: float | None = None
    episode_steps: int = 200
    test_episodes: int = 5
    edges: dict[str, list[float]] = field(default_factory=lambda: {k: list(v) for k, v in DEFAULT_EDGES.items()})
    render: bool = False


def restriction_oracle_tables(num_states: int) -> torch.Tensor:
    """Teacher = expert here (SPEC §2.6): inject iff the operator fires. The black
    box's state is 1 when the operator fires an engine, 0 when it idles. One
    answer table per oracle of ``ORACLES``: ``[oracle, control_state, black_box_state, action]``."""
    fires = torch.eye(2, dtype=torch.bool)  # [black_box_state, control_action]: inject iff fires
    return fires.expand(len(ORACLES), num_states, 2, 2)


class LunarTrainer(Trainer):
    def __init__(self, scenario: LunarScenario, runs: list[RunSpec], schedule: Schedule | None = None,
                 learner: LearnerConfig | None = None, rl: RLGateConfig | None = None):
        self.scenario = scenario
        self.discretize = DiscretizeTransform(scenario.edges)
        Operator(scenario.operator, scenario.operator_p)  # fail early on a bad operator
        self.num_states = self.discretize.num_states
        self.num_actions = 2
        self.frames: list = []
        super().__init__(runs, schedule, learner, rl)

    def make_env(self, copies: int, phase: str) -> TransformedEnv:
        n = len(self.runs) * copies
        render = phase == "test" and self.scenario.render
        base = LunarSharedEnv(n, Operator(self.scenario.operator, self.scenario.operator_p, n),
                              max_steps=self.scenario.episode_steps, render_first=render)
        if render:
            self.render_env = base
        oracle = OracleTransform(restriction_oracle_tables(self.num_states), kind=self.per_copy([ORACLES.index(r.oracle) for r in self.runs], copies),
                                 error_rate=self.per_copy([r.error_rate for r in self.runs], copies))
        return TransformedEnv(base, Compose(InitTracker(), DiscretizeTransform(self.scenario.edges), oracle))

    def begin_execution(self, env: TransformedEnv, phase: str, index: int) -> None:
        """Seed every lander's episode from its run's seed, the phase and the episode."""
        copies = env.batch_size[0] // len(self.runs)
        keys = derive_keys(self.seeds.repeat_interleave(copies), stream_id(f"{phase}/episode"), index,
                           torch.arange(copies).repeat(len(self.runs)))
        env.base_env.set_episode_seeds((keys & 0x7FFFFFFF).tolist())

    def train_lengths(self) -> list[int]:
        return [self.scenario.episode_steps]

    def test_size(self) -> tuple[int, int]:
        return self.scenario.test_episodes, self.scenario.episode_steps

    def test(self, on_step=None):
        """Test; with ``render`` also keep the frames of the first lander's episode."""
        self.frames = []
        if not self.scenario.render:
            return super().test(on_step=on_step)
        alive = [True]

        def grab(td):
            if alive[0]:
                self.frames.append(self.render_env.render_first())
                alive[0] = not bool(td["next", "done"][0])
            if on_step is not None:
                on_step(td)

        return super().test(on_step=grab)

    def summarise_test(self, env: TransformedEnv, out: Execution, copies: int) -> None:
        super().summarise_test(env, out, copies)
        shape = (len(self.runs), copies)
        for r, result in enumerate(self.train_results):
            result.test_outcomes = {
                "landed": int(out.landed.view(shape)[r].sum()),
                "crashed": int((out.terminated & ~out.landed).view(shape)[r].sum()),
                "timed_out": int((~out.terminated).view(shape)[r].sum()),
            }


def lunar_scenario_from(raw: dict[str, Any]) -> LunarScenario:
    known = set(LunarScenario.__dataclass_fields__)
    fields = {k: v for k, v in raw.items() if k in known}
    scenario = LunarScenario(**fields)
    if scenario.episode_steps < 1 or scenario.test_episodes < 0:
        raise ValueError("scenario.episode_steps must be >= 1 and scenario.test_episodes >= 0")
    return scenario

