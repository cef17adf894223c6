"""The Lunar Lander domain: the operator flies gymnasium's
``LunarLander-v3``, the control restricts its fuel. One episode of up to 200 steps
per epoch, test episodes with the frozen learner, rewards and outcomes."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import torch

from tsc.domains import Report, ReportRow
from tsc.domains.episodes import EpisodeDomain, EpisodeTrainer
from tsc.oracles.tables import restriction_answer_tables
from tsc.core import Execution
from tsc.runs import RunSpec


@dataclass
class LunarScenario:
    """Lunar Lander shared control. ``operator``: the black box, ``heuristic``
    (gymnasium's pilot), ``laggy`` or ``noisy`` (``operator_p``: their probability,
    default 0.8 / 0.15); ``edges``: the discretisation's bin edges per coordinate
    (4 edges: 5 bins; coordinates not named keep the default, 5 equal-width bins over
    gymnasium's observation space); ``render``: save a test episode as a GIF."""

    kind: str = "lunar"
    name: str = "lunar"  # the scenario's name in the run's config and the report
    operator: str = "heuristic"
    operator_p: Optional[float] = None
    episode_steps: int = 200
    test_episodes: int = 5
    edges: Dict[str, List[float]] = field(default_factory=dict)
    render: bool = False


def restriction_oracle_tables(num_states: int) -> torch.Tensor:
    """Teacher = expert here: inject iff the operator fires; the adversary
    answers the opposite. The black box's state is 1 when the operator fires an engine,
    0 when it idles. One answer table per name of :data:`tsc.core.TABLES`:
    ``[table, control_state, black_box_state, action]``."""
    fires = torch.eye(2, dtype=torch.bool)  # [black_box_state, control_action]: inject iff fires
    return restriction_answer_tables(fires, fires, num_states)


class LunarTrainer(EpisodeTrainer):
    def __init__(self, scenario: LunarScenario, runs: list[RunSpec], schedule=None, learner=None, **kwargs):
        from tsc.envs.lunar import DiscretizeTransform, LunarSharedEnv, operator_p

        self.scenario = scenario
        self.env_class = LunarSharedEnv
        operator_p(scenario.operator, scenario.operator_p)  # fails early on a bad operator
        super().__init__(DiscretizeTransform(scenario.edges), runs, schedule, learner, **kwargs)

    @property
    def oracle_tables(self) -> torch.Tensor:
        return restriction_oracle_tables(self.num_states)

    def names(self) -> dict[str, list[str]]:
        return {"actions": ["withhold", "inject"], "black_box_states": ["idle", "fires"], "control_states": []}

    def episodes(self, n: int, phase: str):
        from tsc.envs.lunar import LunarSharedEnv, Operator

        return LunarSharedEnv(n, Operator(self.scenario.operator, self.scenario.operator_p, n),
                              max_steps=self.scenario.episode_steps, render_first=phase == "test" and self.scenario.render,
                              workers=self.env_workers)

    def frame(self, td):
        """The frame with what the pilot and the control did on it."""
        from tsc.envs.lunar import annotate

        return annotate(self.test_env.render_first(), int(td["black_box", "action"][0]), int(td["action"][0]),
                        bool(td["gate", "query"][0]), bool(td["next", "failure"][0]))

    def summarise_test(self, out: Execution, copies: int) -> None:
        super().summarise_test(out, copies)
        shape = (len(self.runs), copies)
        for r, result in enumerate(self.train_results):
            result.test_outcomes = {
                "landed": int(out.landed.view(shape)[r].sum()),
                "crashed": int((out.terminated & ~out.landed).view(shape)[r].sum()),
                "timed_out": int((~out.terminated).view(shape)[r].sum()),
            }


class LunarDomain(EpisodeDomain):
    kind = "lunar"
    schema = LunarScenario
    trainer = LunarTrainer
    # the paper's Table II: its Entropy, Util and RL columns are our training-only runs
    report = Report(name="table2", title="Lunar Lander, teacher", paper="table2",
                    paper_columns={"Entropy": "Entropy Train", "Util": "Util Train", "RL": "RL Train"}, columns=(
        "No Oracle", "Random", "Always Train", "Always Train+Test", "Entropy Train", "Util Train", "RL Train"), rows=(
        ReportRow("Failure rate (%)", "test/failure_pct", paper="failure_pct"),
        # the paper counts training use (its Always Train has 200)
        ReportRow("Oracle use (len=200)", "train/queries_per_200_steps", paper="oracle_uses_per_200"),
        ReportRow("Total reward", "test/total_reward", paper="total_reward"),
        ReportRow("Oracle use at test (len=200)", "test/queries_per_200_steps", plot=False),
    ))

    def check(self, scenario: LunarScenario) -> None:
        from tsc.envs.lunar import checked_edges, operator_p

        operator_p(scenario.operator, scenario.operator_p)
        checked_edges(scenario.edges)

    def control_size(self, scenario: LunarScenario) -> tuple[int, int]:
        from tsc.envs.lunar import checked_edges

        return math.prod(len(e) + 1 for e in checked_edges(scenario.edges).values()), 2  # withhold, inject

    def describe(self, scenario: LunarScenario) -> dict[str, Any]:
        from tsc.envs.lunar import checked_edges, operator_p

        return {"operator": scenario.operator, "operator_p": operator_p(scenario.operator, scenario.operator_p),
                "episode_steps": scenario.episode_steps, "test_episodes": scenario.test_episodes,
                "edges": checked_edges(scenario.edges)}


DOMAIN = LunarDomain()

