"""The braking scenario (appendix A.2): the ego follows a car that brakes hard at a random moment.

A highway-env ``HighwayEnv`` subclass: the ego (:class:`FrictionVehicle`) drives in the middle
lane behind a :class:`BrakingLeadVehicle`, with IDM traffic in the side lanes. Actions are the
five meta-actions with target speeds down to standstill. The reward is the rated linear
reward of :mod:`features`; the features, the ego's speed and the speed a dry road would have
given are in every step's ``info``. ``road="sleet"`` bounds and lags braking.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from highway_env.envs.common.action import action_factory
from highway_env.envs.common.observation import observation_factory
from highway_env.envs.highway_env import HighwayEnv
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle

from eps_torchrl.envs.highway.features import DEFAULT_RATINGS, FEATURES, RatedReward, step_features
from eps_torchrl.envs.highway.observation import NumpyKinematics
from eps_torchrl.envs.highway.vehicles import BrakingLeadVehicle, FrictionVehicle

ROADS = {"dry": {"friction": 1.0, "friction_lag": 0.0}, "sleet": {"friction": 0.35, "friction_lag": 0.4}}


class EgoCollisionRoad(Road):
    """A road that tests collisions only for vehicles that check them (the ego).

    highway-fast-v0 switches the other cars' checks off but still loops over every pair in
    Python; this loops over the checking vehicles only, with the same outcome.
    """

    def step(self, dt: float) -> None:
        for vehicle in self.vehicles:
            vehicle.step(dt)
        for vehicle in self.vehicles:
            if vehicle.check_collisions:
                for other in self.vehicles:
                    if other is not vehicle:
                        vehicle.handle_collisions(other, dt)
                for other in self.objects:
                    vehicle.handle_collisions(other, dt)


class BrakingHighwayEnv(HighwayEnv):
    """Ego behind a hard-braking front car; ``friction`` < 1 makes the road slippery."""

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({
            "observation": {"type": "NumpyKinematics", "vehicles_count": 5,
                            "features": ["presence", "x", "y", "vx", "vy"]},
            "action": {"type": "DiscreteMetaAction", "target_speeds": list(np.linspace(0.0, 30.0, 7))},
            "lanes_count": 3, "vehicles_count": 4, "duration": 15, "policy_frequency": 2,
            "simulation_frequency": 10, "normalize_reward": False,
            "ego_lane": 1, "ego_speed": 25.0, "lead_gap": [25.0, 35.0], "lead_brake_time": [2.0, 6.0],
            "lead_deceleration": 6.0, "lead_final_speed": 0.0, "traffic_speed": [20.0, 25.0],
            "friction": 1.0, "friction_lag": 0.0, "ratings": dict(DEFAULT_RATINGS), "collision_cost": 1.0,
        })
        return config

    def configure(self, config: dict) -> None:
        super().configure(config)
        check_scenario_config(self.config)
        self.rated_reward = RatedReward(self.config["ratings"], self.config["collision_cost"])

    def define_spaces(self) -> None:
        obs_config = dict(self.config["observation"])
        if obs_config.get("type") == "NumpyKinematics":
            obs_config.pop("type")
            self.observation_type = NumpyKinematics(self, **obs_config)
        else:
            self.observation_type = observation_factory(self, self.config["observation"])
        self.action_type = action_factory(self, self.config["action"])
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    def _create_road(self) -> None:
        network = RoadNetwork.straight_road_network(self.config["lanes_count"], speed_limit=30)
        self.road = EgoCollisionRoad(network=network, np_random=self.np_random,
                                     record_history=self.config["show_trajectories"])

    def _create_vehicles(self) -> None:
        cfg, rng, road = self.config, self.np_random, self.road
        lane_index = ("0", "1", int(cfg["ego_lane"]))
        lane, x0 = road.network.get_lane(lane_index), 50.0
        ego = FrictionVehicle(road, lane.position(x0, 0.0), lane.heading_at(x0), cfg["ego_speed"],
                              friction=cfg["friction"], lag=cfg["friction_lag"],
                              target_speeds=np.asarray(cfg["action"]["target_speeds"], dtype=float))
        gap = rng.uniform(*cfg["lead_gap"])
        lead = BrakingLeadVehicle(road, lane.position(x0 + gap, 0.0), lane.heading_at(x0), cfg["ego_speed"],
                                  brake_at=rng.uniform(*cfg["lead_brake_time"]),
                                  deceleration=cfg["lead_deceleration"], final_speed=cfg["lead_final_speed"])
        self.controlled_vehicles, self.lead = [ego], lead
        road.vehicles.extend([ego, lead])
        side_lanes = [i for i in range(cfg["lanes_count"]) if i != lane_index[2]]
        placed: list[tuple[int, float]] = []
        for _ in range(cfg["vehicles_count"]):
            for _attempt in range(20):  # rejection-sample a free spot in a side lane
                lane_id, x = int(rng.choice(side_lanes)), x0 + rng.uniform(-20.0, 80.0)
                if all(j != lane_id or abs(x - xj) > 15.0 for j, xj in placed):
                    break
            else:
                continue
            placed.append((lane_id, x))
            side = road.network.get_lane(("0", "1", lane_id))
            speed = rng.uniform(*cfg["traffic_speed"])
            car = IDMVehicle(road, side.position(x, 0.0), side.heading_at(x), speed)
            car.randomize_behavior()
            car.check_collisions = False  # as highway-fast-v0: only the ego's collisions matter
            road.vehicles.append(car)

    def _rewards(self, action) -> dict[str, float]:
        return step_features(self)

    def _reward(self, action) -> float:
        self._features = step_features(self)
        return self.rated_reward(self._features)

    def _info(self, obs, action=None) -> dict:
        features = getattr(self, "_features", None) or step_features(self)
        self._features = None
        return {"speed": float(self.vehicle.speed), "dry_speed": float(self.vehicle.dry_speed),
                "crashed": bool(self.vehicle.crashed), "lead_braking": bool(self.lead.braking),
                "success": bool(not self.vehicle.crashed and self._is_truncated()),
                "features": np.array([features[f] for f in FEATURES], dtype=np.float32),
                "action": action}


def check_scenario_config(config: Mapping[str, Any]) -> None:
    """A ValueError naming the first bad scenario value (friction, lag, ranges, counts)."""
    if not float(config["friction"]) > 0:
        raise ValueError(f"friction={config['friction']} must be > 0 (1.0 is a dry road, 0.35 sleet)")
    if float(config["friction_lag"]) < 0:
        raise ValueError(f"friction_lag={config['friction_lag']} must be >= 0 seconds")
    lanes = int(config["lanes_count"])
    if not 0 <= int(config["ego_lane"]) < lanes:
        raise ValueError(f"ego_lane={config['ego_lane']} must be in [0, {lanes - 1}] for lanes_count={lanes}")
    for key in ("lead_gap", "lead_brake_time", "traffic_speed"):
        lo, hi = config[key]
        if not 0 <= lo <= hi:
            raise ValueError(f"{key}={list(config[key])} must be [low, high] with 0 <= low <= high")
    if not float(config["lead_deceleration"]) > 0:
        raise ValueError(f"lead_deceleration={config['lead_deceleration']} must be > 0 m/s^2")
    speeds = config["action"].get("target_speeds")
    if speeds is None or min(speeds) > 0:
        raise ValueError(f"action.target_speeds={speeds} must reach 0 m/s, or the ego cannot stop")


def make_highway(road: str = "dry", render_mode: str | None = None, **config: Any) -> BrakingHighwayEnv:
    """The braking scenario on a ``"dry"`` or ``"sleet"`` road; ``config`` overrides any key."""
    if road not in ROADS:
        raise ValueError(f"road={road!r} is not one of {sorted(ROADS)}")
    return BrakingHighwayEnv(config={**ROADS[road], **config}, render_mode=render_mode)

