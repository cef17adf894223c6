"""What the gymnasium domains' envs share (Lunar Lander, lane changes): ``N`` copies
of a gymnasium env stepped together, in this process or split over ``workers``
processes (:mod:`tsc.envs.copies`), the first copy rendering on request.

A subclass of :class:`EpisodeEnv` declares what its spec needs —
``control_actions`` (the control's action names, any number), ``black_box_actions``
(how many actions the black box chooses among), ``black_box_states`` (how many
states the oracles tell apart), ``observation_shape`` and, for keys of its own,
``extra_specs()`` — and implements four hooks:

- ``start()``: reset every copy (:meth:`reset_copies`) and return what the control's
  side sees: a dict with at least ``observation`` (``[N, *observation_shape]``) and
  ``wanted`` (the black box's chosen action, ``[N]``);
- ``advance(control, seen, steps, active)``: one step of the ``active`` copies (None:
  all; :meth:`step_copies`) from what the last reset or step saw, under the domain's
  protocol; returns the same keys plus ``executed``, ``success``, ``reward``,
  ``terminated``, ``truncated`` (``[N]`` each; a copy not stepped repeats its values);
- ``seen_from(tensordict)``: what a TorchRL step's input says the last step saw
  (the keys ``advance`` reads);
- ``black_box_state(seen)``: the black box's state as the oracles' tables index it.

What the black box and the teacher read of a copy's simulator is read where the copy
steps, by its :class:`~tsc.envs.copies.SharedCopy` wrapper (``make`` returns the copy
wrapped), and comes back in the copies' arrays. The black box draws its random
numbers from :attr:`rng` (a per-copy counter stream that tsc reseeds per run and
episode: ``rng.uniform()``, ``rng.choice(mask)``) in this process, and a wrapper that
needs them gets them with the action, so a run's episodes depend only on its seed, not
on where its copies step. This class builds the spec and turns the hooks into TorchRL
resets and steps; a TorchRL step steps only the copies of its ``"_step"`` mask
(TorchRL's partial steps) when it has one.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any, Callable, Mapping

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs import EnvBase, Transform

from tsc.envs.copies import make_copies
from tsc.rng import CounterRNG, derive_keys


class EpisodeEnv(EnvBase):
    control_actions: tuple[str, ...] = ("restrict", "allow")  # the control's actions, by name
    black_box_actions: int  # the actions the black box chooses among
    black_box_states: int = 2  # its states, as the oracles' tables index them
    observation_shape: tuple[int, ...]  # one copy's "observation"
    observation_keys: tuple[str, ...] = ()  # the seen keys the observation carries besides "observation"
    step_keys: tuple[str, ...] = ()  # the step's keys it carries besides "executed"
    worker_modules: tuple[str, ...] = ()  # what a worker process imports once for all its copies (the simulator)
    feature_keys: tuple[str, ...] = ("observation",)  # what an observation learner's "features" are made of
    feature_size: int  # the length of one copy's "features" (default: the flattened observation's)

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "feature_size" not in cls.__dict__ and hasattr(cls, "observation_shape"):
            cls.feature_size = math.prod(cls.observation_shape)

    @classmethod
    def features(cls, observation: torch.Tensor, *extra: torch.Tensor) -> torch.Tensor:
        """What an observation learner reads, ``[..., feature_size]`` from the values of
        ``feature_keys``: by default the observation, flattened. A domain whose raw
        observation is badly scaled, or whose control needs another key to decide
        (the driver's turn signal), overrides it."""
        return observation.flatten(-len(cls.observation_shape)).float()

    def __init__(self, num_copies: int, make: Callable[[str | None], gym.Env], black_box: Any, max_steps: int,
                 render_first: bool = False, workers: int = 1):
        """``make(render_mode)``: one copy (sent to the workers by cloudpickle);
        ``workers``: the processes that step the copies (1: this one)."""
        super().__init__(batch_size=torch.Size([num_copies]))
        self.rng = CounterRNG(derive_keys(0, torch.arange(num_copies)))
        render = ["rgb_array" if (i == 0 and render_first) else None for i in range(num_copies)]
        self.copies = make_copies([partial(make, mode) for mode in render], workers,
                                  preload=(type(self).__module__, *self.worker_modules))
        self.black_box = black_box
        self.max_steps = max_steps
        self.episode_seeds = [0] * num_copies
        self._make_spec()

    @property
    def num_actions(self) -> int:
        return len(self.control_actions)

    def extra_specs(self) -> dict[str, TensorSpec]:
        """Specs of the keys of ``observation_keys`` and ``step_keys``."""
        return {}

    def _make_spec(self) -> None:
        shape, n = self.batch_size, self.num_actions
        self.observation_spec = Composite(
            observation=Unbounded(shape=shape + tuple(self.observation_shape), dtype=torch.float32),
            last_action=Categorical(n, shape=shape, dtype=torch.long),
            failure=Categorical(2, shape=shape, dtype=torch.bool),
            action_mask=Binary(n, shape=shape + (n,), dtype=torch.bool),
            black_box=Composite(
                state=Categorical(self.black_box_states, shape=shape, dtype=torch.long),
                action=Categorical(self.black_box_actions, shape=shape, dtype=torch.long),
                shape=shape,
            ),
            step_count=Bounded(0, self.max_steps, shape=shape, dtype=torch.long),
            executed_action=Categorical(self.black_box_actions, shape=shape, dtype=torch.long),
            **self.extra_specs(),
            shape=shape,
        )
        self.done_spec = Composite(
            done=Categorical(2, shape=shape + (1,), dtype=torch.bool),
            terminated=Categorical(2, shape=shape + (1,), dtype=torch.bool),
            truncated=Categorical(2, shape=shape + (1,), dtype=torch.bool),
            shape=shape,
        )
        self.action_spec = Categorical(n, shape=shape, dtype=torch.long)
        self.reward_spec = Unbounded(shape=shape + (1,), dtype=torch.float32)

    def set_episode_seeds(self, seeds: list[int]) -> None:
        """Seeds of the copies' next reset."""
        self.episode_seeds = [int(s) for s in seeds]

    def set_stream_keys(self, keys: torch.Tensor) -> None:
        """Restart the black box's stream :attr:`rng` from per-copy keys."""
        self.rng.reseed(keys)

    def reset_copies(self, draws: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Reset every copy, seeded from :attr:`episode_seeds`: the copies' arrays
        (``observation``, the wrappers' ``info`` keys). ``draws``: the black box's
        numbers for its first wish, a row per copy."""
        return self.copies.reset(self.episode_seeds, draws)

    def step_copies(self, executed: torch.Tensor, active: torch.Tensor | None,
                    draws: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Step the ``active`` copies (None: all) with the executed actions: the copies'
        arrays, also ``reward``, ``terminated``, ``truncated``. A copy stepped after
        its episode ended starts another (gymnasium's next-step autoreset)."""
        return self.copies.step(executed.numpy(), draws, None if active is None else active.numpy())

    @property
    def simulators(self) -> list[gym.Env]:
        """The copies' own envs (unwrapped), where they step in this process (tests, notebooks)."""
        return self.copies.simulators()

    def _set_seed(self, seed: int | None) -> None:
        self.episode_seeds = [(0 if seed is None else seed) + i for i in range(self.batch_size[0])]

    def start(self) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def advance(self, control: torch.Tensor, seen: dict, steps: torch.Tensor,
                active: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def seen_from(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def black_box_state(self, seen: dict) -> torch.Tensor:
        raise NotImplementedError

    def reset_extras(self, n: int) -> dict[str, torch.Tensor]:
        """The reset's values of ``executed_action`` and of ``step_keys``."""
        return {"executed_action": torch.zeros(n, dtype=torch.long)}

    def _observation(self, seen: dict, last: torch.Tensor, failure: torch.Tensor, steps: torch.Tensor) -> TensorDict:
        n = self.batch_size[0]
        return TensorDict({
            "observation": seen["observation"],
            **{key: seen[key] for key in self.observation_keys},
            "last_action": last,
            "failure": failure,
            "action_mask": torch.ones(n, self.num_actions, dtype=torch.bool),
            "black_box": {"state": self.black_box_state(seen), "action": seen["wanted"]},
            "step_count": steps,
        }, batch_size=self.batch_size)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self.batch_size[0]
        no = torch.zeros(n, 1, dtype=torch.bool)
        out = self._observation(self.start(), torch.zeros(n, dtype=torch.long), torch.zeros(n, dtype=torch.bool),
                                torch.zeros(n, dtype=torch.long))
        out.update({"done": no, "terminated": no.clone(), "truncated": no.clone(), **self.reset_extras(n)})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        control = tensordict["action"].reshape(-1)
        steps = tensordict["step_count"] + 1
        step = self.advance(control, self.seen_from(tensordict), steps, tensordict.get("_step", None))
        out = self._observation(step, control, ~step["success"], steps)
        terminated, truncated = step["terminated"], step["truncated"]
        out.update({"reward": step["reward"].unsqueeze(-1), "terminated": terminated.unsqueeze(-1),
                    "truncated": truncated.unsqueeze(-1), "done": (terminated | truncated).unsqueeze(-1),
                    "executed_action": step["executed"], **{key: step[key] for key in self.step_keys}})
        return out

    def render_first(self) -> np.ndarray:
        return self.copies.render(0)

    def close(self, *args, **kwargs):
        self.copies.close()
        return super().close(*args, **kwargs)


class FeatureTransform(Transform):
    """The observation learners' view: ``env_class.features(*feature_keys)`` as
    ``features`` (``[N, feature_size]``), declared in the observation spec."""

    def __init__(self, env_class: type[EpisodeEnv]):
        super().__init__(in_keys=list(env_class.feature_keys), out_keys=["features"])
        self.env_class = env_class

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set("features", self.env_class.features(*(next_tensordict[k] for k in self.in_keys)))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec["features"] = Unbounded(shape=observation_spec.shape + (self.env_class.feature_size,),
                                                 dtype=torch.float32)
        return observation_spec


class ControlStateTransform(Transform):
    """The control's view: ``state_of(*in_keys)`` of the env's observation as a
    discrete ``control_state`` of ``num_states``, declared in the observation spec."""

    num_states: int

    def __init__(self, in_keys: list[str]):
        super().__init__(in_keys=in_keys, out_keys=["control_state"])

    def state_of(self, *values: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def of(self, values: Mapping) -> torch.Tensor:
        """The control state of a TensorDict or a plain dict holding ``in_keys``."""
        return self.state_of(*(values[key] for key in self.in_keys))

    def _apply_transform(self, value: torch.Tensor) -> torch.Tensor:  # TorchRL's hook, for a view of one key
        return self.state_of(value)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set("control_state", self.of(next_tensordict))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec["control_state"] = Categorical(self.num_states, shape=observation_spec.shape, dtype=torch.long)
        return observation_spec
