"""A gymnasium domain of one module, small enough to break one hook at a time.

A walker on a line moves one step right when it walks; its black box wants to walk
or to stay, at random; the control restricts (the walker stays) or allows. The
scenario's ``broken`` names the hook that returns what the hooks' contract does not
allow (tests/test_domain_hooks.py): ``float_state``, ``column_state`` ([n, 1]),
``no_success``, ``raw_tables``, ``control_state`` (out of range), ``no_seen_from``
(a hook left out); empty: none.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch

from tsc.domains import Report, ReportRow
from tsc.domains.episodes import EpisodeDomain, EpisodeTrainer
from tsc.envs.episodes import ControlStateTransform, EpisodeEnv
from tsc.oracles.tables import restriction_answer_tables

RESTRICT, ALLOW = 0, 1
STAY, WALK = 0, 1
SPAN = 6  # positions 0..5; the episode ends at 5


@dataclass
class WalkScenario:
    kind: str = "tests.toy_episodes"
    name: str = "walk"
    episode_steps: int = 8
    test_episodes: int = 2
    render: bool = False
    broken: str = ""


class Walk(gym.Env):
    observation_space = gym.spaces.Box(0.0, SPAN, (1,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.integers(0, 3))
        return np.array([self.x], dtype=np.float32), {}

    def step(self, action):
        self.x += action
        return np.array([self.x], dtype=np.float32), 1.0, self.x >= SPAN - 1, False, {}


class Walker(EpisodeEnv):
    """Every hook but ``seen_from``."""

    control_actions = ("restrict", "allow")
    black_box_actions = 2
    black_box_states = 2  # 1: it wants to walk
    observation_shape = (1,)

    def __init__(self, n: int, max_steps: int, workers: int = 1):
        super().__init__(n, lambda mode: Walk(), None, max_steps, workers=workers)

    def _seen(self, out: dict) -> dict[str, torch.Tensor]:
        return {"observation": torch.as_tensor(out["observation"]), "wanted": (self.rng.uniform() < 0.5).long()}

    def start(self, reset=None) -> dict[str, torch.Tensor]:
        return self._seen(self.reset_copies(reset=reset))

    def advance(self, control, seen, steps, active=None) -> dict[str, torch.Tensor]:
        wanted = seen["wanted"]
        executed = torch.where(control == RESTRICT, STAY, wanted)
        out = self.step_copies(executed, active)
        return {**self._seen(out), "executed": executed, "success": (control == ALLOW) | (wanted == STAY),
                "reward": torch.as_tensor(out["reward"], dtype=torch.float32),
                "terminated": torch.as_tensor(out["terminated"]),
                "truncated": torch.as_tensor(out["truncated"]) | (steps >= self.max_steps)}

    def black_box_state(self, seen) -> torch.Tensor:
        return seen["wanted"]


class WalkEnv(Walker):
    def seen_from(self, tensordict) -> dict[str, torch.Tensor]:
        return {"wanted": tensordict["black_box", "action"]}


class FloatState(WalkEnv):
    def black_box_state(self, seen):
        return seen["wanted"].float()


class ColumnState(WalkEnv):
    def black_box_state(self, seen):
        return seen["wanted"].unsqueeze(-1)


class NoSuccess(WalkEnv):
    def advance(self, control, seen, steps, active=None):
        out = super().advance(control, seen, steps, active)
        del out["success"]
        return out


ENVS = {"float_state": FloatState, "column_state": ColumnState, "no_success": NoSuccess, "no_seen_from": Walker}


class Position(ControlStateTransform):
    num_states = SPAN

    def __init__(self, shift: int = 0):
        super().__init__(in_keys=["observation"])
        self.shift = shift

    def state_of(self, observation):
        return observation[..., 0].long() + self.shift


class WalkTrainer(EpisodeTrainer):
    def __init__(self, scenario: WalkScenario, runs, schedule=None, learner=None, **kwargs):
        self.scenario = scenario
        self.env_class = ENVS.get(scenario.broken, WalkEnv)
        super().__init__(Position(SPAN if scenario.broken == "control_state" else 0), runs, schedule, learner,
                         **kwargs)

    @property
    def oracle_tables(self) -> torch.Tensor:
        if self.scenario.broken == "raw_tables":
            return torch.ones(3, 2, dtype=torch.bool)
        teacher = torch.tensor([[False, True], [True, True]])  # [black-box state, control action]
        return restriction_answer_tables(teacher, torch.ones(2, 2, dtype=torch.bool), self.num_states)

    def names(self) -> dict[str, list[str]]:
        return {"actions": list(WalkEnv.control_actions), "black_box_states": ["stay", "walk"], "control_states": []}

    def episodes(self, n: int, phase: str):
        return self.env_class(n, self.scenario.episode_steps, workers=self.env_workers)


class WalkDomain(EpisodeDomain):
    kind = "tests.toy_episodes"
    schema = WalkScenario
    trainer = WalkTrainer
    report = Report(name="walk", rows=(ReportRow("Failure rate (%)", "test/failure_pct"),))


DOMAIN = WalkDomain()
