"""A labeler that answers segment-pair queries from a per-step score, with benchmark irrationalities.

Subclasses say how one step is scored (``step_scores``); the segment score, the preference
probability with rationality ``beta``, mistakes, "equally good" ties, skips and myopic
discounting are shared by the navigation humans and the driving raters.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from eps_torchrl.preferences.dataset import PreferenceDataset


@dataclass(frozen=True)
class LabelerSettings:
    """How she answers. ``beta=inf`` with ``deterministic`` gives a perfectly rational oracle."""

    beta: float = 1.0
    mistake_rate: float = 0.0  # probability of flipping a strict answer
    equal_margin: float = 0.0  # |S1 - S2| below this -> "equally good" (0.5)
    skip_threshold: float | None = None  # max(S1, S2) below this -> skipped
    myopic_discount: float = 1.0  # weight gamma^(k-1-t): < 1 remembers the end best
    deterministic: bool = False  # answer by the most likely choice instead of sampling

    def __post_init__(self) -> None:
        if not self.beta > 0:
            raise ValueError(f"beta={self.beta} must be > 0")
        if not 0.0 <= self.mistake_rate <= 1.0:
            raise ValueError(f"mistake_rate={self.mistake_rate} must be in [0, 1]")
        if not (math.isfinite(self.equal_margin) and self.equal_margin >= 0):
            raise ValueError(f"equal_margin={self.equal_margin} must be a finite number >= 0")
        if self.skip_threshold is not None and not math.isfinite(self.skip_threshold):
            raise ValueError(f"skip_threshold={self.skip_threshold} must be a finite number or None")
        if not 0.0 < self.myopic_discount <= 1.0:
            raise ValueError(f"myopic_discount={self.myopic_discount} must be in (0, 1]")


class ScoringLabeler(ABC):
    """Answers pairs ``[N, 2, k]`` by the softmax of segment scores (``S_H`` of docs/method.md).

    Args:
        settings: how she answers.
        name: recorded as the annotator of her answers.
        seed: seed of her own generator (sampled answers and mistakes).
    """

    segment_keys: Sequence = ()  # the keys a segment must carry for ``step_scores``

    def __init__(self, settings: LabelerSettings | None = None, name: str = "synthetic", seed: int = 0) -> None:
        self.settings = settings or LabelerSettings()
        self.name = name
        self._rng = torch.Generator().manual_seed(seed)

    @abstractmethod
    def step_scores(self, segments: TensorDictBase) -> torch.Tensor:
        """Per-step score of segments ``[..., k]`` -> ``[..., k]``."""

    @abstractmethod
    def belief_log_prob(self, segments: TensorDictBase) -> torch.Tensor:
        """Her ``log T_H(s'|s,a)`` per step ``[..., k]`` (the motion part of the step score)."""

    def check_segments(self, segments: TensorDictBase) -> None:
        """A KeyError naming the keys ``step_scores`` needs and the segments lack."""
        missing = [k for k in self.segment_keys if k not in segments.keys(include_nested=True)]
        if missing:
            raise KeyError(f"segments lack key(s) {missing}; needed: {list(self.segment_keys)}")

    def segment_scores(self, segments: TensorDictBase) -> torch.Tensor:
        """``S_H`` of segments ``[..., k]`` -> ``[...]`` (with her myopic weights), on the CPU.

        She scores on the CPU, where her belief and her answers' generator live, whatever
        device the segments come from: her answers are then the same on every device.
        """
        per_step = self.step_scores(segments.cpu())
        k = per_step.shape[-1]
        gamma = self.settings.myopic_discount
        weights = gamma ** torch.arange(k - 1, -1, -1, dtype=per_step.dtype, device=per_step.device)
        return (per_step * weights).sum(-1)

    def preference_probability(self, pairs: TensorDictBase) -> torch.Tensor:
        """``P_H[sigma1 > sigma2]`` for pairs ``[N, 2, k]`` (before mistakes, ties, skips)."""
        scores = self.segment_scores(pairs)
        return torch.sigmoid(self.settings.beta * (scores[:, 0] - scores[:, 1]))

    # ------------------------------------------------------------------ answers
    def label(self, pairs: TensorDictBase) -> TensorDict:
        """Her answers to pairs ``[N, 2, k]``.

        Returns:
            ``label`` (``mu(1)``: 1 first preferred, 0 second, 0.5 equally good),
            ``skipped`` (bool; label is NaN there) and ``score`` ``[N, 2]``.
        """
        if pairs.ndim != 3 or pairs.shape[1] != 2:
            raise ValueError(f"pairs must be shaped [N, 2, k], got {list(pairs.shape)}")
        s = self.settings
        scores = self.segment_scores(pairs)
        p_first = torch.sigmoid(s.beta * (scores[:, 0] - scores[:, 1]))
        n = p_first.shape[0]
        if s.deterministic:
            first = scores[:, 0] > scores[:, 1]
        else:
            first = torch.rand(n, generator=self._rng, device=self._rng.device) < p_first
        mistakes = torch.rand(n, generator=self._rng, device=self._rng.device) < s.mistake_rate
        first = first ^ mistakes
        label = first.float()
        tie = (scores[:, 0] - scores[:, 1]).abs() < s.equal_margin
        label = torch.where(tie, torch.full_like(label, 0.5), label)
        skipped = torch.zeros(n, dtype=torch.bool, device=scores.device)
        if s.skip_threshold is not None:
            skipped = scores.max(1).values < s.skip_threshold
        label = torch.where(skipped, torch.full_like(label, float("nan")), label)
        return TensorDict({"label": label, "skipped": skipped, "score": scores}, batch_size=[n])

    def answer(self, pairs: TensorDictBase) -> PreferenceDataset:
        """The labeler interface of the preference recipes: her answers as a dataset."""
        answers = self.label(pairs)
        out = PreferenceDataset(pairs.shape[-1])
        out.append(pairs, answers["label"], self.name, skipped=answers["skipped"])
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self._rng.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._rng.set_state(state["rng"])

