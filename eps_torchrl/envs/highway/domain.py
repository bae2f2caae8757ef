"""The driving domain as a recipe sees it: which road trains and which evaluates, the scenario's
overrides and the rater panels (``configs/domain/highway.yaml``), checked at start-up.

Importing this needs no highway-env; making its envs does.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

ROAD_NAMES = ("dry", "sleet")
SCENARIO_KEYS = (
    "lanes_count", "vehicles_count", "duration", "policy_frequency", "simulation_frequency", "ego_lane",
    "ego_speed", "lead_gap", "lead_brake_time", "lead_deceleration", "lead_final_speed", "traffic_speed",
    "friction", "friction_lag", "collision_cost",
)


@dataclass(frozen=True)
class DrivingDomain:
    """Appendix A.2's set-up. The agents learn and are tested on ``eval_road`` by default (their real
    world); the raters believe the dry road (see ``benchmarks/results/highway_table1.md``)."""

    name: str = "highway"
    train_road: str = "sleet"
    eval_road: str = "sleet"
    scenario: Mapping[str, Any] = field(default_factory=dict)
    train_raters: int = 15
    test_raters: int = 15
    raters_seed: int = 0

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any]) -> DrivingDomain:
        """Parses ``configs/domain/highway.yaml``; a ValueError names the first bad value."""
        spec = dict(spec)
        spec.pop("kind", None)
        raters = dict(spec.pop("raters", None) or {})
        unknown = sorted(set(spec) - {"name", "train_road", "eval_road", "scenario"})
        if unknown:
            raise ValueError(f"domain: unknown key(s) {unknown}; allowed: name, train_road, eval_road, "
                             "scenario, raters")
        for key in ("train_road", "eval_road"):
            if spec.get(key, "sleet") not in ROAD_NAMES:
                raise ValueError(f"domain.{key}={spec[key]!r} is not allowed; allowed: {list(ROAD_NAMES)}")
        scenario = dict(spec.get("scenario") or {})
        bad = sorted(set(scenario) - set(SCENARIO_KEYS))
        if bad:
            raise ValueError(f"domain.scenario: unknown key(s) {bad}; allowed: {list(SCENARIO_KEYS)}")
        if "friction" in scenario and not float(scenario["friction"]) > 0:
            raise ValueError(f"domain.scenario.friction={scenario['friction']} must be > 0")
        counts = {k: int(raters.pop(k, d)) for k, d in (("train", 15), ("test", 15), ("seed", 0))}
        if raters:
            raise ValueError(f"domain.raters: unknown key(s) {sorted(raters)}; allowed: train, test, seed")
        for key in ("train", "test"):
            if counts[key] < 1:
                raise ValueError(f"domain.raters.{key}={counts[key]} must be >= 1")
        return cls(name=spec.get("name", "highway"), train_road=spec.get("train_road", "sleet"),
                   eval_road=spec.get("eval_road", "sleet"), scenario=scenario,
                   train_raters=counts["train"], test_raters=counts["test"], raters_seed=counts["seed"])

    @property
    def horizon(self) -> int:
        """Decisions in one drive (the defaults are the scenario's, read without importing highway-env)."""
        duration = self.scenario.get("duration", 15)
        return int(round(duration * self.scenario.get("policy_frequency", 2)))

    def panels(self):
        """The training and the held-out test rater panels (profiles)."""
        from eps_torchrl.humans.raters import training_and_test_panels

        return training_and_test_panels(self.train_raters, self.test_raters, seed=self.raters_seed)

    def task_ratings(self) -> dict[str, float]:
        """The task reward's ratings: the training panel's mean importance ratings (appendix A.2)."""
        from eps_torchrl.humans.raters import mean_ratings

        return mean_ratings(self.panels()[0])

    def make_env(self, road: str, num_envs: int, seed: int):
        """A :class:`~eps_torchrl.envs.highway.torchrl_env.DrivingEnv` of this domain on ``road``."""
        from eps_torchrl.envs.highway.torchrl_env import make_driving_env

        return make_driving_env(road, num_envs=num_envs, seed=seed, ratings=self.task_ratings(),
                                **self.scenario)
