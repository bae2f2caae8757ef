"""highway-env's Kinematics observation computed with numpy arrays instead of pandas frames.

The stock ``KinematicObservation`` builds a pandas DataFrame every step, about half of a
step's time on a small road (measured on highway-env 1.12). This one gives the same array (a
test compares them on the same scenes) for the options the braking scenario uses and defers to the stock
code for the rest (shuffled order, intentions, curved lanes).
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.envs.common.observation import KinematicObservation
from highway_env.road.lane import StraightLane

_VEHICLE_FEATURES = ("presence", "x", "y", "vx", "vy", "heading", "cos_h", "sin_h")
_RELATIVE = ("x", "y", "vx", "vy")  # the features made relative to the observer


def _rows(objects: list, features: tuple[str, ...]) -> np.ndarray:
    """``[len(objects), len(features)]`` raw (absolute) features, as ``Vehicle.to_dict`` gives."""
    pos = np.array([o.position for o in objects], dtype=float).reshape(-1, 2)
    heading = np.array([o.heading for o in objects], dtype=float)
    speed = np.array([o.speed for o in objects], dtype=float)
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    columns = {"presence": np.ones(len(objects)), "x": pos[:, 0], "y": pos[:, 1],
               "vx": speed * cos_h, "vy": speed * sin_h, "heading": heading,
               "cos_h": cos_h, "sin_h": sin_h}
    return np.stack([columns[f] for f in features], axis=-1)


class NumpyKinematics(KinematicObservation):
    """Drop-in ``Kinematics`` observation (same options, same output) without pandas."""

    def _supported(self) -> bool:
        lane = self.observer_vehicle.lane
        return (self.order == "sorted" and not self.observe_intentions and isinstance(lane, StraightLane)
                and all(f in _VEHICLE_FEATURES for f in self.features))

    def observe(self) -> np.ndarray:
        if not self.env.road:
            return np.zeros(self.space().shape, dtype=self.space().dtype)
        if not self._supported():
            return super().observe()
        ego = self.observer_vehicle
        features = tuple(self.features)
        others = self._close_objects(ego)
        rows = _rows([ego, *others], features)
        if others and not self.absolute:
            for j, name in enumerate(features):
                if name in _RELATIVE:
                    rows[1:, j] -= rows[0, j]
        if self.normalize:
            rows = self._normalize(rows, features)
        obs = np.zeros((self.vehicles_count, len(features)))
        obs[: len(rows)] = rows[: self.vehicles_count]
        return obs.astype(self.space().dtype)

    def _close_objects(self, ego) -> list:
        """The stock ``Road.close_objects_to`` selection, one array operation per test."""
        road, lane = self.env.road, ego.lane
        vehicles = [v for v in road.vehicles if v is not ego]
        obstacles = list(road.objects) if self.include_obstacles else []
        candidates = vehicles + obstacles
        if not candidates:
            return []
        pos = np.array([o.position for o in candidates], dtype=float)
        near = np.linalg.norm(pos - ego.position, axis=1) < self.env.PERCEPTION_DISTANCE
        ego_s = float(np.dot(ego.position - lane.start, lane.direction))
        ahead = (pos - lane.start) @ lane.direction - ego_s  # lane_distance_to on a straight lane
        keep = near & (ahead > -2 * ego.LENGTH)
        if self.see_behind:
            keep[: len(vehicles)] = near[: len(vehicles)]
        index = np.flatnonzero(keep)
        index = index[np.argsort(np.abs(ahead[index]), kind="stable")][: self.vehicles_count - 1]
        return [candidates[i] for i in index]

    def _normalize(self, rows: np.ndarray, features: tuple[str, ...]) -> np.ndarray:
        if not self.features_range:
            super().normalize_obs({})  # the stock method sets its default ranges on first use
        for j, name in enumerate(features):
            if name in self.features_range:
                lo, hi = self.features_range[name]
                rows[:, j] = utils.lmap(rows[:, j], [lo, hi], [-1, 1])
                if self.clip:
                    rows[:, j] = np.clip(rows[:, j], -1, 1)
        return rows

