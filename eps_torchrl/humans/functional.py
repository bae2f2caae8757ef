"""A synthetic human for any env with a continuous observation: her belief and reward as functions.

EPS's expectation model needs only two things of her: the dynamics she believes,
``log T_H(s' | s, a)``, and the reward she cares about, ``R_H(s, a, s')``. Her score of a step is
their sum, and she answers queries as every synthetic labeler here does (rationality ``beta``,
mistakes, ties, skips). Give each as a function ``(observation, action, next_observation) ->
[...]`` or as a TensorDictModule whose first out_key holds the value.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from eps_torchrl.humans.scoring import LabelerSettings, ScoringLabeler

OBS, ACT, NEXT_OBS = "observation", "action", ("next", "observation")
StepFunction = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor] | TensorDictModuleBase


class FunctionalHuman(ScoringLabeler):
    """Scores a step by ``R_H(s, a, s') + log T_H(s' | s, a)`` from two functions of yours.

    Args:
        belief_log_prob: her ``log T_H(s' | s, a)`` per step.
        reward: her ``R_H(s, a, s')`` per step (the task's reward if only her belief is biased).
        settings: how she answers (``LabelerSettings``).
        name: recorded as the annotator of her answers.
        seed: seed of her own generator.

    Each function receives tensors ``[..., dim]`` and must return ``[...]`` (one value a step);
    anything else is refused with the shapes named.
    """

    segment_keys = (OBS, ACT, NEXT_OBS)

    def __init__(self, belief_log_prob: StepFunction, reward: StepFunction,
                 settings: LabelerSettings | None = None, name: str = "functional-human",
                 seed: int = 0) -> None:
        super().__init__(settings, name=name, seed=seed)
        for label, fn in (("belief_log_prob", belief_log_prob), ("reward", reward)):
            if not callable(fn):
                raise TypeError(f"{label}={fn!r} is not allowed; allowed: a function (obs, action, next_obs) "
                                "-> [...] or a TensorDictModule")
        self._belief, self._reward = belief_log_prob, reward

    def _per_step(self, fn: StepFunction, what: str, segments: TensorDictBase) -> torch.Tensor:
        self.check_segments(segments)
        if isinstance(fn, TensorDictModuleBase):
            value = fn(segments.select(*fn.in_keys).clone(False)).get(fn.out_keys[0])
        else:
            value = fn(segments[OBS], segments[ACT], segments[NEXT_OBS])
        value = torch.as_tensor(value)
        if value.shape == (*segments.shape, 1):
            value = value.squeeze(-1)
        if value.shape != segments.shape:
            raise ValueError(f"{what} returned shape {list(value.shape)} for steps shaped "
                             f"{list(segments.shape)}; "
                             f"allowed: {list(segments.shape)} (one value a step) or {[*segments.shape, 1]}")
        if not torch.isfinite(value).all():
            raise ValueError(f"{what} returned a non-finite value (nan or inf); allowed: finite values")
        return value

    def belief_log_prob(self, segments: TensorDictBase) -> torch.Tensor:
        return self._per_step(self._belief, "belief_log_prob", segments)

    def reward(self, segments: TensorDictBase) -> torch.Tensor:
        """Her ``R_H`` per step ``[..., k]``."""
        return self._per_step(self._reward, "reward", segments)

    def step_scores(self, segments: TensorDictBase) -> torch.Tensor:
        return self.reward(segments) + self.belief_log_prob(segments)
