"""The driving domain as a recipe sees it: which road trains and which evaluates, the scenario's
overrides and the rater panels (``configs/domain/highway.yaml``), checked at start-up.

Importing this needs no highway-env; making its envs does.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase

ROAD_NAMES = ("dry", "sleet")
SCENARIO_KEYS = (
    "lanes_count", "vehicles_count", "duration", "policy_frequency", "simulation_frequency", "ego_lane",
    "ego_speed", "lead_gap", "lead_brake_time", "lead_deceleration", "lead_final_speed", "traffic_speed",
    "friction", "friction_lag", "collision_cost",
)


# What the driving domain cannot do, and why (the config checks name the reason).
UNSUPPORTED = {
    "oracle": "its T_A is a simulator, no closed form",
    "people": "its raters are synthetic",
    "paths": "paths are a navigation measure",
    "policy_shaping": "not built for discrete actions yet",
    "task_reward_bound": "the raters' R_H is their own rating, not r_A",
}


@dataclass(frozen=True)
class DrivingDomain:
    """Appendix A.2's set-up as a :class:`~eps_torchrl.envs.domain.Domain`. The agents learn and are
    tested on ``eval_road`` by default (their real world); the raters believe the dry road.

    ``world="human"`` is the dry road her belief holds. Queries are answered by the training
    rater panel; the measures use its typical rater; test drives are marked by held-out raters.
    """

    name: str = "highway"
    train_road: str = "sleet"
    eval_road: str = "sleet"
    scenario: Mapping[str, Any] = field(default_factory=dict)
    train_raters: int = 15
    test_raters: int = 15
    raters_seed: int = 0
    failure_key: str = "crashed"
    discrete_actions: bool = True
    human_reward_is_task_reward: bool = False
    unsupported: Mapping[str, str] = field(default_factory=lambda: dict(UNSUPPORTED))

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

    def make_road_env(self, road: str, num_envs: int, seed: int):
        """A :class:`~eps_torchrl.envs.highway.torchrl_env.DrivingEnv` of this domain on ``road``."""
        from eps_torchrl.envs.highway.torchrl_env import make_driving_env

        return make_driving_env(road, num_envs=num_envs, seed=seed, ratings=self.task_ratings(),
                                **self.scenario)

    # ------------------------------------------------------------------ the Domain interface
    def check_available(self) -> None:
        """Raises ImportError naming the extra when highway-env is not installed."""
        try:
            import highway_env  # noqa: F401
        except ImportError as err:
            raise ImportError("domain=highway needs the highway extra: pip install -e '.[highway]'") from err

    def _road(self, world: str, road: str) -> str:
        from eps_torchrl.envs.domain import check_world

        check_world(world)
        return "dry" if world == "human" else road

    def make_env(self, num_envs: int, seed: int, *, world: str = "agent", exploring_starts: float = 0.0,
                 device: str = "cpu", belief: Any = None):
        """The training road (``world="human"``: the dry road she believes); CPU only."""
        return self.make_road_env(self._road(world, self.train_road), num_envs=num_envs, seed=seed)

    def make_eval_env(self, num_envs: int, seed: int, *, world: str = "agent", device: str = "cpu",
                      belief: Any = None):
        return self.make_road_env(self._road(world, self.eval_road), num_envs=num_envs, seed=seed)

    def make_learners(self, model: str, members: int) -> tuple[Any, Any]:
        """The flat kinematics (in ``[-1, 1]``) and the one-hot meta-action; ``T^_A`` models the ego's
        next speed, the part of the state the raters' belief is about."""
        from eps_torchrl.modules import GaussianDynamics, SurrogateReward

        obs_dim, act_dim, obs_range = 5 * 5, 5, (-1.0, 1.0)
        dynamics = (GaussianDynamics(obs_dim, act_dim, obs_range=obs_range, target=("next", "speed"),
                                     base="speed", target_dim=1, target_range=(0.0, 40.0))
                    if model == "expectation" else None)
        return dynamics, SurrogateReward(obs_dim, act_dim, members=members, obs_range=obs_range)

    @staticmethod
    def _belief(kind: str) -> str:
        if kind not in ("default", "unbiased"):
            raise ValueError(f"human={kind!r} is not allowed for domain=highway; "
                             "allowed: 'default', 'unbiased'")
        return "true" if kind == "unbiased" else "dry"

    def labeler(self, kind: str, seed: int, belief: Any = None, **settings: Any):
        """The training rater panel (dry-road belief; ``"unbiased"``: they know the road)."""
        from eps_torchrl.humans.raters import RaterPanel, training_and_test_panels

        train, _ = training_and_test_panels(self.train_raters, self.test_raters, self.raters_seed,
                                            self._belief(kind))
        return RaterPanel(train, horizon=self.horizon, seed=seed)

    def human(self, kind: str, seed: int, belief: Any = None, **settings: Any):
        """The training panel's typical rater."""
        from eps_torchrl.humans.raters import SyntheticRater, typical_rater

        panel = self.labeler(kind, seed)
        return SyntheticRater(typical_rater([r.profile for r in panel.raters], self._belief(kind)),
                              horizon=self.horizon)

    def default_human(self, seed: int = 0) -> None:
        return None  # SAC's drives are marked by the raters (benchmarks/highway_table1.py), not scored here

    def episode_measures(self, episodes) -> dict[str, float]:
        return {}

    def save_figures(self, run_dir: Path, episodes, title: str, policy, logger, step: int, seed: int) -> None:
        """``drive.gif``, one test drive, and the W&B video panel."""
        from eps_torchrl.evaluation.driving import log_video, record_drive, save_gif

        gif = save_gif(record_drive(policy, self, self.eval_road, seed=seed), Path(run_dir) / "drive.gif")
        log_video(logger, "eval/drive", gif, step=step)

    def save_believed_figures(self, run_dir: Path, episodes) -> None:
        return None  # the dry road's drives are kept in expected_trajectories.pt; no map to draw

    def evaluation_figure(self, episodes: TensorDictBase, title: str) -> None:
        return None  # a drive is a GIF (rendered once, at the end: it costs seconds), not a map

    def pair_picture(self, first: torch.Tensor, second: torch.Tensor) -> None:
        return None  # segments are kinematics, not positions on a map
