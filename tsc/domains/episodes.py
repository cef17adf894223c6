"""What the gymnasium domains' trainers share (Lunar Lander, lane changes): one
episode of up to ``scenario.episode_steps`` steps per epoch, ``scenario.test_episodes``
test episodes per seed, each copy's episode seeded from its run's seed, the phase and
the episode; the TorchRL env for the general loop and plain tensors for the fused
one; with ``scenario.render`` the first copy's test episode kept as frames. The
copies step in ``env_workers`` processes (1: this one); the numbers are the same.

A subclass of :class:`EpisodeTrainer` gives ``env_class`` (its
:class:`~tsc.envs.episodes.EpisodeEnv`), ``episodes(n, phase)`` (that env with ``n``
copies, stepped by :attr:`env_workers` processes) and the ``transform`` it passes up (its
:class:`~tsc.envs.episodes.ControlStateTransform`, the control's discrete view); its
:class:`EpisodeDomain` gives the scenario's checks and the extra metrics.
"""

from __future__ import annotations

from typing import Any, Callable

import torch

from tsc.contract import require_hooks
from tsc.domains import Domain
from tsc.rng import derive_keys, stream_id
from tsc.scenarios import ScenarioError
from tsc.stats import seed_std, seed_summary
from tsc.trainer import Trainer


class EpisodeTrainer(Trainer):
    frame_repeat = 1  # GIF frames per step
    native_loop = "steps"
    env_class: type  # its EpisodeEnv: the control's actions and the observation's shape

    def __init__(self, transform, runs, schedule=None, learner=None, env_workers: int = 1, **kwargs):
        require_hooks(self, EpisodeTrainer, ("episodes", "oracle_tables"))
        self.transform = transform
        self.env_workers = env_workers
        self.num_states = transform.num_states
        self.num_actions = len(self.env_class.control_actions)
        self.black_box_states = self.env_class.black_box_states  # the oracle tables' third dimension
        self.observation_size = self.env_class.feature_size
        self.frames: list = []
        super().__init__(runs, schedule, learner, **kwargs)

    def episodes(self, n: int, phase: str):
        raise NotImplementedError

    def frame(self, td) -> object:
        """The first copy's frame after the step ``td`` (the test's rollout step)."""
        return self.test_env.render_first()

    def base_env(self, copies: int, phase: str):
        """``copies`` copies per run; the test's is kept (its counts, its frames)."""
        env = self.episodes(len(self.runs) * copies, phase)
        if phase == "test":
            self.test_env = env
        return env

    def make_env(self, copies: int, phase: str):
        from torchrl.envs import Compose, InitTracker, TransformedEnv

        from tsc.envs.episodes import FeatureTransform

        return TransformedEnv(self.base_env(copies, phase),
                              Compose(InitTracker(), self.transform.clone(), FeatureTransform(self.env_class),
                                      self.oracle_transform(copies)))

    def plain_env(self, copies: int, phase: str) -> "EpisodeSteps":
        return EpisodeSteps(self.base_env(copies, phase), self.transform.of)

    def begin_execution(self, env, phase: str, index: int) -> None:
        """Seed every copy's episode from its run's seed, the phase and the episode."""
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
                self.frames += [self.frame(td)] * self.frame_repeat
                alive[0] = not bool(td["next", "done"][0])
            if on_step is not None:
                on_step(td)

        return super().test(on_step=grab)


class EpisodeSteps:
    """The copies for the fused loop: the same env, stepped with plain tensors (the
    control's state, the black box's) instead of TensorDicts."""

    def __init__(self, env, control_state: Callable[[dict], torch.Tensor]):
        self.env = env
        self.control_state = control_state
        self.batch_size = env.batch_size
        self.set_stream_keys = env.set_stream_keys
        self.set_episode_seeds = env.set_episode_seeds
        self.mask = torch.ones(self.batch_size[0], env.num_actions, dtype=torch.bool)  # every action, always

    def _seen(self, seen: dict) -> dict[str, torch.Tensor]:
        self.seen = seen
        return {"control_state": self.control_state(seen, self.batch_size),
                "black_box_state": self.env.black_box_state_checked(seen),
                "mask": self.mask}

    def reset(self) -> dict[str, torch.Tensor]:
        self.steps = torch.zeros(self.batch_size[0], dtype=torch.long)
        return self._seen(self.env.start_checked())

    def step(self, action: torch.Tensor, active: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """One step of the ``active`` copies (None: all; the others repeat their values)."""
        self.steps = self.steps + 1
        out = self.env.advance_checked(action, self.seen, self.steps, active)
        return {**self._seen(out), "recorded": action, "failure": ~out["success"], "reward": out["reward"],
                "terminated": out["terminated"], "done": out["terminated"] | out["truncated"],
                "landed": out["landed"] if "landed" in out else torch.zeros_like(out["terminated"])}

    def close(self) -> None:
        self.env.close()


class EpisodeDomain(Domain):
    """A gymnasium domain: its scenario's counts checked, its trainer built, the
    test's return per seed (mean, sample std, the seeds' values), the
    test episodes' outcomes summed over seeds, the first run's GIF."""

    trainer: type  # an EpisodeTrainer
    counts: tuple[str, ...] = ("episode_steps", "test_episodes")  # fields that must be >= 1

    def check(self, scenario) -> None:
        """The domain's own checks; a ValueError says what is wrong."""

    def parse(self, raw: dict[str, Any], name: str, where: str):
        known = set(self.schema.__dataclass_fields__)
        scenario = self.schema(**{k: v for k, v in raw.items() if k in known})
        for field_name in self.counts:
            if getattr(scenario, field_name) < 1:
                raise ScenarioError(f"{where}: scenario.{field_name}={getattr(scenario, field_name)} must be >= 1")
        try:
            self.check(scenario)
        except ValueError as err:
            raise ScenarioError(f"{where}: {err}") from None
        return scenario

    def make_trainer(self, scenarios: list, runs: list, cfg, **settings):
        return self.trainer(scenarios[0], runs, cfg.schedule, cfg.learner, env_workers=cfg.env_workers, **settings)

    def per_seed(self, results: list, scenario) -> dict[str, list[float]]:
        """The metrics with a value per seed."""
        return {
            "test/total_reward": [r.test_total_reward for r in results],
        }

    def metrics(self, results: list, scenario) -> dict[str, Any]:
        counts = [r.test_outcomes for r in results]
        out: dict[str, Any] = {"test/outcomes": {k: sum(c[k] for c in counts) for k in counts[0]},
                               "test/queries_per_execution_std": seed_std([r.test_queries_per_execution for r in results])}
        for key, values in self.per_seed(results, scenario).items():
            out.update(seed_summary(key, values))
        return out

    def gifs(self, trainer, scenario, first: bool) -> dict[str, list]:
        return {"test_episode.gif": trainer.frames} if scenario.render and first else {}
