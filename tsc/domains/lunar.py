"""The Lunar Lander domain (SPEC §2.6): the operator flies gymnasium's
``LunarLander-v3``, the control restricts its fuel. One episode of up to 200 steps
per epoch, test episodes with the frozen learner, rewards and outcomes."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

import torch

from tsc.domains import Domain, Report, ReportRow
from tsc.oracles import restriction_answer_tables
from tsc.rng import derive_keys, stream_id
from tsc.scenarios import ScenarioError
from tsc.stats import seed_std
from tsc.trainer import Execution, RunSpec, Trainer


@dataclass
class LunarScenario:
    """Lunar Lander shared control. ``operator``: the black box, ``heuristic``
    (gymnasium's pilot), ``laggy`` or ``noisy`` (``operator_p``: their probability,
    default 0.8 / 0.15); ``edges``: the discretisation's bin edges per coordinate
    (4 edges: 5 bins; coordinates not named keep the default, 5 equal-width bins over
    gymnasium's observation space); ``render``: save a test episode as a GIF."""

    kind: str = "lunar"
    name: str = "lunar"
    operator: str = "heuristic"
    operator_p: Optional[float] = None
    episode_steps: int = 200
    test_episodes: int = 5
    edges: Dict[str, List[float]] = field(default_factory=dict)
    render: bool = False


def restriction_oracle_tables(num_states: int) -> torch.Tensor:
    """Teacher = expert here (SPEC §2.6): inject iff the operator fires; the adversary
    answers the opposite. The black box's state is 1 when the operator fires an engine,
    0 when it idles. One answer table per oracle of ``ORACLES``:
    ``[oracle, control_state, black_box_state, action]``."""
    fires = torch.eye(2, dtype=torch.bool)  # [black_box_state, control_action]: inject iff fires
    return restriction_answer_tables(fires, fires, num_states)


class LunarTrainer(Trainer):
    def __init__(self, scenario: LunarScenario, runs: list[RunSpec], schedule=None, learner=None, rl=None):
        from tsc.envs.lunar import checked_edges, operator_p

        self.scenario = scenario
        self.edges = checked_edges(scenario.edges)
        self.operator_p = operator_p(scenario.operator, scenario.operator_p)  # fails early on a bad operator
        self.num_states = math.prod(len(e) + 1 for e in self.edges.values())
        self.num_actions = 2
        self.frames: list = []
        super().__init__(runs, schedule, learner, rl)

    @property
    def oracle_tables(self) -> torch.Tensor:
        return restriction_oracle_tables(self.num_states)

    def names(self) -> dict[str, list[str]]:
        return {"actions": ["withhold", "inject"], "black_box_states": ["idle", "fires"], "control_states": []}

    def landers(self, copies: int, phase: str):
        from tsc.envs.lunar import LunarSharedEnv, Operator

        n = len(self.runs) * copies
        render = phase == "test" and self.scenario.render
        base = LunarSharedEnv(n, Operator(self.scenario.operator, self.scenario.operator_p, n),
                              max_steps=self.scenario.episode_steps, render_first=render)
        if render:
            self.render_env = base
        return base

    def make_env(self, copies: int, phase: str):
        from torchrl.envs import Compose, InitTracker, TransformedEnv

        from tsc.envs.lunar import DiscretizeTransform
        from tsc.envs.oracle import OracleTransform

        oracle = OracleTransform(self.oracle_tables, kind=self.oracle_kinds().repeat_interleave(copies),
                                 error_rate=self.per_copy([r.error_rate for r in self.runs], copies))
        return TransformedEnv(self.landers(copies, phase), Compose(InitTracker(), DiscretizeTransform(self.edges), oracle))

    def plain_env(self, copies: int, phase: str) -> "LunarSteps":
        return LunarSteps(self.landers(copies, phase), self.edges)

    def fused_loop(self, on_step):
        from tsc import fused

        return fused.fused_loop(self, fused.FusedStepLoop, on_step)

    def begin_execution(self, env, phase: str, index: int) -> None:
        """Seed every lander's episode from its run's seed, the phase and the episode."""
        copies = env.batch_size[0] // len(self.runs)
        keys = derive_keys(self.seeds.repeat_interleave(copies), stream_id(f"{phase}/episode"), index,
                           torch.arange(copies).repeat(len(self.runs)))
        env.set_episode_seeds((keys & 0x7FFFFFFF).tolist())

    def train_lengths(self) -> list[int]:
        return [self.scenario.episode_steps]

    def test_size(self) -> tuple[int, int]:
        return self.scenario.test_episodes, self.scenario.episode_steps

    def test(self, on_step=None):
        """Test; with ``render`` also keep the frames of the first lander's episode,
        each with what the pilot and the control did on it."""
        self.frames = []
        if not self.scenario.render:
            return super().test(on_step=on_step)
        from tsc.envs.lunar import annotate

        alive = [True]

        def grab(td):
            if alive[0]:
                queried = bool(td["gate", "query"][0])
                self.frames.append(annotate(self.render_env.render_first(), int(td["black_box", "action"][0]),
                                            int(td["action"][0]), queried, bool(td["next", "failure"][0])))
                alive[0] = not bool(td["next", "done"][0])
            if on_step is not None:
                on_step(td)

        return super().test(on_step=grab)

    def summarise_test(self, out: Execution, copies: int) -> None:
        super().summarise_test(out, copies)
        shape = (len(self.runs), copies)
        for r, result in enumerate(self.train_results):
            result.test_outcomes = {
                "landed": int(out.landed.view(shape)[r].sum()),
                "crashed": int((out.terminated & ~out.landed).view(shape)[r].sum()),
                "timed_out": int((~out.terminated).view(shape)[r].sum()),
            }


class LunarSteps:
    """The landers for the fused loop: the same env, stepped with plain tensors
    (the discretised state, whether the operator fires) instead of TensorDicts."""

    def __init__(self, env, edges: dict[str, list[float]]):
        from tsc.envs.lunar import NOOP, DiscretizeTransform

        self.env = env
        self.noop = NOOP
        self.discretize = DiscretizeTransform(edges)
        self.batch_size = env.batch_size
        self.set_stream_keys = env.set_stream_keys
        self.set_episode_seeds = env.set_episode_seeds

    def _seen(self, seen: dict) -> dict[str, torch.Tensor]:
        self.wanted = seen["wanted"]
        return {"control_state": self.discretize.state_of(seen["observation"]),
                "black_box_state": (self.wanted != self.noop).long(),
                "mask": torch.ones(self.batch_size[0], 2, dtype=torch.bool)}

    def reset(self) -> dict[str, torch.Tensor]:
        self.steps = torch.zeros(self.batch_size[0], dtype=torch.long)
        return self._seen(self.env.start())

    def step(self, action: torch.Tensor) -> dict[str, torch.Tensor]:
        self.steps = self.steps + 1
        out = self.env.advance(action, self.wanted, self.steps)
        return {**self._seen(out), "recorded": action, "failure": ~out["success"], "reward": out["reward"],
                "terminated": out["terminated"], "done": out["terminated"] | out["truncated"], "landed": out["landed"]}

    def close(self) -> None:
        self.env.close()


class LunarDomain(Domain):
    kind = "lunar"
    schema = LunarScenario
    report = Report(kind="lunar", name="table2", title="Lunar Lander, teacher", paper="table2", columns=(
        "No Oracle", "Random", "Always Train", "Always Train+Test", "Entropy Train", "Util Train", "RL Train"), rows=(
        ReportRow("Failure rate (%)", "test/failure_pct", paper="failure_pct"),
        # the paper counts training use (its Always Train has 200)
        ReportRow("Oracle use (len=200)", "train/queries_per_200_steps", paper="oracle_uses_per_200"),
        ReportRow("Total reward", "test/total_reward", paper="total_reward"),
        ReportRow("Oracle use at test (len=200)", "test/queries_per_200_steps", plot=False),
    ))

    def parse(self, raw: dict[str, Any], name: str, where: str) -> LunarScenario:
        from tsc.envs.lunar import checked_edges, operator_p

        known = set(LunarScenario.__dataclass_fields__)
        scenario = LunarScenario(**{k: v for k, v in raw.items() if k in known})
        for name in ("episode_steps", "test_episodes"):
            if getattr(scenario, name) < 1:
                raise ScenarioError(f"{where}: scenario.{name}={getattr(scenario, name)} must be >= 1")
        try:
            operator_p(scenario.operator, scenario.operator_p)
            checked_edges(scenario.edges)
        except ValueError as err:
            raise ScenarioError(f"{where}: {err}") from None
        return scenario

    def make_trainer(self, scenarios: list[LunarScenario], runs: list[RunSpec], cfg) -> LunarTrainer:
        return LunarTrainer(scenarios[0], runs, cfg.schedule, cfg.learner, rl=cfg.heuristic.rl_config())

    def describe(self, scenario: LunarScenario) -> dict[str, Any]:
        from tsc.envs.lunar import checked_edges, operator_p

        return {"operator": scenario.operator, "operator_p": operator_p(scenario.operator, scenario.operator_p),
                "episode_steps": scenario.episode_steps, "test_episodes": scenario.test_episodes,
                "edges": checked_edges(scenario.edges)}

    def metrics(self, results: list, scenario) -> dict[str, Any]:
        """Table II's quantities: reward, oracle uses per 200 steps, episode outcomes."""
        reward = [r.test_total_reward for r in results]
        uses = [r.test_queries_per_200_steps for r in results]
        outcomes = {k: sum(r.test_outcomes[k] for r in results) for k in ("landed", "crashed", "timed_out")}
        train_uses = [200.0 * sum(r.train_queries_per_epoch) / max(sum(r.train_steps_per_epoch), 1.0) for r in results]
        return {
            "test/total_reward": sum(reward) / len(reward), "test/total_reward_std": seed_std(reward),
            "test/total_reward_per_seed": reward,
            "test/queries_per_200_steps": sum(uses) / len(uses), "test/queries_per_200_steps_std": seed_std(uses),
            "test/queries_per_execution_std": seed_std([r.test_queries_per_execution for r in results]),
            "test/outcomes": outcomes,
            "train/queries_per_200_steps": sum(train_uses) / len(train_uses),
            "train/queries_per_200_steps_std": seed_std(train_uses),
        }

    def gifs(self, trainer: LunarTrainer, scenario: LunarScenario, first: bool) -> dict[str, list]:
        return {"test_episode.gif": trainer.frames} if scenario.render and first else {}


DOMAIN = LunarDomain()

