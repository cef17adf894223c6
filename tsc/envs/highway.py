"""Lane changes on the real ``highway-env`` (the paper's Example 1), restriction protocol.

``N`` copies of highway-env's ``highway-fast-v0`` (a straight road of a few lanes,
IDM/MOBIL traffic, ``DiscreteMetaAction``), each in a :class:`HighwayCopy` (in this
process or in worker processes: :mod:`tsc.envs.copies`). The
**black box** is the driver of the ego vehicle (:class:`Driver`): each step it picks
the meta-action it wants, keeping its speed by a headway rule and changing lanes
at its own times. The **control** is the vehicle's lane-change assistant,
{restrict, allow}: a restricted lane change becomes "keep lane" (IDLE); speed
actions always pass. A step succeeds iff the control's choice is the safe one:
restrict exactly when the driver wants a lane change into an unsafe gap
(:class:`SafetyCriterion`, which sees the whole traffic state).

The control sees highway-env's kinematics observation of the nearest vehicles and
the driver's turn signal (``"observation"``, ``"signal"``), made a discrete
``control_state`` by :class:`GapTransform`, its last action and whether the step
failed; the driver's wanted action and whether it is unsafe stay under
``("black_box", ...)``.

highway-env is imported inside the functions that build the roads and ask MOBIL,
so importing this module does not need it. What the driver and the teacher read of
a road is read by its :class:`HighwayCopy`, next to the road, from the driver's
numbers drawn here.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import partial

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import Categorical

from tsc.envs.copies import SharedCopy
from tsc.envs.episodes import ControlStateTransform, EpisodeEnv

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # rendering to rgb arrays needs no display

RESTRICT, ALLOW = 0, 1
LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = 0, 1, 2, 3, 4  # highway-env's DiscreteMetaAction
NO_SIGNAL, SIGNAL_LEFT, SIGNAL_RIGHT = 0, 1, 2
DRIVERS = ("cautious", "impatient", "careless")
LANE_WIDTH = 4.0  # highway-env's AbstractLane.DEFAULT_WIDTH: straight lanes are centred at y = 4 k
VEHICLE_LENGTH = 5.0  # highway-env's Vehicle.LENGTH
OBSERVED_VEHICLES = 8  # rows of the kinematics observation: the ego and its 7 nearest vehicles
FEATURES = ("presence", "x", "y", "vx", "vy")  # the ego row absolute, the others relative to the ego
TARGET_SPEEDS = (15.0, 20.0, 25.0, 30.0)  # the ego's cruise set-points [m/s]; 15 lets it follow slow traffic
SIMULATION_FREQUENCY = 5  # highway-fast-v0's simulation steps per second (one decision a second)
ROAD_LENGTH, SPEED_LIMIT = 10_000.0, 30.0  # highway-env's straight road [m] and its speed limit [m/s]
EGO_SPACING = 1.5  # highway-fast-v0's ego_spacing: the ego's own gap, in its default gaps
MAX_LANES, MAX_VEHICLES, MAX_SIMULATION_FREQUENCY = 10, 100, 30  # a step's cost grows with each (vehicles: squared)
PERCEPTION_DISTANCE = 200.0  # highway-env's AbstractEnv.PERCEPTION_DISTANCE [m]: what the ego's sensors see


def road_config(lanes: int, vehicles: int, density: float, episode_steps: int,
                simulation_frequency: int = SIMULATION_FREQUENCY) -> dict:
    """highway-env's config: ``highway-fast-v0`` with our lanes and traffic, an
    unnormalised kinematics observation that sees behind (mirrors), and one decision
    per second for ``episode_steps`` seconds, simulated in ``simulation_frequency``
    steps a second."""
    return {
        "lanes_count": lanes, "vehicles_count": vehicles, "vehicles_density": density, "duration": episode_steps,
        "simulation_frequency": simulation_frequency,
        "observation": {"type": "Kinematics", "vehicles_count": OBSERVED_VEHICLES, "features": list(FEATURES),
                        "normalize": False, "absolute": False, "see_behind": True},
        "action": {"type": "DiscreteMetaAction", "target_speeds": list(TARGET_SPEEDS)},
    }


def density_range(lanes: int, vehicles: int) -> tuple[float, float]:
    """The ``vehicles_density`` at which highway-env (``Vehicle.create_random``) places
    ``vehicles`` on ``lanes`` lanes sensibly: each one ``(12 + speed) · e^(−lanes/8) /
    density · U(0.9, 1.1)`` metres ahead of the last, its speed drawn in [0.7, 0.8] of
    the speed limit. Above the range two vehicles in one lane can start overlapping;
    below it the traffic starts beyond the road's end."""
    spread = math.exp(-5 / 40 * lanes)
    closest = 0.9 * (12 + 0.7 * SPEED_LIMIT) * spread  # metres apart at density 1, at least
    farthest = 1.1 * (12 + 0.8 * SPEED_LIMIT) * spread  # at most
    ego = (3 + 1.1) * EGO_SPACING * (12 + 25.0) * spread  # the ego starts first, at 25 m/s, 3 to 4.1 of its gaps in
    return vehicles * farthest / (ROAD_LENGTH - ego), closest / VEHICLE_LENGTH


def check_traffic(lanes: int, vehicles: int, density: float, simulation_frequency: int) -> None:
    """Refuse traffic that highway-env would not simulate sensibly, or not in a
    sensible time (a physics step costs about vehicles² neighbour tests), before any
    is built: a ValueError of one line with the accepted range."""
    for name, value, top in (("lanes", lanes, MAX_LANES), ("vehicles", vehicles, MAX_VEHICLES),
                             ("simulation_frequency", simulation_frequency, MAX_SIMULATION_FREQUENCY)):
        if not 1 <= value <= top:
            raise ValueError(f"scenario.{name}={value} is outside [1, {top}]: the cost of a highway-env step grows "
                             f"with it ({'squared' if name == 'vehicles' else 'linearly'})")
    low, high = density_range(lanes, vehicles)
    if not low <= density <= high:  # (a NaN is outside)
        raise ValueError(f"scenario.density={density} is outside [{low:.3g}, {high:.3g}] for {vehicles} vehicles on "
                         f"{lanes} lanes: above, highway-env starts vehicles overlapping; below, beyond its "
                         f"{ROAD_LENGTH / 1000:g} km road")


def lane_gaps(road, vehicle, lane_index) -> tuple[float, float, float, float]:
    """Bumper-to-bumper gaps [m] to the vehicles ahead and behind ``vehicle`` in
    ``lane_index`` (inf: none), and the speeds at which those gaps close [m/s]."""
    lane = road.network.get_lane(lane_index)
    front, rear = road.neighbour_vehicles(vehicle, lane_index)
    s = lane.local_coordinates(vehicle.position)[0]
    gap_front = gap_rear = math.inf
    closing_front = closing_rear = 0.0
    if front is not None:
        gap_front = lane.local_coordinates(front.position)[0] - s - (vehicle.LENGTH + front.LENGTH) / 2
        closing_front = vehicle.speed - front.speed
    if rear is not None:
        gap_rear = s - lane.local_coordinates(rear.position)[0] - (vehicle.LENGTH + rear.LENGTH) / 2
        closing_rear = rear.speed - vehicle.speed
    return gap_front, closing_front, gap_rear, closing_rear


def time_to_collision(gap: float, closing: float) -> float:
    return gap / closing if closing > 0 else math.inf


@dataclass(frozen=True)
class SafetyCriterion:
    """The teacher's rule, on the whole traffic state: a lane change is unsafe iff,
    in the target lane, the gap to the vehicle ahead or behind is below ``min_gap``
    metres (negative: a vehicle beside) or the time to collision with either (gap
    over closing speed, if it closes) is below ``min_ttc`` seconds. A change takes
    about two decisions (seconds) to complete, in which the ego cannot brake hard."""

    min_gap: float = 5.0
    min_ttc: float = 3.0

    def unsafe(self, road, vehicle, lane_index) -> bool:
        gap_front, closing_front, gap_rear, closing_rear = lane_gaps(road, vehicle, lane_index)
        return (min(gap_front, gap_rear) < self.min_gap
                or time_to_collision(gap_front, closing_front) < self.min_ttc
                or time_to_collision(gap_rear, closing_rear) < self.min_ttc)

    def forbids(self, highway, action: int) -> bool:
        """Whether ``action`` is a lane change this criterion calls unsafe on ``highway``."""
        lane = target_lane(highway.vehicle, action)
        return lane is not None and self.unsafe(highway.road, highway.vehicle, lane)


def target_lane(vehicle, action: int):
    """The lane a lane-change meta-action heads for (None for speed actions)."""
    if action not in (LANE_LEFT, LANE_RIGHT):
        return None
    _from, _to, k = vehicle.lane_index
    return _from, _to, k - 1 if action == LANE_LEFT else k + 1


def driver_p(kind: str, p: float | None) -> float:
    """The careless driver's lane-change probability per step (default 0.2),
    checked; the other kinds have none."""
    if kind not in DRIVERS:
        raise ValueError(f"unknown driver '{kind}'; choose one of {list(DRIVERS)}")
    p = (0.2 if kind == "careless" else 0.0) if p is None else p
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"driver p={p} is outside [0, 1]")
    return p


class Driver:
    """The black box: the ego's driver, one wanted meta-action per step.

    Speed, for every kind: brake (SLOWER) when the leader in its lane (or in the
    lane it is moving into) is closer than ``BRAKE_HEADWAY`` seconds or a collision
    with it is less than ``BRAKE_TTC`` seconds away, speed up (FASTER) when the road
    ahead is free for ``FREE_HEADWAY`` seconds, else IDLE. Braking comes first: no
    driver asks for a lane change while it must brake, so a restriction (IDLE)
    never takes a needed braking away. Lane changes, never while one is under way,
    only into lanes that exist:

    - ``cautious``: when highway-env's MOBIL model (its IDM vehicles' lane-change
      logic: a gain in acceleration, no hard braking imposed on the new follower)
      recommends one;
    - ``impatient``: whenever a leader holds it below its top speed (within
      ``FOLLOW_HEADWAY`` seconds), towards the side with the most room ahead if that
      is more than its own, without a look in the mirror;
    - ``careless``: with probability ``p`` per step, to a side drawn uniformly.

    Its two numbers per step, for every kind (``u``, ``side``: uniform in (0, 1]),
    come from the env's stream ``rng``.
    """

    BRAKE_HEADWAY, BRAKE_TTC, FREE_HEADWAY, FOLLOW_HEADWAY = 1.0, 4.0, 2.5, 3.0

    def __init__(self, kind: str = "impatient", p: float | None = None):
        self.p = driver_p(kind, p)
        self.kind = kind

    def speed_action(self, env) -> int:
        ego = env.vehicle
        gap, closing = min(lane_gaps(env.road, ego, lane)[:2] for lane in {ego.lane_index, ego.target_lane_index})
        speed = max(ego.speed, 1.0)
        if ego.speed_index > 0 and (gap < self.BRAKE_HEADWAY * speed or time_to_collision(gap, closing) < self.BRAKE_TTC):
            return SLOWER
        if ego.speed_index < len(ego.target_speeds) - 1 and gap > self.FREE_HEADWAY * speed:
            return FASTER
        return IDLE

    def wants(self, env, u: float, side: float) -> int:
        speed = self.speed_action(env)
        ego = env.vehicle
        if speed == SLOWER or ego.lane_index != ego.target_lane_index:
            return speed
        sides = [a for a in (LANE_LEFT, LANE_RIGHT) if self._exists(env, target_lane(ego, a))]
        if not sides:
            return speed
        if self.kind == "careless":
            return sides[min(int(side * len(sides)), len(sides) - 1)] if u < self.p else speed
        if self.kind == "impatient":
            gap = lane_gaps(env.road, ego, ego.lane_index)[0]
            room = {a: lane_gaps(env.road, ego, target_lane(ego, a))[0] for a in sides}
            best = max(sides, key=room.get)
            slowed = ego.speed_index < len(ego.target_speeds) - 1 and gap < self.FOLLOW_HEADWAY * max(ego.speed, 1.0)
            return best if slowed and room[best] > gap else speed
        recommended = [a for a in sides if self._mobil(env, target_lane(ego, a))]
        return recommended[-1] if recommended else speed  # like IDMVehicle.change_lane_policy: the last one

    @staticmethod
    def _exists(env, lane_index) -> bool:
        lanes = env.road.network.graph[lane_index[0]][lane_index[1]]
        return 0 <= lane_index[2] < len(lanes) and lanes[lane_index[2]].is_reachable_from(env.vehicle.position)

    @staticmethod
    def _mobil(env, lane_index) -> bool:
        """highway-env's MOBIL decision for the ego, asked of an IDM twin that takes
        its place on the road for the question (MOBIL reads the vehicle's own
        neighbours) and wants the ego's top speed."""
        from highway_env.vehicle.behavior import IDMVehicle

        ego = env.vehicle
        twin = IDMVehicle.create_from(ego)
        twin.target_speed = ego.target_speeds[-1]
        vehicles = env.road.vehicles
        k = vehicles.index(ego)
        vehicles[k] = twin
        try:
            return bool(twin.mobil(lane_index))
        finally:
            vehicles[k] = ego


class HighwayCopy(SharedCopy):
    """One road, read where it steps: the driver's wish for the state reached
    (``wanted``, from its numbers ``u``, ``side``) and whether the teacher's criterion
    calls it unsafe (``unsafe``). Its kinematics observation is highway-env's, computed
    without pandas (:class:`tsc.envs.kinematics.Kinematics`); with ``fast_traffic``
    its road steps through :mod:`tsc.envs.fast_traffic` (the same traffic, faster)."""

    def __init__(self, env: gym.Env, driver: Driver, criterion: SafetyCriterion, fast_traffic: bool = False):
        super().__init__(env)
        self.driver, self.criterion, self.fast_traffic = driver, criterion, fast_traffic

    def reset(self, *, seed=None, options=None):
        from tsc.envs.kinematics import Kinematics

        observation, _ = self.env.reset(seed=seed)
        highway = self.unwrapped  # its reset made a new road and a new observation type
        if self.fast_traffic:
            from tsc.envs.fast_traffic import install

            install(highway)
        highway.observation_type = Kinematics(highway, **highway.config["observation"])
        return observation, self.read(observation, (options or {}).get("draws"))

    def read(self, observation, draws) -> dict:
        highway = self.unwrapped
        wanted = self.driver.wants(highway, float(draws[0]), float(draws[1]))
        return {"wanted": wanted, "unsafe": self.criterion.forbids(highway, wanted)}

    def render(self) -> np.ndarray:
        highway = self.unwrapped
        if highway.viewer is None:
            highway.render()
            highway.viewer.enabled = True  # highway-env stops drawing under SDL's dummy video driver; its surfaces need none
        return highway.render()


def make_highway(config: dict, driver: Driver, criterion: SafetyCriterion, fast_traffic: bool,
                 render_mode: str | None) -> HighwayCopy:
    """One copy (in a worker process too: this imports highway-env, which registers ``highway-fast-v0``)."""
    import highway_env  # noqa: F401

    return HighwayCopy(gym.make("highway-fast-v0", config=config, render_mode=render_mode), driver, criterion,
                       fast_traffic)


def fast_traffic_used(fast_traffic: bool) -> bool:
    """Whether the roads step through :mod:`tsc.envs.fast_traffic`: asked for, and the
    installed highway-env is a tested one (if not, one line says so)."""
    if not fast_traffic:
        return False
    from tsc.envs.fast_traffic import supported

    return supported()


class HighwaySharedEnv(EpisodeEnv):
    """``N`` ego vehicles: action = the control's {restrict, allow}; restriction protocol."""

    control_actions = ("restrict", "allow")
    black_box_actions = 5  # DiscreteMetaAction
    black_box_states = 2  # 1: the wanted action is an unsafe lane change
    observation_shape = (OBSERVED_VEHICLES, len(FEATURES))
    observation_keys = ("signal",)
    worker_modules = ("highway_env",)
    feature_keys = ("observation", "signal")
    feature_size = OBSERVED_VEHICLES * len(FEATURES) + 3
    FEATURE_SCALE = (1.0, 100.0, LANE_WIDTH, 10.0, LANE_WIDTH)  # presence, x [m], y [m], vx, vy [m/s]

    @classmethod
    def features(cls, observation: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
        """The kinematics rows scaled to about unit size (x by 100 m, y and vy by a
        lane's width, vx by 10 m/s), the ego's absolute x (its distance along the road,
        which grows without bound) zeroed, and the turn signal one-hot: what the
        control needs to tell a lane change from none and where the neighbours are."""
        rows = observation.float() / observation.new_tensor(cls.FEATURE_SCALE)
        rows[..., 0, 1] = 0.0
        return torch.cat([rows.flatten(-2), nn.functional.one_hot(signal, 3).to(rows.dtype)], -1)

    def __init__(self, num_vehicles: int = 1, driver: Driver | None = None, criterion: SafetyCriterion | None = None,
                 lanes: int = 3, vehicles: int = 8, density: float = 1.5, max_steps: int = 30,
                 render_first: bool = False, workers: int = 1, simulation_frequency: int = SIMULATION_FREQUENCY,
                 fast_traffic: bool = True):
        driver, criterion = driver or Driver(), criterion or SafetyCriterion()
        config = road_config(lanes, vehicles, density, max_steps, simulation_frequency)
        make = partial(make_highway, config, driver, criterion, fast_traffic_used(fast_traffic))
        super().__init__(num_vehicles, make, driver, max_steps, render_first, workers)
        self.driver, self.criterion = driver, criterion
        self.running = torch.zeros(num_vehicles, dtype=torch.bool)
        self.lane_changes = torch.zeros(num_vehicles, dtype=torch.long)
        self.restricted = torch.zeros(num_vehicles, dtype=torch.long)

    @property
    def highways(self) -> list:
        """The copies' highway-env envs, where they step in this process."""
        return self.simulators

    def extra_specs(self) -> dict:
        return {"signal": Categorical(3, shape=self.batch_size, dtype=torch.long)}  # the turn signal: none, left, right

    def start(self, reset: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Reset the copies of ``reset`` (None: all): their observation and the
        driver's first wish. Clears their episode's lane-change counts."""
        reset = self.copies_of(reset)
        self.running = self.running | reset  # the copy's episode has not ended
        self.lane_changes = self.lane_changes.masked_fill(reset, 0)
        self.restricted = self.restricted.masked_fill(reset, 0)
        return self._seen(self.reset_copies(self._draws(), reset))

    def advance(self, control: torch.Tensor, seen: dict, steps: torch.Tensor,
                active: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """One step of the restriction protocol: the driver's wanted action, but
        keep lane if it is a lane change the control restricts; success iff the
        control restricts exactly the unsafe ones. ``steps``: each copy's steps
        after this one; ``active``: the copies to step (None: all)."""
        wanted, unsafe = seen["wanted"], seen["unsafe"]
        change = (wanted == LANE_LEFT) | (wanted == LANE_RIGHT)
        restricted = change & (control == RESTRICT)
        executed = torch.where(restricted, torch.full_like(wanted, IDLE), wanted)
        success = (control == ALLOW) == ~unsafe
        self.lane_changes += (change & ~restricted & self.running).long()
        self.restricted += (restricted & self.running).long()
        out = self.step_copies(executed, active, self._draws())
        terminated = torch.as_tensor(out["terminated"])  # highway-fast ends an episode only on a crash
        truncated = torch.as_tensor(out["truncated"]) | (steps >= self.max_steps)
        self.running &= ~(terminated | truncated)
        return {**self._seen(out), "executed": executed, "success": success,
                "reward": torch.as_tensor(out["reward"], dtype=torch.float32), "terminated": terminated,
                "truncated": truncated}

    def seen_from(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        return {"wanted": tensordict["black_box", "action"], "unsafe": tensordict["black_box", "state"].bool()}

    def _draws(self) -> np.ndarray:
        """The driver's numbers for its next wish, ``[N, 2]``: ``u``, ``side`` (:meth:`Driver.wants`)."""
        u, side = self.rng.uniform(), self.rng.uniform()
        return torch.stack([u, side], -1).numpy()

    def _seen(self, out: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        wanted = torch.as_tensor(out["wanted"], dtype=torch.long)
        return {"observation": torch.as_tensor(out["observation"], dtype=torch.float32), "wanted": wanted,
                "signal": signal_of(wanted), "unsafe": torch.as_tensor(out["unsafe"], dtype=torch.bool)}

    def black_box_state(self, seen: dict) -> torch.Tensor:
        return seen["unsafe"].long()

    def reset_extras(self, n: int) -> dict[str, torch.Tensor]:
        return {"executed_action": torch.full((n,), IDLE, dtype=torch.long)}


def signal_of(wanted: torch.Tensor) -> torch.Tensor:
    """The turn signal of a wanted meta-action: none, left or right."""
    return torch.where(wanted == LANE_LEFT, SIGNAL_LEFT, torch.where(wanted == LANE_RIGHT, SIGNAL_RIGHT, NO_SIGNAL))


GAP_DIMENSIONS = ("front_gap", "front_closing", "rear_gap", "rear_closing")
DEFAULT_GAP_EDGES = {"front_gap": [0.0, 10.0, 25.0], "front_closing": [0.0], "rear_gap": [0.0, 10.0], "rear_closing": []}


def checked_gap_edges(edges: dict[str, list[float]] | None) -> dict[str, list[float]]:
    """The bin edges of every gap dimension: ``edges`` over the defaults, checked
    (an empty list: one bin, the dimension is not seen)."""
    edges = {**DEFAULT_GAP_EDGES, **(edges or {})}
    unknown = set(edges) - set(GAP_DIMENSIONS)
    if unknown:
        raise ValueError(f"unknown discretisation dimension(s) {sorted(unknown)}; use {list(GAP_DIMENSIONS)}")
    for name in GAP_DIMENSIONS:
        if list(edges[name]) != sorted(edges[name]):
            raise ValueError(f"discretisation edges for '{name}' must be an increasing list, got {edges[name]}")
    return {d: [float(v) for v in edges[d]] for d in GAP_DIMENSIONS}


class GapTransform(ControlStateTransform):
    """``observation`` (the kinematics rows) and ``signal`` -> ``control_state``.

    The control looks where the driver signals, as a blind-spot assistant does:
    without a signal the control state is 0; with one, it bins the vehicles nearest
    ahead and behind in the signalled lane, left or right alike: their
    bumper-to-bumper gap [m] (negative: beside the ego; inf: none seen) and the speed
    at which that gap closes [m/s], each by its ``edges`` (default: front gap at 0,
    10, 25 m, front closing at 0, rear gap at 0, 10 m, rear closing not seen:
    4 x 2 x 3 x 1 = 24 bins, 25 control states). State ``1 + bin``, the bins in mixed
    radix, front gap most significant."""

    def __init__(self, edges: dict[str, list[float]] | None = None):
        super().__init__(in_keys=["observation", "signal"])
        edges = checked_gap_edges(edges)
        self.edges = [torch.tensor(edges[d], dtype=torch.float32) for d in GAP_DIMENSIONS]
        self.bins = [len(e) + 1 for e in self.edges]
        self.num_states = 1 + math.prod(self.bins)

    def gaps(self, observation: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
        """[..., 4]: front gap, front closing, rear gap, rear closing in the signalled
        lane (gaps inf and closings 0 where no vehicle is seen)."""
        ego, others = observation[..., 0, :], observation[..., 1:, :]
        side = torch.where(signal == SIGNAL_LEFT, -1.0, 1.0).unsqueeze(-1)
        # lanes are LANE_WIDTH apart; a vehicle is in the target lane if its centre is
        lane = torch.round((ego[..., 2:3] + others[..., 2]) / LANE_WIDTH) - torch.round(ego[..., 2:3] / LANE_WIDTH)
        there = (others[..., 0] > 0) & (lane == side)
        dx, dv = others[..., 1], others[..., 3]
        inf = torch.full_like(dx, math.inf)
        ahead = torch.where(there & (dx >= 0), dx - VEHICLE_LENGTH, inf)
        behind = torch.where(there & (dx < 0), -dx - VEHICLE_LENGTH, inf)
        front_gap, front = ahead.min(-1)
        rear_gap, rear = behind.min(-1)
        front_closing = torch.where(front_gap.isfinite(), -dv.gather(-1, front.unsqueeze(-1)).squeeze(-1), 0.0)
        rear_closing = torch.where(rear_gap.isfinite(), dv.gather(-1, rear.unsqueeze(-1)).squeeze(-1), 0.0)
        return torch.stack([front_gap, front_closing, rear_gap, rear_closing], -1)

    def state_of(self, observation: torch.Tensor, signal: torch.Tensor) -> torch.Tensor:
        """The control state of each (observation, signal)."""
        gaps = self.gaps(observation, signal)
        index = torch.zeros(signal.shape, dtype=torch.long)
        for i, (e, b) in enumerate(zip(self.edges, self.bins)):
            index = index * b + torch.bucketize(gaps[..., i].contiguous(), e)
        return torch.where(signal == NO_SIGNAL, 0, 1 + index)

    def state_names(self) -> list[str]:
        """Readable names of the control states (for rollouts)."""
        names = ["no signal"]
        for k in range(self.num_states - 1):
            parts = []
            for d, e, b in reversed(list(zip(GAP_DIMENSIONS, self.edges, self.bins))):
                k, i = divmod(k, b)
                if b > 1:
                    lo = "-inf" if i == 0 else f"{e[i - 1].item():g}"
                    hi = "inf" if i == b - 1 else f"{e[i].item():g}"
                    parts.append(f"{d} in ({lo}, {hi}]")
            names.append(", ".join(reversed(parts)))
        return names
