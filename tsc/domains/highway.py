"""The lane-change domain (the paper's Example 1, SPEC §4) on the real highway-env:
the driver (the black box) changes lanes at its own times, the vehicle (the
control) allows or restricts each change. One episode of up to ``episode_steps``
decisions (one a second) per epoch, test episodes with the frozen learner; crashes,
lane changes made and restricted, returns.

Needs the optional extra ``highway`` (``pip install -e '.[highway]'``); this module
imports highway-env only through :mod:`tsc.envs.highway`, inside the functions that
build the road."""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import torch

from tsc.domains import Domain, Report, ReportRow
from tsc.oracles import restriction_answer_tables
from tsc.rng import derive_keys, stream_id
from tsc.scenarios import ScenarioError
from tsc.stats import seed_std
from tsc.trainer import Execution, RunSpec, Trainer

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
    episode as a GIF."""

    kind: str = "highway"
    name: str = "highway"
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


def restriction_oracle_tables(num_states: int) -> torch.Tensor:
    """One answer table per oracle of ``ORACLES`` (``[oracle, control_state,
    black_box_state, action]``). The black box's state is 1 when the driver wants an
    unsafe lane change. The teacher, who sees the traffic, allows iff the wanted
    action is safe; the expert, who knows only the driver, allows whatever it wants;
    the adversary answers the opposite of the teacher; a person's table (never read:
    a person answers) allows both."""
    from tsc.envs.highway import ALLOW, RESTRICT

    teacher = torch.zeros(2, 2, dtype=torch.bool)  # [black_box_state, control_action]
    teacher[0, ALLOW] = teacher[1, RESTRICT] = True
    expert = torch.zeros(2, 2, dtype=torch.bool)
    expert[:, ALLOW] = True
    return restriction_answer_tables(teacher, expert, num_states)


class HighwayTrainer(Trainer):
    def __init__(self, scenario: HighwayScenario, runs: list[RunSpec], schedule=None, learner=None, rl=None):
        if importlib.util.find_spec("highway_env") is None:
            raise ImportError(MISSING)
        from tsc.envs.highway import GapTransform, driver_p

        self.scenario = scenario
        driver_p(scenario.driver, scenario.driver_p)  # fails early on a bad driver
        self.transform = GapTransform(scenario.edges)
        self.num_states = self.transform.num_states
        self.num_actions = 2
        self.frames: list = []
        super().__init__(runs, schedule, learner, rl)

    @property
    def oracle_tables(self) -> torch.Tensor:
        return restriction_oracle_tables(self.num_states)

    def names(self) -> dict[str, list[str]]:
        return {"actions": ["restrict", "allow"], "black_box_states": ["safe", "unsafe lane change"],
                "control_states": self.transform.state_names()}

    def highways(self, copies: int, phase: str):
        """The base env: ``copies`` highways per run, each with its ego vehicle; the
        test's is kept for its lane-change counts and frames."""
        from tsc.envs.highway import Driver, HighwaySharedEnv, SafetyCriterion

        s = self.scenario
        n = len(self.runs) * copies
        render = phase == "test" and s.render
        base = HighwaySharedEnv(n, Driver(s.driver, s.driver_p, n), SafetyCriterion(s.min_gap, s.min_ttc),
                                lanes=s.lanes, vehicles=s.vehicles, density=s.density, max_steps=s.episode_steps,
                                render_first=render)
        if phase == "test":
            self.test_env = base
        return base

    def make_env(self, copies: int, phase: str):
        from torchrl.envs import Compose, InitTracker, TransformedEnv

        from tsc.envs.highway import GapTransform
        from tsc.envs.oracle import OracleTransform

        oracle = OracleTransform(self.oracle_tables, kind=self.oracle_kinds().repeat_interleave(copies),
                                 error_rate=self.per_copy([r.error_rate for r in self.runs], copies))
        return TransformedEnv(self.highways(copies, phase), Compose(InitTracker(), GapTransform(self.scenario.edges), oracle))

    def plain_env(self, copies: int, phase: str) -> "HighwaySteps":
        return HighwaySteps(self.highways(copies, phase), self.transform)

    def fused_loop(self, on_step):
        from tsc import fused

        return fused.fused_loop(self, fused.FusedStepLoop, on_step)

    def begin_execution(self, env, phase: str, index: int) -> None:
        """Seed every copy's traffic from its run's seed, the phase and the episode."""
        copies = env.batch_size[0] // len(self.runs)
        keys = derive_keys(self.seeds.repeat_interleave(copies), stream_id(f"{phase}/episode"), index,
                           torch.arange(copies).repeat(len(self.runs)))
        env.set_episode_seeds((keys & 0x7FFFFFFF).tolist())

    def train_lengths(self) -> list[int]:
        return [self.scenario.episode_steps]

    def test_size(self) -> tuple[int, int]:
        return self.scenario.test_episodes, self.scenario.episode_steps

    def test(self, on_step=None):
        """Test; with ``render`` also keep the frames of the first copy's episode."""
        self.frames = []
        if not self.scenario.render:
            return super().test(on_step=on_step)
        alive = [True]

        def grab(td):
            if alive[0]:
                # write_gif keeps every other frame at 25 per second: 8 copies show a decision for 0.16 s
                self.frames += [self.test_env.render_first()] * 8
                alive[0] = not bool(td["next", "done"][0])
            if on_step is not None:
                on_step(td)

        return super().test(on_step=grab)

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


class HighwaySteps:
    """The highways for the fused loop: the same env, stepped with plain tensors (the
    discretised state, whether the wanted action is unsafe) instead of TensorDicts."""

    def __init__(self, env, transform):
        self.env = env
        self.transform = transform
        self.batch_size = env.batch_size
        self.set_stream_keys = env.set_stream_keys
        self.set_episode_seeds = env.set_episode_seeds

    def _seen(self, seen: dict) -> dict[str, torch.Tensor]:
        self.wanted, self.unsafe = seen["wanted"], seen["unsafe"]
        return {"control_state": self.transform.state_of(seen["observation"], seen["signal"]),
                "black_box_state": self.unsafe.long(), "mask": torch.ones(self.batch_size[0], 2, dtype=torch.bool)}

    def reset(self) -> dict[str, torch.Tensor]:
        self.steps = torch.zeros(self.batch_size[0], dtype=torch.long)
        return self._seen(self.env.start())

    def step(self, action: torch.Tensor) -> dict[str, torch.Tensor]:
        self.steps = self.steps + 1
        out = self.env.advance(action, self.wanted, self.unsafe, self.steps)
        return {**self._seen(out), "recorded": action, "failure": ~out["success"], "reward": out["reward"],
                "terminated": out["terminated"], "done": out["terminated"] | out["truncated"],
                "landed": torch.zeros_like(out["terminated"])}

    def close(self) -> None:
        self.env.close()


def _per_100(counts: list[dict], key: str, per: str) -> list[float]:
    return [100.0 * c[key] / max(c[per], 1) for c in counts]


class HighwayDomain(Domain):
    kind = "highway"
    schema = HighwayScenario
    report = Report(kind="highway", name="highway", title="Lane changes (highway-env)", columns=(
        "No Oracle", "Random", "Always Train", "Always Train+Test", "Entropy Train", "Util Train", "RL Train"), rows=(
        ReportRow("Failure rate (%)", "test/failure_pct"),
        ReportRow("Crashes per 100 episodes", "test/crashes_per_100_episodes"),
        ReportRow("Lane changes made per 100 steps", "test/lane_changes_per_100_steps"),
        ReportRow("Lane changes restricted per 100 steps", "test/restricted_per_100_steps"),
        ReportRow("Oracle use (len=200)", "train/queries_per_200_steps"),
        ReportRow("Return", "test/total_reward"),
        ReportRow("Oracle use at test (len=200)", "test/queries_per_200_steps", plot=False),
    ))

    def parse(self, raw: dict[str, Any], name: str, where: str) -> HighwayScenario:
        if importlib.util.find_spec("highway_env") is None:
            raise ScenarioError(f"{where}: {MISSING}")
        from tsc.envs.highway import checked_gap_edges, driver_p

        known = set(HighwayScenario.__dataclass_fields__)
        scenario = HighwayScenario(**{k: v for k, v in raw.items() if k in known})
        for field_name in ("episode_steps", "test_episodes", "lanes", "vehicles"):
            if getattr(scenario, field_name) < 1:
                raise ScenarioError(f"{where}: scenario.{field_name}={getattr(scenario, field_name)} must be >= 1")
        for field_name in ("density", "min_ttc"):
            if getattr(scenario, field_name) <= 0:
                raise ScenarioError(f"{where}: scenario.{field_name}={getattr(scenario, field_name)} must be > 0")
        try:
            driver_p(scenario.driver, scenario.driver_p)
            checked_gap_edges(scenario.edges)
        except ValueError as err:
            raise ScenarioError(f"{where}: {err}") from None
        return scenario

    def make_trainer(self, scenarios: list[HighwayScenario], runs: list[RunSpec], cfg) -> HighwayTrainer:
        return HighwayTrainer(scenarios[0], runs, cfg.schedule, cfg.learner, rl=cfg.heuristic.rl_config())

    def describe(self, scenario: HighwayScenario) -> dict[str, Any]:
        from tsc.envs.highway import checked_gap_edges, driver_p

        return {"driver": scenario.driver, "driver_p": driver_p(scenario.driver, scenario.driver_p),
                "lanes": scenario.lanes, "vehicles": scenario.vehicles, "density": scenario.density,
                "episode_steps": scenario.episode_steps, "test_episodes": scenario.test_episodes,
                "min_gap": scenario.min_gap, "min_ttc": scenario.min_ttc, "edges": checked_gap_edges(scenario.edges)}

    def metrics(self, results: list, scenario: HighwayScenario) -> dict[str, Any]:
        """Per seed, then mean and sample std: crashes per 100 test episodes, lane
        changes made and restricted per 100 test steps, return, oracle uses per 200
        steps (training and test); and the test's counts summed over seeds."""
        counts = [r.test_outcomes for r in results]
        per_seed = {
            "test/crashes_per_100_episodes": [100.0 * c["crashed"] / scenario.test_episodes for c in counts],
            "test/lane_changes_per_100_steps": _per_100(counts, "lane_changes", "steps"),
            "test/restricted_per_100_steps": _per_100(counts, "restricted", "steps"),
            "test/total_reward": [r.test_total_reward for r in results],
            "test/queries_per_200_steps": [r.test_queries_per_200_steps for r in results],
            "train/queries_per_200_steps": [200.0 * sum(r.train_queries_per_epoch) / max(sum(r.train_steps_per_epoch), 1.0)
                                            for r in results],
        }
        out: dict[str, Any] = {"test/outcomes": {k: sum(c[k] for c in counts) for k in counts[0]},
                               "test/queries_per_execution_std": seed_std([r.test_queries_per_execution for r in results])}
        for key, values in per_seed.items():
            out.update({key: sum(values) / len(values), f"{key}_std": seed_std(values), f"{key}_per_seed": values})
        return out

    def gifs(self, trainer: HighwayTrainer, scenario: HighwayScenario, first: bool) -> dict[str, list]:
        return {"test_episode.gif": trainer.frames} if scenario.render and first else {}


DOMAIN = HighwayDomain()
