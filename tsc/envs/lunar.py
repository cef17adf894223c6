"""Lunar Lander shared control under the restriction protocol.

The real gymnasium ``LunarLander-v3`` (Box2D, discrete), ``N`` landers, each in a
:class:`LanderCopy` (in this process or in worker processes: :mod:`tsc.envs.copies`).
The **black box** is the operator choosing among noop /
left / main / right (by default gymnasium's own heuristic lander controller); the
**control** is the fuel system, {withhold, inject}. The lander executes the
operator's action if the control injects, else noop. A step succeeds iff the
control's choice matches the operator's need (inject iff the operator fires an
engine).

The control sees gymnasium's 8-dimensional observation (``"observation"``: the six
coordinates, made a discrete ``control_state`` by :class:`DiscretizeTransform`, and
the legs' contacts), its last action and whether the step failed; the operator's
intention stays under ``("black_box", ...)``.
"""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import torch
from gymnasium.envs.box2d.lunar_lander import LunarLander, heuristic
from tensordict import TensorDictBase
from torchrl.data import Categorical

from tsc.envs.copies import SharedCopy
from tsc.envs.episodes import ControlStateTransform, EpisodeEnv
from tsc.rng import CounterRNG


WITHHOLD, INJECT = 0, 1
NOOP = 0
PILOT_ACTIONS = ("noop", "left", "main", "right")  # LunarLander-v3's discrete actions
OPERATORS = ("heuristic", "laggy", "noisy")
DIMENSIONS = ("x", "y", "vx", "vy", "angle", "angular_velocity")


def observation_bounds() -> tuple[np.ndarray, np.ndarray]:
    """The bounds of x, y, vx, vy, angle and angular velocity in gymnasium's
    ``LunarLander`` observation space."""
    space = LunarLander().observation_space
    return space.low[:6], space.high[:6]


def uniform_edges(bins: int = 5) -> dict[str, list[float]]:
    """The interior edges of ``bins`` equal-width bins between each coordinate's
    observation-space bounds (the default discretisation)."""
    low, high = observation_bounds()
    return {d: [round(float(lo + (hi - lo) * k / bins), 6) for k in range(1, bins)]
            for d, lo, hi in zip(DIMENSIONS, low, high)}


DEFAULT_EDGES = uniform_edges()


def operator_p(kind: str, p: float | None) -> float:
    """The operator's probability (its default when ``p`` is None), checked."""
    if kind not in OPERATORS:
        raise ValueError(f"unknown operator '{kind}'; choose one of {list(OPERATORS)}")
    p = {"heuristic": 0.0, "laggy": 0.8, "noisy": 0.15}[kind] if p is None else p
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"operator p={p} is outside [0, 1]")
    return p


def checked_edges(edges: dict[str, list[float]] | None) -> dict[str, list[float]]:
    """The bin edges of every coordinate: ``edges`` over the defaults, checked."""
    edges = {**DEFAULT_EDGES, **(edges or {})}
    unknown = set(edges) - set(DIMENSIONS)
    if unknown:
        raise ValueError(f"unknown discretisation dimension(s) {sorted(unknown)}; use {list(DIMENSIONS)}")
    for name in DIMENSIONS:
        if list(edges[name]) != sorted(edges[name]) or len(edges[name]) < 1:
            raise ValueError(f"discretisation edges for '{name}' must be a non-empty increasing list, got {edges[name]}")
    return {d: [float(v) for v in edges[d]] for d in DIMENSIONS}


class Operator:
    """The black box: gymnasium's heuristic pilot, optionally ``laggy`` (repeats its
    last action with probability ``p``, default 0.8) or ``noisy`` (a uniformly random
    action with probability ``p``, default 0.15). Its draws (two per step) come from
    the env's stream ``rng``; the pilot's actions, from each lander's
    :class:`LanderCopy`."""

    def __init__(self, kind: str = "heuristic", p: float | None = None, num_landers: int = 1):
        self.p = operator_p(kind, p)
        self.kind = kind
        self.last = torch.zeros(num_landers, dtype=torch.long)

    def reset(self, landers: torch.Tensor | None = None) -> None:
        """Forget the last action of the ``landers`` (a bool mask; None: all)."""
        self.last = torch.zeros_like(self.last) if landers is None else self.last.masked_fill(landers, NOOP)

    def __call__(self, pilot: torch.Tensor, rng: CounterRNG, landers: torch.Tensor | None = None) -> torch.Tensor:
        """The operator's actions, given the heuristic pilot's (``[N]``); it remembers
        those of the ``landers`` (a bool mask; None: all)."""
        u, pick = rng.uniform(), rng.uniform()  # two draws a step whatever the kind, so the stream stays aligned
        wanted = pilot
        if self.kind == "laggy":
            wanted = torch.where(u < self.p, self.last, pilot)
        elif self.kind == "noisy":  # a uniform action: rng.choice over all four, as arithmetic (u in (0, 1])
            wanted = torch.where(u < self.p, ((pick * len(PILOT_ACTIONS)).ceil().long() - 1).clamp(min=0), pilot)
        self.last = wanted if landers is None else torch.where(landers, wanted, self.last)
        return wanted


class LanderCopy(SharedCopy):
    """One lander, read where it flies: the heuristic pilot's action for the state
    reached (``pilot``) and whether the lander rests (``resting``: asleep, as gymnasium
    ends an episode that landed)."""

    def read(self, observation, draws) -> dict:
        return {"pilot": heuristic(self.simulator, observation), "resting": not self.simulator.lander.awake}


# gymnasium's LunarLander-v3 with its time limit, less the wrappers that only check how it is called
# (the passive env checker, the reset-before-step order): a layer less each per step
LANDER = dataclasses.replace(gym.spec("LunarLander-v3"), order_enforce=False, disable_env_checker=True)


def make_lander(render_mode: str | None) -> LanderCopy:
    return LanderCopy(gym.make(LANDER, render_mode=render_mode))


class LunarSharedEnv(EpisodeEnv):
    """``N`` landers: action = the control's {withhold, inject}; restriction protocol."""

    control_actions = ("withhold", "inject")
    black_box_actions = len(PILOT_ACTIONS)
    black_box_states = 2  # 1: the operator fires an engine
    observation_shape = (8,)
    step_keys = ("landed",)

    def __init__(self, num_landers: int = 1, operator: Operator | None = None, max_steps: int = 200,
                 render_first: bool = False, workers: int = 1):
        super().__init__(num_landers, make_lander, operator or Operator(num_landers=num_landers), max_steps,
                         render_first, workers)
        self.operator = self.black_box

    @property
    def landers(self) -> list:
        """The copies' gymnasium landers, where they fly in this process."""
        return self.simulators

    def extra_specs(self) -> dict:
        return {"landed": Categorical(2, shape=self.batch_size, dtype=torch.bool)}

    def start(self, reset: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Reset the landers of ``reset`` (None: all): their observation and the
        operator's first action."""
        out = self.reset_copies(reset=reset)
        self.operator.reset(reset)
        return self._seen(out, reset)

    def advance(self, control: torch.Tensor, seen: dict, steps: torch.Tensor,
                active: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """One step of the restriction protocol: the operator's wanted action if
        the control injects, else noop; success iff the control injects exactly
        when the operator fires. ``steps``: each lander's steps after this one;
        ``active``: the landers to step (None: all)."""
        wanted = seen["wanted"].numpy()
        inject = control.numpy() == INJECT
        executed = np.where(inject, wanted, NOOP)
        out = self.step_copies(executed, active)
        terminated = out["terminated"]
        # gymnasium ends an episode at rest (+100, landed) or on a crash / flying off (-100)
        return {**self._seen(out), "executed": torch.from_numpy(executed),
                "success": torch.from_numpy(inject == (wanted != NOOP)),
                "reward": torch.from_numpy(out["reward"].astype(np.float32)), "terminated": torch.from_numpy(terminated),
                "truncated": torch.from_numpy(out["truncated"] | (steps.numpy() >= self.max_steps)),
                "landed": torch.from_numpy(terminated & out["resting"])}

    def seen_from(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        return {"wanted": tensordict["black_box", "action"]}

    def _seen(self, out: dict[str, np.ndarray], landers: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        return {"observation": torch.from_numpy(out["observation"]),  # float32, as gymnasium's
                "wanted": self.operator(torch.from_numpy(out["pilot"]), self.rng, landers)}

    def black_box_state(self, seen: dict) -> torch.Tensor:
        return torch.from_numpy((seen["wanted"].numpy() != NOOP).astype(np.int64))

    def reset_extras(self, n: int) -> dict[str, torch.Tensor]:
        return {"executed_action": torch.zeros(n, dtype=torch.long), "landed": torch.zeros(n, dtype=torch.bool)}


def annotate(frame: np.ndarray, pilot: int, control: int, queried: bool | None, failed: bool) -> np.ndarray:
    """A frame with what happened on it: the pilot's action, the control's choice,
    whether it asked the oracle (None: no oracle), "fuel withheld" when the control
    refused a firing the pilot asked for, and a red border on a failed step."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    width, height = image.size
    text = f"pilot: {PILOT_ACTIONS[pilot]}   control: {'inject' if control == INJECT else 'withhold'}"
    text += "   (asked the oracle)" if queried else ""
    draw.rectangle([0, 0, width, 20], fill=(0, 0, 0))
    draw.text((6, 4), text, fill=(255, 255, 255))
    if control == WITHHOLD and pilot != NOOP:
        draw.text((width - 110, 4), "FUEL WITHHELD", fill=(255, 80, 80))
    if failed:
        draw.rectangle([0, 0, width - 1, height - 1], outline=(220, 0, 0), width=4)
    return np.asarray(image)


class DiscretizeTransform(ControlStateTransform):
    """``observation`` (x, y, vx, vy, angle, angular velocity) -> ``control_state``:
    each coordinate into ``len(edges)+1`` bins, the bin indices combined in mixed
    radix (x most significant). By default 5 equal-width bins between the
    coordinate's bounds in gymnasium's observation space (5^6 states); ``edges``
    replaces the edges of the coordinates it names."""

    def __init__(self, edges: dict[str, list[float]] | None = None):
        super().__init__(in_keys=["observation"])
        edges = checked_edges(edges)
        self.edges = [torch.tensor(edges[d], dtype=torch.float32) for d in DIMENSIONS]
        self.bins = [len(e) + 1 for e in self.edges]
        self.num_states = int(np.prod(self.bins))
        # every coordinate's edges in one row, padded with NaN (nothing is <= NaN): a state is then a
        # few array operations over all coordinates at once, in numpy (torch's take longer on arrays this small)
        self.edge_rows = np.full((len(DIMENSIONS), max(self.bins) - 1), np.nan, dtype=np.float32)
        for i, e in enumerate(self.edges):
            self.edge_rows[i, :len(e)] = e.numpy()
        self.lengths = np.array([len(e) for e in self.edges])
        self.radix = np.array([math.prod(self.bins[i + 1:]) for i in range(len(self.bins))]).reshape(-1, 1)
        self.top = int((self.lengths * self.radix[:, 0]).sum())  # the state of every coordinate's last bin

    def _at_or_above(self, observation: torch.Tensor) -> np.ndarray:
        """``[..., 6, edges]``: which of each coordinate's edges are at or above it."""
        return observation.numpy(force=True)[..., :len(DIMENSIONS), None] <= self.edge_rows

    def bin_indices(self, observation: torch.Tensor) -> torch.Tensor:
        """Each coordinate's bin, ``[..., 6]``: ``torch.bucketize`` by its edges, i.e.
        its edges below the value (all of them for NaN)."""
        return torch.as_tensor(self.lengths - self._at_or_above(observation).sum(-1))

    def state_of(self, observation: torch.Tensor) -> torch.Tensor:
        """The control state of each observation (mixed radix over the bins, x most
        significant): every last bin's state less the edges at or above each coordinate."""
        state = torch.from_numpy(np.asarray(self.top - (self._at_or_above(observation) * self.radix).sum((-2, -1))))
        return state if observation.is_cpu else state.to(observation.device)
