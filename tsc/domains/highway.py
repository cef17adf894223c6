"""The lane-change domain (the paper's Example 1) on the real highway-env:
the driver (the black box) changes lanes at its own times, the vehicle (the
control) allows or restricts each change. One episode of up to ``episode_steps``
decisions (one a second) per epoch, test episodes with the frozen learner; crashes,
lane changes made and restricted, returns.

Needs the optional extra ``highway`` (``pip install -e '.[highway]'``); this module
imports highway-env only through :mod:`tsc.envs.highway`, inside the functions that
build the road."""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import torch

from tsc.domains import Report, ReportRow
from tsc.domains.episodes import EpisodeDomain, EpisodeTrainer
from tsc.oracles.tables import restriction_answer_tables
from tsc.scenarios import ScenarioError
from tsc.core import Execution
from tsc.runs import RunSpec

MISSING = "scenario=highway needs highway-env: pip install -e '.[highway]'"


@dataclass
class HighwayScenario:
    """Lane changes on highway-env's ``highway-fast-v0``. ``driver``: the black box,
    ``impatient`` (changes lanes whenever a leader slows it, without a look in the
    mirror), ``cautious`` (MOBIL) or ``careless`` (a random lane change with
    probability ``driver_p``, default 0.2); ``lanes``, ``vehicles``, ``density``: the
    traffic (highway-env's ``lanes_count``, ``vehicles_count``, ``vehicles_density``);
    ``min_gap`` [m], ``min_ttc`` [s]: the teacher's safety criterion; ``edges``: the
    bins of the control's view of the signalled lane (``front_gap``,
    ``front_closing``, ``rear_gap``, ``rear_closing``); ``render``: save a test
    episode as a GIF; ``simulation_frequency``: highway-env's simulation steps per
    decision (5, highway-fast's; fewer cost less per decision, a coarser simulation
    and other numbers); ``fast_traffic``: step the roads through tsc's faster
    copies of highway-env's hot methods (:mod:`tsc.envs.fast_traffic`: the same
    traffic, bit for bit, about 3-4 times the decisions per second; false: highway-env
    untouched)."""

    kind: str = "highway"
    name: str = "highway"  # the scenario's name in the run's config and the report
    driver: str = "impatient"
    driver_p: Optional[float] = None
    lanes: int = 3
    vehicles: int = 8
    density: float = 1.5
    episode_steps: int = 30
    test_episodes: int = 10
    min_gap: float = 5.0
    min_ttc: float = 3.0
    edges: Dict[str, List[float]] = field(default_factory=dict)
    render: bool = False
    simulation_frequency: int = 5
    fast_traffic: bool = True


def restriction_oracle_tables(num_states: int) -> torch.Tensor:
    """One answer table per name of :data:`tsc.core.TABLES` (``[table, control_state,
    black_box_state, action]``). The black box's state is 1 when the driver wants an
    unsafe lane change. The teacher, who sees the traffic, allows iff the wanted
    action is safe; the expert, who knows only the driver, allows whatever it wants;
    the adversary answers the opposite of the teacher."""
    from tsc.envs.highway import ALLOW, RESTRICT

    teacher = torch.zeros(2, 2, dtype=torch.bool)  # [black_box_state, control_action]
    teacher[0, ALLOW] = teacher[1, RESTRICT] = True
    expert = torch.zeros(2, 2, dtype=torch.bool)
    expert[:, ALLOW] = True
    return restriction_answer_tables(teacher, expert, num_states)


class HighwayTrainer(EpisodeTrainer):
    frame_repeat = 8  # write_gif keeps every other frame at 25 per second: a decision shows for 0.16 s

    def __init__(self, scenario: HighwayScenario, runs: list[RunSpec], schedule=None, learner=None, **kwargs):
        if importlib.util.find_spec("highway_env") is None:
            raise ImportError(MISSING)
        from tsc.envs.highway import GapTransform, HighwaySharedEnv, driver_p

        self.scenario = scenario
        self.env_class = HighwaySharedEnv
        driver_p(scenario.driver, scenario.driver_p)  # fails early on a bad driver
        super().__init__(GapTransform(scenario.edges), runs, schedule, learner, **kwargs)

    @property
    def oracle_tables(self) -> torch.Tensor:
        return restriction_oracle_tables(self.num_states)

    def names(self) -> dict[str, list[str]]:
        return {"actions": ["restrict", "allow"], "black_box_states": ["safe", "unsafe lane change"],
                "control_states": self.transform.state_names()}

    def episodes(self, n: int, phase: str):
        """``n`` highways, each with its ego vehicle."""
        from tsc.envs.highway import Driver, HighwaySharedEnv, SafetyCriterion

        s = self.scenario
        return HighwaySharedEnv(n, Driver(s.driver, s.driver_p), SafetyCriterion(s.min_gap, s.min_ttc),
                                lanes=s.lanes, vehicles=s.vehicles, density=s.density, max_steps=s.episode_steps,
                                render_first=phase == "test" and s.render, workers=self.env_workers,
                                simulation_frequency=s.simulation_frequency, fast_traffic=s.fast_traffic)

    def summarise_test(self, out: Execution, copies: int) -> None:
        """Adds, per run, the test's counts: episodes that crashed or ran to the step
        limit, its steps, and the lane changes made and restricted in them."""
        super().summarise_test(out, copies)
        shape = (len(self.runs), copies)
        env = self.test_env
        for r, result in enumerate(self.train_results):
            result.test_outcomes = {
                "crashed": int(out.terminated.view(shape)[r].sum()),
                "timed_out": int((~out.terminated).view(shape)[r].sum()),
                "steps": int(out.steps.view(shape)[r].sum()),
                "lane_changes": int(env.lane_changes.view(shape)[r].sum()),
                "restricted": int(env.restricted.view(shape)[r].sum()),
            }


def _per_100(counts: list[dict], key: str, per: str) -> list[float]:
    return [100.0 * c[key] / max(c[per], 1) for c in counts]


class HighwayDomain(EpisodeDomain):
    kind = "highway"
    schema = HighwayScenario
    trainer = HighwayTrainer
    report = Report(name="highway", title="Lane changes (highway-env)", columns=(
        "No Oracle", "Random", "Always Train", "Always Train+Test", "Entropy Train", "Util Train", "RL Train"), rows=(
        ReportRow("Failure rate (%)", "test/failure_pct"),
        ReportRow("Crashes per 100 episodes", "test/crashes_per_100_episodes"),
        ReportRow("Lane changes made per 100 steps", "test/lane_changes_per_100_steps"),
        ReportRow("Lane changes restricted per 100 steps", "test/restricted_per_100_steps"),
        ReportRow("Oracle use (len=200)", "train/queries_per_200_steps"),
        ReportRow("Return", "test/total_reward"),
        ReportRow("Oracle use at test (len=200)", "test/queries_per_200_steps", plot=False),
    ), failure=ReportRow("Crashes per 100 test episodes", "test/crashes_per_100_episodes"))

    counts = ("episode_steps", "test_episodes", "lanes", "vehicles", "simulation_frequency")

    def parse(self, raw: dict[str, Any], name: str, where: str) -> HighwayScenario:
        if importlib.util.find_spec("highway_env") is None:
            raise ScenarioError(f"{where}: {MISSING}")
        return super().parse(raw, name, where)

    def check(self, scenario: HighwayScenario) -> None:
        from tsc.envs.highway import PERCEPTION_DISTANCE, check_traffic, checked_gap_edges, driver_p

        check_traffic(scenario.lanes, scenario.vehicles, scenario.density, scenario.simulation_frequency)
        if not 0 <= scenario.min_gap <= PERCEPTION_DISTANCE:
            raise ValueError(f"scenario.min_gap={scenario.min_gap} is outside [0, {PERCEPTION_DISTANCE:g}] m (a "
                             "bumper-to-bumper gap; up to what the ego's sensors see)")
        if not 0 < scenario.min_ttc < math.inf:
            raise ValueError(f"scenario.min_ttc={scenario.min_ttc} must be > 0 s and finite")
        driver_p(scenario.driver, scenario.driver_p)
        checked_gap_edges(scenario.edges)

    def control_size(self, scenario: HighwayScenario) -> tuple[int, int]:
        from tsc.envs.highway import checked_gap_edges

        # the gap bins of a signalled lane change, and one state for no signal (GapTransform)
        return 1 + math.prod(len(e) + 1 for e in checked_gap_edges(scenario.edges).values()), 2  # restrict, allow

    def describe(self, scenario: HighwayScenario) -> dict[str, Any]:
        from tsc.envs.highway import checked_gap_edges, driver_p

        return {"driver": scenario.driver, "driver_p": driver_p(scenario.driver, scenario.driver_p),
                "lanes": scenario.lanes, "vehicles": scenario.vehicles, "density": scenario.density,
                "episode_steps": scenario.episode_steps, "test_episodes": scenario.test_episodes,
                "min_gap": scenario.min_gap, "min_ttc": scenario.min_ttc, "edges": checked_gap_edges(scenario.edges),
                **({"simulation_frequency": scenario.simulation_frequency}  # said only where it is not the default's
                   if scenario.simulation_frequency != HighwayScenario.simulation_frequency else {})}

    def per_seed(self, results: list, scenario: HighwayScenario) -> dict[str, list[float]]:
        """Also crashes per 100 test episodes, lane changes made and restricted per
        100 test steps."""
        counts = [r.test_outcomes for r in results]
        return {"test/crashes_per_100_episodes": [100.0 * c["crashed"] / scenario.test_episodes for c in counts],
                "test/lane_changes_per_100_steps": _per_100(counts, "lane_changes", "steps"),
                "test/restricted_per_100_steps": _per_100(counts, "restricted", "steps"),
                **super().per_seed(results, scenario)}


DOMAIN = HighwayDomain()
