"""What the gymnasium domains' envs share (Lunar Lander, lane changes): ``N`` copies
of a gymnasium env stepped together, in this process or split over ``workers``
processes (:mod:`tsc.envs.copies`), the first copy rendering on request.

A subclass of :class:`EpisodeEnv` declares what its spec needs —
``control_actions`` (the control's action names, any number), ``black_box_actions``
(how many actions the black box chooses among), ``black_box_states`` (how many
states the oracles tell apart), ``observation_shape`` and, for keys of its own,
``extra_specs()`` — and implements four hooks:

- ``start(reset)``: reset the copies of ``reset`` (a bool ``[N]`` mask; None: all)
  with :meth:`reset_copies` and return what the control's side sees: a dict with at
  least ``observation`` (float32 ``[N, *observation_shape]``) and ``wanted`` (the
  black box's chosen action, int64 ``[N]``), for every copy (a copy not reset keeps
  its episode: its values are not read);
- ``advance(control, seen, steps, active)``: one step of the ``active`` copies (None:
  all; :meth:`step_copies`) from what the last reset or step saw, under the domain's
  protocol; returns the same keys plus ``executed`` (int64), ``success``,
  ``terminated``, ``truncated`` (bool) and ``reward`` (float32), ``[N]`` each (a copy
  not stepped repeats its values);
- ``seen_from(tensordict)``: what a TorchRL step's input says the last step saw
  (the keys ``advance`` reads);
- ``black_box_state(seen)``: the black box's state as the oracles' tables index it,
  int64 ``[N]`` in ``[0, black_box_states)``.

tsc checks every hook's output where it takes it (:mod:`tsc.contract`): a wrong one
is a one-line error naming the hook.

What the black box and the teacher read of a copy's simulator is read where the copy
steps, by its :class:`~tsc.envs.copies.SharedCopy` wrapper (``make`` returns the copy
wrapped), and comes back in the copies' arrays. The black box draws its random
numbers from :attr:`rng` (a per-copy counter stream: ``rng.uniform()``,
``rng.choice(mask)``) in this process, and a wrapper that needs them gets them with
the action, so a run's episodes depend only on its seed, not on where its copies step.

This class builds the spec and turns the hooks into TorchRL resets and steps, as
TorchRL's contract has them: a reset restarts only the copies of its ``"_reset"``
mask (the others go on with their episode), a step steps only the copies of its
``"_step"`` mask when it has one, and each copy counts its own steps to
``max_steps`` (add TorchRL's ``StepCounter`` to see them). Every episode a copy
starts is seeded from its own counter stream (:meth:`_set_seed`: the env's seed,
the copy, the episode's number), so copies and successive episodes differ and the
same seed gives the same episodes; tsc's loops give each execution's episodes their
own seeds (:meth:`set_episode_seeds`).
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any, Callable, Mapping

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs import EnvBase, Transform

from tsc.contract import expect, expect_keys, require_hooks
from tsc.envs.copies import make_copies
from tsc.rng import CounterRNG, derive_keys, stream_id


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
        require_hooks(self, EpisodeEnv, ("start", "advance", "seen_from", "black_box_state"))
        self.rng = CounterRNG(torch.zeros(num_copies, dtype=torch.long))
        self._set_seed(0)  # keys the streams
        self.steps = torch.zeros(num_copies, dtype=torch.long)  # each copy's steps in its episode
        render = ["rgb_array" if (i == 0 and render_first) else None for i in range(num_copies)]
        self.copies = make_copies([partial(make, mode) for mode in render], workers,
                                  preload=(type(self).__module__, *self.worker_modules))
        self.black_box = black_box
        self.max_steps = max_steps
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
        # what start and advance return, for the checks: a key's dtype and shape
        own = {key: (self.observation_spec[key].dtype, self.observation_spec[key].shape)
               for key in (*self.observation_keys, *self.step_keys)}
        self.seen_types = {"observation": (torch.float32, shape + tuple(self.observation_shape)),
                           "wanted": (torch.long, shape), **{k: own[k] for k in self.observation_keys}}
        self.step_types = {**self.seen_types, "executed": (torch.long, shape), "success": (torch.bool, shape),
                           "reward": (torch.float32, shape), "terminated": (torch.bool, shape),
                           "truncated": (torch.bool, shape), **{k: own[k] for k in self.step_keys}}

    def set_episode_seeds(self, seeds: list[int]) -> None:
        """The seeds of the copies' next episodes (tsc's loops seed each execution's
        this way); the episodes after them are drawn from the copies' streams again."""
        self.pending = torch.tensor([int(s) for s in seeds], dtype=torch.long)

    def set_stream_keys(self, keys: torch.Tensor) -> None:
        """Restart the black box's stream :attr:`rng` from per-copy keys."""
        self.rng.reseed(keys)

    def copies_of(self, mask: torch.Tensor | None) -> torch.Tensor:
        """The copies of a bool ``[N]`` mask, all of them for None."""
        return torch.ones(self.batch_size[0], dtype=torch.bool) if mask is None else mask

    def _seeds_for(self, reset: torch.Tensor | None = None) -> list[int]:
        """The seeds of the episodes the copies of ``reset`` (None: all) start now:
        the ones :meth:`set_episode_seeds` gave, else the next of each copy's stream."""
        reset = self.copies_of(reset)
        drawn = derive_keys(self.episode_keys, self.episodes) & 0x7FFFFFFF
        seeds = torch.where(self.pending >= 0, self.pending, drawn)
        self.episodes += reset.long()
        self.pending = torch.where(reset, -1, self.pending)
        return seeds.tolist()

    def reset_copies(self, draws: np.ndarray | None = None, reset: torch.Tensor | None = None) -> dict[str, np.ndarray]:
        """Reset the copies of ``reset`` (None: all), each seeded for its next episode
        (:meth:`set_episode_seeds`, else its stream): the copies' arrays (``observation``, the wrappers'
        ``info`` keys), the others' as their last step left them. ``draws``: the black
        box's numbers for its first wish, a row per copy."""
        return self.copies.reset(self._seeds_for(reset), draws, None if reset is None else reset.numpy())

    def step_copies(self, executed: torch.Tensor | np.ndarray, active: torch.Tensor | None,
                    draws: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Step the ``active`` copies (None: all) with the executed actions: the copies'
        arrays, also ``reward``, ``terminated``, ``truncated``. A copy stepped after
        its episode ended starts another (gymnasium's next-step autoreset)."""
        return self.copies.step(np.asarray(executed), draws, None if active is None else np.asarray(active))

    @property
    def simulators(self) -> list[gym.Env]:
        """The copies' own envs (unwrapped), where they step in this process (tests, notebooks)."""
        return self.copies.simulators()

    def _set_seed(self, seed: int | None) -> None:
        """Restart every copy's streams from ``seed`` (None: one drawn from torch's
        generator): its episodes' seeds and the black box's numbers, keyed by (seed,
        copy), so copies differ and the same seed gives the same episodes."""
        seed = int(torch.randint(2**31, ())) if seed is None else seed
        copies = torch.arange(self.batch_size[0])
        self.episode_keys = derive_keys(seed, stream_id("episode"), copies)
        self.episodes = torch.zeros_like(copies)  # the episodes each copy has started
        self.pending = torch.full_like(copies, -1)  # seeds set for the next episodes (-1: none)
        self.rng.reseed(derive_keys(seed, stream_id("black_box"), copies))

    def start(self, reset: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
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

    def start_checked(self, reset: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """:meth:`start`, its output checked."""
        return self._checked("start", self.start(reset), self.seen_types)

    def advance_checked(self, control: torch.Tensor, seen: dict, steps: torch.Tensor,
                        active: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """:meth:`advance`, its output checked."""
        return self._checked("advance", self.advance(control, seen, steps, active), self.step_types)

    def black_box_state_checked(self, seen: dict) -> torch.Tensor:
        """:meth:`black_box_state`, checked: int64 ``[N]`` in ``[0, black_box_states)``."""
        return expect(f"{type(self).__name__}.black_box_state", "the state", self.black_box_state(seen), torch.long,
                      self.batch_size, below=self.black_box_states)

    def _checked(self, hook: str, out, types: dict) -> dict[str, torch.Tensor]:
        hook = f"{type(self).__name__}.{hook}"
        expect_keys(hook, out, types)
        for key, (dtype, shape) in types.items():
            expect(hook, repr(key), out[key], dtype, shape)
        return out

    def _observation(self, seen: dict, last: torch.Tensor, failure: torch.Tensor) -> TensorDict:
        n = self.batch_size[0]
        return TensorDict({
            "observation": seen["observation"],
            **{key: seen[key] for key in self.observation_keys},
            "last_action": last,
            "failure": failure,
            "action_mask": torch.ones(n, self.num_actions, dtype=torch.bool),
            "black_box": {"state": self.black_box_state_checked(seen), "action": seen["wanted"]},
        }, batch_size=self.batch_size)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self.batch_size[0]
        reset = None if tensordict is None else tensordict.get("_reset", None)
        reset = None if reset is None else reset.reshape(n)
        seen = self.start_checked(reset)
        self.steps = torch.where(self.copies_of(reset), 0, self.steps)
        no = torch.zeros(n, 1, dtype=torch.bool)
        out = self._observation(seen, torch.zeros(n, dtype=torch.long), torch.zeros(n, dtype=torch.bool))
        out.update({"done": no, "terminated": no.clone(), "truncated": no.clone(), **self.reset_extras(n)})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        control = tensordict["action"].reshape(-1)
        active = tensordict.get("_step", None)
        active = None if active is None else active.reshape(-1)
        steps = self.steps + self.copies_of(active).long()
        step = self.advance_checked(control, self.seen_from(tensordict), steps, active)
        self.steps = steps
        out = self._observation(step, control, ~step["success"])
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
        require_hooks(self, ControlStateTransform, ("state_of",))

    def state_of(self, *values: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def of(self, values: Mapping, shape: torch.Size) -> torch.Tensor:
        """The control state of a TensorDict or a plain dict holding ``in_keys``,
        checked: int64 of the batch's ``shape``, in ``[0, num_states)``."""
        return expect(f"{type(self).__name__}.state_of", "the control state",
                      self.state_of(*(values[key] for key in self.in_keys)), torch.long, shape, below=self.num_states)

    def _apply_transform(self, value: torch.Tensor) -> torch.Tensor:  # TorchRL's hook, for a view of one key
        return self.state_of(value)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set("control_state", self.of(next_tensordict, next_tensordict.batch_size))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec["control_state"] = Categorical(self.num_states, shape=observation_spec.shape, dtype=torch.long)
        return observation_spec
