"""highway-env's kinematics observation, the same numbers without pandas.

highway-env builds two pandas tables for every step's observation (a fifth of a
step's time); :class:`Kinematics` computes the same float32 array from the same
vehicles with plain arithmetic. It covers the observation tsc configures
(:func:`tsc.envs.highway.road_config`: unnormalised, vehicles sorted by distance,
features among presence, x, y, vx, vy); tests/test_parallel_envs.py checks it
against highway-env's own. Imported only where highway-env is installed.
"""

from __future__ import annotations

import numpy as np
from highway_env.envs.common.observation import KinematicObservation
from highway_env.vehicle.kinematics import Vehicle

COVERED = ("presence", "x", "y", "vx", "vy")


class Kinematics(KinematicObservation):
    def __init__(self, env, **config):
        super().__init__(env, **config)
        if self.normalize or self.order != "sorted" or not set(self.features) <= set(COVERED):
            raise ValueError(f"Kinematics covers unnormalised, sorted observations of {list(COVERED)}, not {config}")
        self.box = self.space()  # highway-env builds a new gymnasium Box at every call

    def observe(self) -> np.ndarray:
        if not self.env.road:
            return np.zeros(self.box.shape)
        ego = self.observer_vehicle
        close = self.env.road.close_objects_to(ego, self.env.PERCEPTION_DISTANCE, count=self.vehicles_count - 1,
                                               see_behind=self.see_behind, sort=True,
                                               vehicles_only=not self.include_obstacles)
        origin = None if self.absolute else ego
        rows = [self._row(ego, None)] + [self._row(v, origin) for v in close[-self.vehicles_count + 1:]]
        obs = np.zeros((self.vehicles_count, len(self.features)))
        obs[:len(rows)] = rows
        return obs.astype(self.box.dtype)

    def _row(self, thing, origin) -> list[float]:
        """``thing.to_dict(origin)``'s features, as highway-env computes them."""
        if not isinstance(thing, Vehicle):  # an obstacle: its own dict
            values = thing.to_dict(origin, observe_intentions=self.observe_intentions)
            return [values[f] for f in self.features]
        values = {"presence": 1, "x": thing.position[0], "y": thing.position[1], "vx": thing.velocity[0],
                  "vy": thing.velocity[1]}
        if origin is not None:
            position, velocity = origin.position, origin.velocity
            for key, value in (("x", position[0]), ("y", position[1]), ("vx", velocity[0]), ("vy", velocity[1])):
                values[key] -= value
        return [values[f] for f in self.features]
