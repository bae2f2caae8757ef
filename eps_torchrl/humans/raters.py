"""Synthetic raters of the driving domain (appendix A.2): ratings, a dry-road belief, answers, 1-10 marks.

Each rater rates the driving features' importance 1-5 (her ``R_H`` is the rated linear
reward) and believes the ego brakes as on a dry road: she expects the ego's next speed to be
the dry-road speed for the same meta-action, with spread ``speed_std``. She scores a step by
``R_H + log T_H(speed' | s, a)`` (``S_H`` of docs/method.md), answers segment pairs like the
navigation humans, and marks a whole test drive 1-10. A panel answers queries in turn and
keeps who answered; test marks come from a panel held out from training.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from eps_torchrl.envs.highway.features import DEFAULT_RATINGS, FEATURES, RatedReward, check_ratings
from eps_torchrl.humans.scoring import LabelerSettings, ScoringLabeler
from eps_torchrl.preferences.dataset import PreferenceDataset

SEGMENT_KEYS = (("next", "features"), ("next", "speed"), ("next", "dry_speed"))
# What a preference dataset keeps beside the navigation keys: her scores' inputs, and the
# speed before the step (the base of the learned T^_A of the ego's speed).
EXTRA_KEYS = ("speed", *SEGMENT_KEYS)
BELIEFS = ("dry", "true")  # expects dry-road braking / knows how the road really brakes
MARK_RANGE = (1, 10)


@dataclass(frozen=True)
class RaterProfile:
    """Who a rater is: her importance ratings, rationality and belief about braking."""

    name: str
    ratings: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_RATINGS))
    beta: float = 1.0
    mistake_rate: float = 0.0
    speed_std: float = 1.0  # [m/s] her spread about the ego's next speed
    belief: str = "dry"
    mark_noise: float = 0.5  # std of her 1-10 marks around the one her score gives

    def __post_init__(self) -> None:
        check_ratings(self.ratings)
        if self.belief not in BELIEFS:
            raise ValueError(f"belief={self.belief!r} is not one of {list(BELIEFS)}")
        if not self.speed_std > 0:
            raise ValueError(f"speed_std={self.speed_std} must be > 0 m/s")
        if self.mark_noise < 0:
            raise ValueError(f"mark_noise={self.mark_noise} must be >= 0")


class SyntheticRater(ScoringLabeler):
    """One rater: scores steps by her rated reward and her belief about the ego's next speed.

    Args:
        profile: who she is.
        horizon: decision steps of a whole drive (anchors her 1-10 marks).
        collision_cost: scale of the collision penalty in her reward (as the env's).
        seed: seed of her answers and marks.
    """

    segment_keys = SEGMENT_KEYS

    def __init__(self, profile: RaterProfile, horizon: int = 30, collision_cost: float = 1.0,
                 seed: int = 0) -> None:
        super().__init__(LabelerSettings(beta=profile.beta, mistake_rate=profile.mistake_rate),
                         profile.name, seed)
        self.profile, self.horizon = profile, int(horizon)
        self.reward = RatedReward(profile.ratings, collision_cost)

    def belief_log_prob(self, segments: TensorDictBase) -> torch.Tensor:
        """``log N(speed'; the speed she expects, speed_std)`` per step ``[..., k]``."""
        self.check_segments(segments)
        nxt = segments["next"]
        speed = nxt["speed"].reshape(nxt.batch_size)
        expected = nxt["dry_speed"].reshape(nxt.batch_size) if self.profile.belief == "dry" else speed
        return torch.distributions.Normal(expected, self.profile.speed_std).log_prob(speed)

    def step_scores(self, segments: TensorDictBase) -> torch.Tensor:
        """``R_H(features) + log N(speed'; expected speed', speed_std)`` per step ``[..., k]``."""
        log_t = self.belief_log_prob(segments)
        return self.reward(segments["next", "features"].to(log_t.dtype)) + log_t

    def mark_anchors(self) -> tuple[float, float]:
        """Her scores of a 1 and a 10: a whole drive of nothing she values with the motion two
        spreads off what she expects, then a crash; a whole drive of everything she values, as expected."""
        c0 = -math.log(self.profile.speed_std * math.sqrt(2 * math.pi))
        best = float(self.reward.weights.clip(min=0).sum())
        crash = float(self.reward.weights[FEATURES.index("collision")])
        return self.horizon * (c0 - 2.0) + crash, self.horizon * (best + c0)

    def drive_score(self, episode: TensorDictBase) -> float:
        """Her summed score of a whole drive ``[T]``; the decisions a crash cut off count at her
        1-anchor's per-step score (else crashing early would spare a drive its bad steps)."""
        score = float(self.step_scores(episode).sum())
        missing = self.horizon - episode.shape[0]
        if missing > 0 and bool(episode["next", "terminated"][-1].any()):
            c0 = -math.log(self.profile.speed_std * math.sqrt(2 * math.pi))
            score += missing * (c0 - 2.0)
        return score

    def mark(self, episodes: Sequence[TensorDictBase]) -> torch.Tensor:
        """Her 1-10 marks of whole drives (each ``[T]``, unpadded): her drive score placed
        between her anchors, plus her noise, rounded."""
        lo, hi = self.mark_anchors()
        scores = torch.tensor([self.drive_score(ep) for ep in episodes])
        raw = 1 + 9 * (scores - lo) / (hi - lo)
        raw = raw + self.profile.mark_noise * torch.randn(len(episodes), generator=self._rng)
        return raw.round().clamp(*MARK_RANGE)


def draw_profiles(n: int, seed: int = 0, belief: str = "dry", spread: float = 0.8,
                  prefix: str = "rater") -> list[RaterProfile]:
    """``n`` raters whose ratings scatter (``spread`` rating points) around the typical ones."""
    if n < 1:
        raise ValueError(f"n={n} raters: need at least 1")
    rng = np.random.default_rng(seed)
    profiles = []
    for i in range(n):
        ratings = {f: float(np.clip(np.rint(DEFAULT_RATINGS[f] + spread * rng.normal()), 1, 5))
                   for f in FEATURES}
        profiles.append(RaterProfile(
            name=f"{prefix}{i}", ratings=ratings, beta=float(np.exp(rng.uniform(np.log(0.5), np.log(2.0)))),
            mistake_rate=float(rng.uniform(0.0, 0.1)), speed_std=float(rng.uniform(0.7, 1.5)),
            belief=belief, mark_noise=float(rng.uniform(0.3, 1.0))))
    return profiles


def typical_rater(profiles: Sequence[RaterProfile], belief: str = "dry") -> RaterProfile:
    """A rater with the panel's mean ratings and middling rationality: the measures' "her"."""
    return RaterProfile(name="typical", ratings=mean_ratings(profiles), beta=1.0, speed_std=1.0, belief=belief,
                        mark_noise=0.0)


def training_and_test_panels(n_train: int = 15, n_test: int = 15, seed: int = 0,
                             belief: str = "dry") -> tuple[list[RaterProfile], list[RaterProfile]]:
    """Two disjoint panels from one population (the appendix recruited 15 of each)."""
    people = draw_profiles(n_train + n_test, seed=seed, belief=belief)
    train = [replace(p, name=f"train{i}") for i, p in enumerate(people[:n_train])]
    test = [replace(p, name=f"test{i}") for i, p in enumerate(people[n_train:])]
    return train, test


def mean_ratings(profiles: Sequence[RaterProfile]) -> dict[str, float]:
    """The panel's mean importance ratings: the task reward's ratings (appendix A.2)."""
    return {f: float(np.mean([p.ratings[f] for p in profiles])) for f in FEATURES}


class RaterPanel:
    """Several raters answering queries in turn; each answer keeps who gave it.

    Pairs go to raters in a random order fixed by ``seed`` (so every rater answers about as
    many); ``label`` keeps the pairs' order, ``answer`` groups them by rater for the dataset.
    """

    def __init__(self, profiles: Sequence[RaterProfile], horizon: int = 30, collision_cost: float = 1.0,
                 seed: int = 0) -> None:
        if not profiles:
            raise ValueError("a rater panel needs at least one profile")
        names = [p.name for p in profiles]
        if len(set(names)) != len(names):
            raise ValueError(f"rater names must be unique, got {names}")
        self.raters = [SyntheticRater(p, horizon, collision_cost, seed=seed + 1 + i)
                       for i, p in enumerate(profiles)]
        self.name = "panel"
        self.extra_keys = EXTRA_KEYS
        self._rng = torch.Generator().manual_seed(seed)

    def _assign(self, n: int) -> torch.Tensor:
        return torch.randint(len(self.raters), (n,), generator=self._rng)

    def label(self, pairs: TensorDictBase) -> TensorDict:
        """Answers to pairs ``[N, 2, k]`` as :meth:`ScoringLabeler.label`, plus ``rater`` ``[N]``."""
        who = self._assign(pairs.shape[0])
        parts = {}
        for i, rater in enumerate(self.raters):
            rows = (who == i).nonzero().squeeze(-1)
            if len(rows):
                parts[i] = (rows, rater.label(pairs[rows]))
        out = TensorDict({"label": torch.empty(len(who)), "skipped": torch.zeros(len(who), dtype=torch.bool),
                          "score": torch.empty(len(who), 2), "rater": who}, batch_size=[len(who)])
        for rows, answers in parts.values():
            out[rows] = answers.update({"rater": who[rows]})
        return out

    def answer(self, pairs: TensorDictBase) -> PreferenceDataset:
        """The labeler interface of the preference recipes: the panel's answers, rater by rater."""
        answers = self.label(pairs)
        out = PreferenceDataset(pairs.shape[-1], extra_keys=EXTRA_KEYS)
        for i, rater in enumerate(self.raters):
            rows = (answers["rater"] == i).nonzero().squeeze(-1)
            if len(rows):
                out.append(pairs[rows], answers["label"][rows], rater.name, skipped=answers["skipped"][rows])
        return out

    def mark(self, episodes: Sequence[TensorDictBase]) -> torch.Tensor:
        """Every rater's 1-10 marks of the drives: ``[raters, episodes]``."""
        return torch.stack([r.mark(episodes) for r in self.raters])

    def state_dict(self) -> dict:
        return {"rng": self._rng.get_state(), "raters": [r.state_dict() for r in self.raters]}

    def load_state_dict(self, state: dict) -> None:
        self._rng.set_state(state["rng"])
        for rater, s in zip(self.raters, state["raters"], strict=True):
            rater.load_state_dict(s)
