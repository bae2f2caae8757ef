"""Per-step driving features in [0, 1] and the linear reward that 1-5 importance ratings give.

The appendix's raters rated average speed, distance to the front car, speed relative to
neighbouring cars and lane following on a 5-point scale; the true reward is the linear
combination those ratings weight. Collision is rated too: its weight is a penalty.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

FEATURES = ("speed", "distance", "relative_speed", "lane_keeping", "collision")
PENALTIES = ("collision",)  # features whose rating weights a cost, not a reward
RATING_RANGE = (1.0, 5.0)
# The population's typical importance ratings (1-5): raters are drawn around these, and the
# scenario's task reward uses them when no ratings are given.
DEFAULT_RATINGS = {"speed": 4, "distance": 4, "relative_speed": 2, "lane_keeping": 3, "collision": 5}


@dataclass(frozen=True)
class FeatureScales:
    """Where each feature saturates (a feature is 1 at or beyond its scale)."""

    speed_max: float = 30.0  # [m/s] forward speed scored 1
    safe_gap: float = 40.0  # [m] bumper gap to the front car scored 1
    relative_speed_span: float = 10.0  # [m/s] speed difference to neighbours scored 0
    neighbour_range: float = 50.0  # [m] longitudinal range of the "neighbouring cars"


def step_features(env, scales: FeatureScales = FeatureScales()) -> dict[str, float]:
    """The ego's features after a step of a highway-env ``env`` (its ``unwrapped`` scene)."""
    ego, road = env.vehicle, env.road
    forward = ego.speed * np.cos(ego.heading)
    front, _ = road.neighbour_vehicles(ego, ego.lane_index)
    gap = scales.safe_gap if front is None else ego.lane_distance_to(front) - ego.LENGTH
    others = [v for v in road.vehicles if v is not ego
              and abs(ego.lane_distance_to(v)) < scales.neighbour_range]
    mismatch = 0.0 if not others else abs(forward - np.mean([v.speed * np.cos(v.heading) for v in others]))
    longitudinal, lateral = ego.lane.local_coordinates(ego.position)
    half_width = ego.lane.width_at(longitudinal) / 2
    return {
        "speed": float(np.clip(forward / scales.speed_max, 0.0, 1.0)),
        "distance": float(np.clip(gap / scales.safe_gap, 0.0, 1.0)),
        "relative_speed": float(1.0 - np.clip(mismatch / scales.relative_speed_span, 0.0, 1.0)),
        "lane_keeping": float(1.0 - np.clip(abs(lateral) / half_width, 0.0, 1.0)),
        "collision": float(ego.crashed),
    }


def check_ratings(ratings: Mapping[str, float]) -> dict[str, float]:
    """Ratings as a plain dict, or a ValueError naming the unknown, missing or out-of-range one."""
    unknown = sorted(set(ratings) - set(FEATURES))
    if unknown:
        raise ValueError(f"unknown feature(s) {unknown} in the ratings; known features: {list(FEATURES)}")
    missing = [f for f in FEATURES if f not in ratings]
    if missing:
        raise ValueError(f"ratings are missing {missing}; rate every feature of {list(FEATURES)} from 1 to 5")
    lo, hi = RATING_RANGE
    for name, value in ratings.items():
        if not lo <= float(value) <= hi:
            raise ValueError(f"rating {name}={value} is outside the 1-5 importance scale")
    return {f: float(ratings[f]) for f in FEATURES}


class RatedReward:
    """``r = sum_f w_f * phi_f - c * collision`` with weights from 1-5 importance ratings.

    A rating of 1 ("not important") weighs 0 and 5 weighs most; the rewarded features' weights
    sum to 1, so a step of perfect driving earns 1, and a crash costs ``collision_cost * rating/5``.
    """

    def __init__(self, ratings: Mapping[str, float], collision_cost: float = 1.0) -> None:
        self.ratings = check_ratings(ratings)
        if collision_cost < 0:
            raise ValueError(f"collision_cost={collision_cost} must be >= 0")
        raw = np.array([(self.ratings[f] - 1.0) / 4.0 if f not in PENALTIES else 0.0 for f in FEATURES])
        total = raw.sum()
        weights = raw / total if total > 0 else raw
        for i, name in enumerate(FEATURES):
            if name in PENALTIES:
                weights[i] = -collision_cost * self.ratings[name] / RATING_RANGE[1]
        self.weights = weights  # [len(FEATURES)], in FEATURES order

    def __call__(self, features):
        """Reward of feature vectors ``[..., len(FEATURES)]`` (numpy or torch) or one feature dict."""
        if isinstance(features, Mapping):
            return float(np.dot([features[f] for f in FEATURES], self.weights))
        weights = self.weights
        if not isinstance(features, np.ndarray):  # a torch tensor
            weights = features.new_tensor(weights)
        return features @ weights
