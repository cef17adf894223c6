"""highway-env's hot spots for tsc's roads, faster and with the same traffic bit for bit.

A highway-env step is mostly Python overhead around tiny numbers: each vehicle's
lane coordinates recomputed with two numpy dot products for every other vehicle at
every neighbour search (O(n²) a physics step), ``np.clip`` on single floats, the
closest lane found with numpy's ``argmin`` of three floats. :func:`install` swaps
the classes of one road's objects, after each reset, for subclasses whose hot
methods compute the same values with plain float arithmetic:

- :class:`FastStraightLane`: ``local_coordinates`` of a lane along an axis (every
  straight road of highway-env), where numpy's dot product multiplies by 0 and ±1
  only, so it is exact and is the float sum below;
- :class:`FastRoadNetwork`: the closest lane without numpy;
- :class:`FastRoad`: the neighbour search reading each vehicle's position once
  per physics step, and the collision loop skipping the pairs that never collide;
- :class:`FastIDMVehicle`, :class:`FastMDPVehicle`: IDM/MOBIL's acceleration and the
  steering controller with ``min``/``max`` for ``np.clip``, a vehicle's direction
  computed once per heading, the collision check's far case without numpy.

Everything else (the models, their parameters, the random draws, every
transcendental function: those stay numpy's own calls on the same arguments) is
highway-env's. A replacement is used only where its exactness holds (straight lanes
along an axis, the exact classes it was written against), and only on the highway
versions in :data:`TESTED`: ``tests/test_fast_traffic.py`` steps seeded episodes
with and without it and compares every vehicle's state bit for bit. Nothing is
patched globally: ``gym.make("highway-fast-v0")`` elsewhere is untouched.
Imported only where highway-env is installed.
"""

from __future__ import annotations

import logging
import math
from importlib.metadata import version

import numpy as np
from highway_env import utils
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark

log = logging.getLogger(__name__)

PI, TWO_PI = np.pi, 2 * np.pi  # utils.wrap_to_pi's constants
TESTED = ("1.12.2",)  # the highway-env versions whose methods these mirror, checked bit for bit
_warned = False


def supported() -> bool:
    """Whether the installed highway-env is one of :data:`TESTED`; says once per process if not."""
    global _warned
    installed = version("highway-env")
    if installed not in TESTED and not _warned:
        log.warning(f"[tsc] scenario.fast_traffic: highway-env {installed} is not one of the tested {list(TESTED)}; "
                    "its roads run untouched (slower, the same traffic)")
        _warned = True
    return installed in TESTED


def clip(x, low, high):
    """``np.clip(x, low, high)`` of a float between bounds that are not NaN: the same
    value, signed zeros and a NaN ``x`` included (numpy keeps ``x`` where it equals a
    bound). ``min(max(x, low), high)``, written out."""
    x = low if low > x else x
    return high if high < x else x


def first_argmin(values: list) -> int:
    """``int(np.argmin(values))`` of a list of floats: the first smallest, a NaN counting as the smallest."""
    best = 0
    for i in range(1, len(values)):
        v, b = values[i], values[best]
        if v < b or (v != v and b == b):
            best = i
    return best


def _axis_aligned(lane) -> bool:
    """A straight lane whose direction's components are each 0 or ±1 (and finite start):
    numpy's products with them are exact."""
    return (type(lane) is StraightLane and lane.start.shape == (2,) and bool(np.isfinite(lane.start).all())
            and all(float(c) in (0.0, 1.0, -1.0) for c in (*lane.direction, *lane.direction_lateral)))


class FastStraightLane(StraightLane):
    """A straight lane along an axis. highway-env's ``local_coordinates`` is
    ``float(np.dot(position - start, direction))`` (and the same with
    ``direction_lateral``); with components 0 and ±1 every product is exact and at
    most one is not zero, so any order of summing them gives one value, and numpy's
    dot adds its result to ``+0.0`` (a zero comes out ``+0.0``): that is
    ``0.0 + dx * a + dy * b``, NaN and inf included."""

    def prepare(self) -> None:
        self.x0, self.y0 = (float(v) for v in self.start)
        (self.a, self.b), (self.c, self.d) = self.direction.tolist(), self.direction_lateral.tolist()
        # the same values as floats: heading_at(s) is the heading, width_at(s) the width
        self.heading_value, self.length_value = float(self.heading), float(self.length)

    def local_coordinates(self, position) -> tuple[float, float]:
        x, y = position.tolist() if type(position) is np.ndarray else (float(position[0]), float(position[1]))
        dx, dy = x - self.x0, y - self.y0  # numpy subtracts start elementwise: the same float subtraction
        return 0.0 + dx * self.a + dy * self.b, 0.0 + dx * self.c + dy * self.d

    def is_reachable_from(self, position) -> bool:
        """highway-env's, ``abs`` for ``np.abs`` of a float, the width for ``width_at``."""
        if self.forbidden:
            return False
        longitudinal, lateral = self.local_coordinates(position)
        return abs(lateral) <= 2 * self.width and 0 <= longitudinal < self.length_value + self.VEHICLE_LENGTH


class FastRoadNetwork(RoadNetwork):
    """A network of :class:`FastStraightLane` only, not changed after :meth:`prepare`."""

    lanes: list  # (lane index, lane) in highway-env's order (the graph's)

    def prepare(self) -> None:
        self.lanes = [((_from, _to, _id), lane) for _from, to_dict in self.graph.items()
                      for _to, lanes in to_dict.items() for _id, lane in enumerate(lanes)]

    def get_closest_lane_index(self, position, heading=None):
        """highway-env's loop over every lane, the position read once,
        ``distance_with_heading`` inline (highway-env's expression: ``abs`` for
        ``np.abs`` of a float, the lane's heading for ``heading_at``), its
        ``np.argmin`` as :func:`first_argmin`."""
        if heading is None:
            return super().get_closest_lane_index(position, heading)
        x, y = position.tolist() if type(position) is np.ndarray else (float(position[0]), float(position[1]))
        heading = float(heading)  # the same value: numpy's float64 arithmetic is Python's
        distances = []
        for _, lane in self.lanes:
            dx, dy = x - lane.x0, y - lane.y0  # lane.local_coordinates, inline
            s, r = 0.0 + dx * lane.a + dy * lane.b, 0.0 + dx * lane.c + dy * lane.d
            angle = abs(((heading - lane.heading_value + PI) % TWO_PI) - PI)  # utils.wrap_to_pi
            beyond, before = s - lane.length_value, 0 - s
            # abs(r) + max(s - length, 0) + max(0 - s, 0) + heading_weight * angle
            distances.append(abs(r) + (0 if 0 > beyond else beyond) + (0 if 0 > before else before) + 1.0 * angle)
        return self.lanes[first_argmin(distances)][0]


class FastRoad(Road):
    """The neighbour search on an axis lane, from each lane's vehicles and their
    longitudinal coordinates, memoised while the vehicles act (no position changes
    then: a physics step's ``act`` before its ``step``); the collision loop calls
    ``handle_collisions`` only for the pairs it does not return from at once."""

    positions: list | None = None  # while the vehicles act: (object, x, y) of every object but landmarks
    lane_rows: dict | None = None  # ... and id(lane) -> the rows of its objects

    def act(self) -> None:
        self.positions, self.lane_rows = self.objects_at(), {}
        try:
            super().act()
        finally:
            self.positions = self.lane_rows = None

    def step(self, dt: float) -> None:
        for vehicle in self.vehicles:
            vehicle.step(dt)
        for i, vehicle in enumerate(self.vehicles):
            for other in self.vehicles[i + 1:]:
                if vehicle.check_collisions or other.check_collisions:  # handle_collisions' first test
                    vehicle.handle_collisions(other, dt)
            for other in self.objects:
                vehicle.handle_collisions(other, dt)

    def objects_at(self) -> list:
        """(object, x, y) of the road's vehicles and objects, in highway-env's order,
        without the landmarks (which its neighbour search skips)."""
        return [(o, *o.position.tolist()) for o in self.vehicles + self.objects
                if type(o) in FAST_VEHICLES or not isinstance(o, Landmark)]  # (ours are not: the ABC's test is slow)

    def rows(self, lane: FastStraightLane) -> list:
        """(object, its longitudinal coordinate) of the road's objects on ``lane``
        (``on_lane`` with margin 1), in highway-env's order."""
        rows = None if self.lane_rows is None else self.lane_rows.get(id(lane))
        if rows is None:
            rows = []
            lateral_bound = lane.width_at(0) / 2 + 1  # width_at is the width
            low, high = -lane.VEHICLE_LENGTH, lane.length_value + lane.VEHICLE_LENGTH
            x0, y0, a, b, c, d = lane.x0, lane.y0, lane.a, lane.b, lane.c, lane.d
            for v, x, y in self.positions if self.positions is not None else self.objects_at():
                dx, dy = x - x0, y - y0  # lane.local_coordinates, inline
                s_v, lat_v = 0.0 + dx * a + dy * b, 0.0 + dx * c + dy * d
                if abs(lat_v) <= lateral_bound and low <= s_v < high:
                    rows.append((v, s_v))
            if self.lane_rows is not None:
                self.lane_rows[id(lane)] = rows
        return rows

    def neighbour_vehicles(self, vehicle, lane_index=None):
        """highway-env's search, on one axis lane (no connected lanes): the same
        candidates in the same order, the same comparisons."""
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        if self.neighbour_vehicles_connected_lanes or type(lane) is not FastStraightLane:
            return super().neighbour_vehicles(vehicle, lane_index)
        s = lane.local_coordinates(vehicle.position)[0]
        s_front = s_rear = v_front = v_rear = None
        for v, s_v in self.rows(lane):
            if v is vehicle:
                continue
            if s <= s_v and (s_front is None or s_v <= s_front):
                s_front, v_front = s_v, v
            if s_v < s and (s_rear is None or s_v > s_rear):
                s_rear, v_rear = s_v, v
        return v_front, v_rear


class FastDriving(ControlledVehicle):
    """The methods of highway-env's ``ControlledVehicle``, ``Vehicle`` and
    ``RoadObject`` that both vehicle kinds use at every physics step. A fast
    vehicle class names it after highway-env's class (``FastIDMVehicle(IDMVehicle,
    FastDriving)``), so it sits just above ``ControlledVehicle`` in the method order:
    ``IDMVehicle.step``'s ``super().step`` reaches :meth:`step` here, and the
    instance layout stays highway-env's (its class can be swapped)."""

    _direction_of = None  # the heading object whose (cos, sin) are _direction
    _direction = (1.0, 0.0)

    def cos_sin(self) -> tuple:
        """(np.cos(heading), np.sin(heading)), computed once per heading: a heading
        is a new float each step, and the same (immutable) object has the same value."""
        heading = self.heading
        if heading is self._direction_of:
            return self._direction
        direction = (np.cos(heading), np.sin(heading))
        if type(heading) in (float, np.float64):
            self._direction_of, self._direction = heading, direction
        return direction

    @property
    def direction(self) -> np.ndarray:
        return np.array(self.cos_sin())

    @property
    def velocity(self) -> np.ndarray:
        """``speed * direction``, elementwise."""
        c, s = self.cos_sin()
        return np.array((self.speed * c, self.speed * s))

    def steering_control(self, target_lane_index) -> float:
        """highway-env's ``ControlledVehicle.steering_control``, line by line."""
        target_lane = self.road.network.get_lane(target_lane_index)
        lane_coords = target_lane.local_coordinates(self.position)
        lane_next_coords = lane_coords[0] + self.speed * self.TAU_PURSUIT
        lane_future_heading = target_lane.heading_at(lane_next_coords)
        lateral_speed_command = -self.KP_LATERAL * lane_coords[1]
        heading_command = np.arcsin(clip(lateral_speed_command / utils.not_zero(self.speed), -1, 1))
        heading_ref = lane_future_heading + clip(heading_command, -np.pi / 4, np.pi / 4)
        heading_rate_command = self.KP_HEADING * utils.wrap_to_pi(heading_ref - self.heading)
        slip_angle = np.arcsin(clip(self.LENGTH / 2 / utils.not_zero(self.speed) * heading_rate_command, -1, 1))
        steering_angle = np.arctan(2 * np.tan(slip_angle))
        return float(clip(steering_angle, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))

    def step(self, dt: float) -> None:
        """highway-env's ``Vehicle.step``, the position moved in floats: numpy's
        ``position += speed * [cos, sin] * dt`` is, element by element,
        ``x + speed * cos * dt``."""
        self.clip_actions()
        delta_f = self.action["steering"]
        beta = np.arctan(1 / 2 * np.tan(delta_f))
        heading = self.heading + beta
        c, s = np.cos(heading), np.sin(heading)
        position, speed = self.position, self.speed
        x, y = position.tolist()
        position[0], position[1] = x + speed * c * dt, y + speed * s * dt
        if self.impact is not None:
            self.position += self.impact
            self.crashed = True
            self.impact = None
        self.heading += self.speed * np.sin(beta) / (self.LENGTH / 2) * dt
        self.speed += self.action["acceleration"] * dt
        self.on_state_update()

    def _is_colliding(self, other, dt):
        """highway-env's ``RoadObject._is_colliding`` (its circles' test, then its
        polygons'), with two shortcuts that give its own answer where it is sure:
        circles further apart than the threshold by far more than
        ``np.linalg.norm``'s rounding, and rectangles :meth:`surely_apart`."""
        threshold = (self.diagonal + other.diagonal) / 2 + self.speed * dt
        (x, y), (ox, oy) = self.position.tolist(), other.position.tolist()
        dx, dy = ox - x, oy - y  # numpy's elementwise difference
        if threshold >= 0 and dx * dx + dy * dy > threshold * threshold * (1 + 1e-9):  # (a NaN is not)
            return False, False, np.zeros(2)
        if np.linalg.norm(other.position - self.position) > threshold:
            return False, False, np.zeros(2)
        if self.surely_apart(other, dt):
            return False, False, None  # are_polygons_intersecting's answer when no axis lets them meet
        return utils.are_polygons_intersecting(self.polygon(), other.polygon(), self.velocity * dt, other.velocity * dt)

    def surely_apart(self, other, dt: float, margin: float = 1e-6) -> bool:
        """Whether ``utils.are_polygons_intersecting`` surely finds an axis that
        separates the two rectangles, and the first swept by their relative
        displacement over ``dt``, by more than ``margin`` metres (its rounding is about
        1e-12 m on a 10 km road): it then answers (False, False, None), whatever the
        order of its axes. Its axes are the rectangles' edge normals, up to sign
        (which changes no interval distance); estimated here in floats."""
        boxes = []
        for o in (self, other):
            (x, y), c, s = o.position.tolist(), math.cos(o.heading), math.sin(o.heading)
            boxes.append((x, y, c, s, o.LENGTH / 2, o.WIDTH / 2, o.speed * dt))
        (xa, ya, ca, sa, la, wa, ma), (xb, yb, cb, sb, lb, wb, mb) = boxes
        rx, ry = ma * ca - mb * cb, ma * sa - mb * sb  # displacement_a - displacement_b
        for nx, ny in ((ca, sa), (-sa, ca), (cb, sb), (-sb, cb)):
            centre_a, half_a = xa * nx + ya * ny, la * abs(ca * nx + sa * ny) + wa * abs(ca * ny - sa * nx)
            centre_b, half_b = xb * nx + yb * ny, lb * abs(cb * nx + sb * ny) + wb * abs(cb * ny - sb * nx)
            min_a, max_a, min_b, max_b = centre_a - half_a, centre_a + half_a, centre_b - half_b, centre_b + half_b
            plain = utils.interval_distance(min_a, max_a, min_b, max_b)
            projection = nx * rx + ny * ry
            if projection < 0:
                min_a += projection
            else:
                max_a += projection
            if plain > margin and utils.interval_distance(min_a, max_a, min_b, max_b) > margin:
                return True
        return False


class FastIDMVehicle(IDMVehicle, FastDriving):
    """highway-env's IDM/MOBIL vehicle; ``act`` and ``acceleration`` line by line,
    with ``min``/``max`` for ``np.clip``."""

    def act(self, action=None):
        if self.crashed:
            return
        action = {}
        self.follow_road()
        if self.enable_lane_change:
            self.change_lane_policy()
        action["steering"] = clip(self.steering_control(self.target_lane_index),
                                  -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE)
        front_vehicle, rear_vehicle = self.road.neighbour_vehicles(self, self.lane_index)
        action["acceleration"] = self.acceleration(ego_vehicle=self, front_vehicle=front_vehicle,
                                                   rear_vehicle=rear_vehicle)
        if self.lane_index != self.target_lane_index:
            front_vehicle, rear_vehicle = self.road.neighbour_vehicles(self, self.target_lane_index)
            target_idm_acceleration = self.acceleration(ego_vehicle=self, front_vehicle=front_vehicle,
                                                        rear_vehicle=rear_vehicle)
            action["acceleration"] = min(action["acceleration"], target_idm_acceleration)
        action["acceleration"] = clip(action["acceleration"], -self.ACC_MAX, self.ACC_MAX)
        Vehicle.act(self, action)

    def acceleration(self, ego_vehicle, front_vehicle=None, rear_vehicle=None) -> float:
        if type(ego_vehicle) not in FAST_VEHICLES and (not ego_vehicle or not isinstance(ego_vehicle, Vehicle)):
            return 0  # (ours are Vehicles: the ABC's isinstance is slow)
        ego_target_speed = getattr(ego_vehicle, "target_speed", 0)
        if ego_vehicle.lane and ego_vehicle.lane.speed_limit is not None:
            ego_target_speed = clip(ego_target_speed, 0, ego_vehicle.lane.speed_limit)
        acceleration = self.COMFORT_ACC_MAX * (1 - np.power(
            max(ego_vehicle.speed, 0) / abs(utils.not_zero(ego_target_speed)), self.DELTA))
        if front_vehicle:
            d = ego_vehicle.lane_distance_to(front_vehicle)
            acceleration -= self.COMFORT_ACC_MAX * np.power(
                self.desired_gap(ego_vehicle, front_vehicle) / utils.not_zero(d), 2)
        return acceleration

    def desired_gap(self, ego_vehicle, front_vehicle=None, projected: bool = True) -> float:
        """highway-env's, with ``math.sqrt`` (correctly rounded, as ``np.sqrt``); between
        two of ours, the velocities' difference (``speed * direction``, elementwise)
        from the cached directions, and numpy's own dot product of it."""
        ab = -self.COMFORT_ACC_MAX * self.COMFORT_ACC_MIN
        if not projected:
            dv = ego_vehicle.speed - front_vehicle.speed
        elif type(ego_vehicle) in FAST_VEHICLES and type(front_vehicle) in FAST_VEHICLES:
            (c, s), (fc, fs) = ego_vehicle.cos_sin(), front_vehicle.cos_sin()
            speed, front_speed = ego_vehicle.speed, front_vehicle.speed
            dv = np.dot(np.array((speed * c - front_speed * fc, speed * s - front_speed * fs)), np.array((c, s)))
        else:
            dv = np.dot(ego_vehicle.velocity - front_vehicle.velocity, ego_vehicle.direction)
        return self.DISTANCE_WANTED + ego_vehicle.speed * self.TIME_WANTED + ego_vehicle.speed * dv / (2 * math.sqrt(ab))


class FastMDPVehicle(MDPVehicle, FastDriving):
    """highway-env's ego vehicle (``DiscreteMetaAction``), its steering and direction as above."""


FAST_CLASSES = {IDMVehicle: FastIDMVehicle, MDPVehicle: FastMDPVehicle}
FAST_VEHICLES = frozenset(FAST_CLASSES.values())


def install(highway) -> None:
    """Swap the classes of ``highway``'s road, network, lanes and vehicles (just
    reset: its reset builds new ones) for the fast ones, each only where it is
    exact: the network only if every lane is an axis lane, a vehicle only of the
    exact classes above."""
    road = highway.road
    if type(road) is not Road:
        return
    lanes = road.network.lanes_list()
    for lane in lanes:
        if _axis_aligned(lane):
            lane.__class__ = FastStraightLane
            lane.prepare()
    if type(road.network) is RoadNetwork and all(type(lane) is FastStraightLane for lane in lanes):
        road.network.__class__ = FastRoadNetwork
        road.network.prepare()
    road.__class__ = FastRoad
    for vehicle in road.vehicles:
        fast = FAST_CLASSES.get(type(vehicle))
        if fast is not None:
            vehicle.__class__ = fast
