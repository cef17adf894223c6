"""A domain template: copy this file next to your scenario files, rename it, and
change what it says (the docs' "Adding a domain" page walks through it).

The example: gymnasium's ``MountainCar-v0`` under the restriction protocol. The
black box is a driver who pushes the car the way it rolls (and, with probability
``driver_p``, any way at all); the control is a push limiter, {restrict, allow}:
a restricted push becomes "no push". A step succeeds iff the control restricts
exactly the pushes against the car's motion, which waste energy. The teacher (who
sees the driver's wish and the car) knows which those are; the expert (who knows
only the driver) allows every push. The control sees the car's position and
velocity, binned, its last action and whether that step failed.

Use it as it is with ``python -m tsc.train --config-dir <this folder> scenario=my_scenario``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List

import gymnasium as gym
import torch

from tsc.domains import Report, ReportRow
from tsc.domains.episodes import EpisodeDomain, EpisodeTrainer
from tsc.envs.episodes import ControlStateTransform, EpisodeEnv
from tsc.oracles.tables import restriction_answer_tables

RESTRICT, ALLOW = 0, 1
LEFT, NO_PUSH, RIGHT = 0, 1, 2  # MountainCar-v0's actions


@dataclass
class MyScenario:
    """The scenario file's fields (typed: a typo or a wrong type fails at composition)."""

    kind: str = "my_domain"  # the module's name: the scenario files name it
    name: str = ""
    driver_p: float = 0.1  # the driver's random pushes
    episode_steps: int = 200
    test_episodes: int = 3
    edges: Dict[str, List[float]] = field(default_factory=lambda: {"position": [-0.9, -0.5, -0.1, 0.3]})
    render: bool = False


class Driver:
    """The black box: push the way the car rolls; with probability ``p`` push at
    random. It draws from the env's stream (two draws a step)."""

    def __init__(self, p: float):
        self.p = p

    def __call__(self, observation: torch.Tensor, rng) -> torch.Tensor:
        rolls = torch.where(observation[:, 1] >= 0, RIGHT, LEFT)
        random = rng.choice(torch.ones(len(observation), 3, dtype=torch.bool))
        return torch.where(rng.uniform() < self.p, random, rolls)


class MyEnv(EpisodeEnv):
    """``N`` cars; the control's action is {restrict, allow}."""

    control_actions = ("restrict", "allow")
    black_box_actions = 3
    black_box_states = 2  # 1: the driver pushes against the car's motion
    observation_shape = (2,)  # position, velocity

    def __init__(self, n: int, driver: Driver, max_steps: int, render_first: bool = False, workers: int = 1):
        super().__init__(n, lambda mode: gym.make("MountainCar-v0", render_mode=mode), driver, max_steps, render_first,
                         workers)

    def _seen(self, out: dict) -> dict[str, torch.Tensor]:
        observation = torch.as_tensor(out["observation"], dtype=torch.float32)
        return {"observation": observation, "wanted": self.black_box(observation, self.rng)}

    def start(self, reset=None) -> dict[str, torch.Tensor]:
        return self._seen(self.reset_copies(reset=reset))  # the copies of reset (None: all) start an episode

    def advance(self, control: torch.Tensor, seen: dict, steps: torch.Tensor, active=None) -> dict[str, torch.Tensor]:
        wanted = seen["wanted"]
        executed = torch.where(control == RESTRICT, NO_PUSH, wanted)
        success = (control == ALLOW) == (self.black_box_state(seen) == 0)
        out = self.step_copies(executed, active)  # the copies still running (active), in env_workers processes
        return {**self._seen(out), "executed": executed, "success": success,
                "reward": torch.as_tensor(out["reward"], dtype=torch.float32),
                "terminated": torch.as_tensor(out["terminated"]),
                "truncated": torch.as_tensor(out["truncated"]) | (steps >= self.max_steps)}

    def seen_from(self, tensordict) -> dict[str, torch.Tensor]:
        return {"wanted": tensordict["black_box", "action"], "observation": tensordict["observation"]}

    def black_box_state(self, seen: dict) -> torch.Tensor:
        velocity = seen["observation"][:, 1]
        against = ((seen["wanted"] == LEFT) & (velocity > 0)) | ((seen["wanted"] == RIGHT) & (velocity < 0))
        return against.long()


class MyView(ControlStateTransform):
    """The control's discrete view: the position's bin and the sign of the velocity."""

    def __init__(self, edges: Dict[str, List[float]]):
        super().__init__(in_keys=["observation"])
        self.edges = torch.tensor(edges["position"], dtype=torch.float32)
        self.num_states = 2 * (len(self.edges) + 1)

    def state_of(self, observation: torch.Tensor) -> torch.Tensor:
        position = torch.bucketize(observation[..., 0].contiguous(), self.edges)
        return 2 * position + (observation[..., 1] >= 0).long()


class MyTrainer(EpisodeTrainer):
    env_class = MyEnv

    def __init__(self, scenario: MyScenario, runs, schedule=None, learner=None, **kwargs):
        self.scenario = scenario
        super().__init__(MyView(scenario.edges), runs, schedule, learner, **kwargs)

    @property
    def oracle_tables(self) -> torch.Tensor:
        """The teacher allows iff the push is not against the motion; the expert allows every push."""
        teacher = torch.tensor([[False, True], [True, False]])  # [black-box state, control action]
        expert = torch.tensor([[False, True], [False, True]])
        return restriction_answer_tables(teacher, expert, self.num_states)

    def names(self) -> dict[str, list[str]]:
        return {"actions": list(MyEnv.control_actions), "black_box_states": ["with the motion", "against it"],
                "control_states": [str(k) for k in range(self.num_states)]}

    def episodes(self, n: int, phase: str) -> MyEnv:
        return MyEnv(n, Driver(self.scenario.driver_p), self.scenario.episode_steps,
                     render_first=phase == "test" and self.scenario.render, workers=self.env_workers)


class MyDomain(EpisodeDomain):
    kind = "my_domain"
    schema = MyScenario
    trainer = MyTrainer
    report = Report(name="my_domain", title="Mountain car, push limiter", rows=(
        ReportRow("Failure rate (%)", "test/failure_pct"),
        ReportRow("Oracle use (len=200)", "train/queries_per_200_steps"),
        ReportRow("Return", "test/total_reward"),
    ))

    def check(self, scenario: MyScenario) -> None:
        if not 0.0 <= scenario.driver_p <= 1.0:
            raise ValueError(f"scenario.driver_p={scenario.driver_p} is outside [0, 1]")
        if list(scenario.edges.get("position", [])) != sorted(scenario.edges.get("position", [])):
            raise ValueError("scenario.edges.position must be an increasing list")

    def describe(self, scenario: MyScenario) -> dict[str, Any]:
        return {"driver_p": scenario.driver_p, "episode_steps": scenario.episode_steps,
                "test_episodes": scenario.test_episodes}


DOMAIN = MyDomain()
