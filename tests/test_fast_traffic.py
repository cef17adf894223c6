"""scenario.fast_traffic: tsc's faster copies of highway-env's hot methods drive the
same traffic, bit for bit (needs the extra: pip install -e '.[highway]')."""

import functools
import itertools
import logging
import math
import struct

import numpy as np
import pytest
import torch

pytest.importorskip("highway_env")

import gymnasium as gym  # noqa: E402
from highway_env.road.lane import StraightLane  # noqa: E402
from highway_env.road.road import Road  # noqa: E402
from highway_env.utils import are_polygons_intersecting  # noqa: E402
from highway_env.vehicle.behavior import IDMVehicle  # noqa: E402
from highway_env.vehicle.controller import MDPVehicle  # noqa: E402

from tsc.envs import fast_traffic  # noqa: E402
from tsc.envs.highway import ALLOW, RESTRICT, Driver, HighwaySharedEnv  # noqa: E402


def _bits(x) -> bytes:
    return struct.pack("<d", float(x))


def _vehicle(v) -> tuple:
    """Everything a vehicle carries from one physics step to the next, as bits."""
    return (v.position.tobytes(), _bits(v.speed), _bits(v.heading), v.lane_index, v.target_lane_index, v.crashed,
            _bits(v.target_speed), _bits(getattr(v, "timer", 0.0)), _bits(v.action["steering"]),
            _bits(v.action["acceleration"]), type(v).__mro__[1 if type(v).__name__.startswith("Fast") else 0])


def _road(highway) -> tuple:
    return tuple(_vehicle(v) for v in highway.road.vehicles), str(highway.np_random.bit_generator.state)


def _row(row: dict) -> tuple:
    """A copy's step as tsc receives it: observation, reward, ends, the driver's wish and the teacher's verdict."""
    return (row["observation"].tobytes(), _bits(row["reward"]), bool(row["terminated"]), bool(row["truncated"]),
            int(row["wanted"]), bool(row["unsafe"]))


@functools.lru_cache(maxsize=None)
def _episodes(fast: bool, driver: str, density: float, frequency: int, copies: int = 3, steps: int = 12):
    """Every copy's road and step after every decision, the control restricting some
    lane changes (a seeded coin), stepping on past the episodes' ends (new roads)."""
    env = HighwaySharedEnv(copies, Driver(driver), max_steps=steps // 2 - 1, density=density,
                           simulation_frequency=frequency, fast_traffic=fast)
    env.set_episode_seeds([11 * k for k in range(copies)])
    coin = torch.Generator().manual_seed(7)
    seen = env.start()
    taken = torch.zeros(copies, dtype=torch.long)
    trace = [[_road(h) for h in env.highways]]
    for _ in range(steps):
        taken += 1
        control = torch.where(torch.rand(copies, generator=coin) < 0.3, RESTRICT, ALLOW)
        seen = env.advance(control, seen, taken)
        taken = torch.where(seen["terminated"] | seen["truncated"], 0, taken)
        arrays = env.copies.arrays  # the copies' last step, an array per key
        trace.append([(_road(h), _row({k: v[i] for k, v in arrays.items()})) for i, h in enumerate(env.highways)])
    roads = {type(h.road) for h in env.highways}
    env.close()
    return trace, roads


@pytest.mark.parametrize("driver,density,frequency", [
    ("impatient", 1.0, 5), ("impatient", 2.5, 15), ("cautious", 1.5, 5),
    ("cautious", 1.0, 15), ("careless", 2.5, 5), ("careless", 1.5, 15),
])
def test_the_same_traffic_bit_for_bit(driver, density, frequency):
    untouched, roads = _episodes(False, driver, density, frequency)
    assert roads == {Road}, "fast_traffic=false leaves highway-env's road"
    fast, roads = _episodes(True, driver, density, frequency)
    assert roads == {fast_traffic.FastRoad}
    for step, (a, b) in enumerate(zip(untouched, fast)):
        assert a == b, f"step {step} differs"
    crashed = sum(row[2] for step in untouched[1:] for _, row in step)
    print(f"{driver} density {density} at {frequency} Hz: {crashed} crashes")


def test_the_steps_cover_crashes_and_lane_changes():
    """The traces above are worth comparing: they hold crashes, new roads and every lane."""
    trace, _ = _episodes(False, "careless", 2.5, 5)
    rows = [row for step in trace[1:] for _, row in step]
    assert any(row[2] for row in rows), "no crash"
    lanes = {v[3] for step in trace[1:] for road, _ in step for v in road[0]}
    assert len({lane[2] for lane in lanes}) == 3


def test_only_tscs_copies_are_fast():
    """A plain highway-fast-v0 in the same process, after tsc's fast roads, is highway-env's own."""
    HighwaySharedEnv(1, fast_traffic=True).start()
    plain = gym.make("highway-fast-v0")
    plain.reset(seed=0)
    road = plain.unwrapped.road
    assert type(road) is Road and type(road.network.lanes_list()[0]) is StraightLane
    assert {type(v) for v in road.vehicles} == {IDMVehicle, MDPVehicle}
    assert Road.neighbour_vehicles.__module__ == "highway_env.road.road"


def test_an_untested_highway_env_runs_untouched_with_one_line(monkeypatch, caplog):
    monkeypatch.setattr(fast_traffic, "version", lambda name: "1.99.0")
    monkeypatch.setattr(fast_traffic, "_warned", False)
    with caplog.at_level(logging.WARNING):
        env = HighwaySharedEnv(2, fast_traffic=True)
        env.start()
        HighwaySharedEnv(1, fast_traffic=True).start()
    assert {type(h.road) for h in env.highways} == {Road}
    lines = [r.getMessage() for r in caplog.records if "fast_traffic" in r.getMessage()]
    assert len(lines) == 1 and "1.99.0" in lines[0] and "untouched" in lines[0]


SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, 2.0, math.inf, -math.inf, math.nan, 1e-310]


def test_clip_is_np_clip():
    for x, (low, high) in itertools.product(SPECIAL, [(-1.0, 1.0), (0, 30), (-0.0, 0.0), (0.0, 0.5)]):
        for value in (x, np.float64(x)):
            assert _bits(fast_traffic.clip(value, low, high)) == _bits(np.clip(value, low, high)), (x, low, high)


def test_first_argmin_is_np_argmin():
    for values in itertools.product([1.0, 0.5, math.nan, -0.0, 0.0], repeat=3):
        assert fast_traffic.first_argmin(list(values)) == int(np.argmin(values)), values


def _same(a: float, b: float) -> bool:
    return _bits(a) == _bits(b) or (math.isnan(a) and math.isnan(b))  # a NaN's sign bit carries no value


def test_lane_coordinates_are_highway_envs():
    rng = np.random.default_rng(0)
    points = [*rng.normal(0, 500, (200, 2)), *itertools.product(SPECIAL, repeat=2)]
    for start in ([0.0, 4.0], [0.0, 0.0], [-3.0, 8.0]):
        for along in ([10000.0, 0.0], [0.0, 50.0], [-100.0, 0.0], [0.0, -7.0]):  # the lane's end, from its start
            end = np.add(start, along)
            lane = StraightLane(start, end)
            fast = StraightLane(start, end)
            assert fast_traffic._axis_aligned(fast)
            fast.__class__ = fast_traffic.FastStraightLane
            fast.prepare()
            for p in points:
                p = np.array(p, dtype=float)
                assert all(map(_same, fast.local_coordinates(p), lane.local_coordinates(p))), p
    assert not fast_traffic._axis_aligned(StraightLane([0.0, 0.0], [3.0, 4.0]))


def test_surely_apart_never_contradicts_highway_env():
    """Where the shortcut says two vehicles cannot meet, highway-env's polygons say so too."""
    rng = np.random.default_rng(1)
    apart = 0
    for _ in range(1000):
        a, b = (IDMVehicle(None, rng.normal(0, 4, 2), rng.normal(0, 0.3), rng.uniform(0, 30)) for _ in range(2))
        a.__class__ = fast_traffic.FastIDMVehicle
        dt = 0.2
        if a.surely_apart(b, dt):
            apart += 1
            assert are_polygons_intersecting(a.polygon(), b.polygon(), a.velocity * dt, b.velocity * dt)[:2] == \
                (False, False)
    assert 100 < apart < 950
