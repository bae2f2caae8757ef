"""Preference models as objects: each owns its learners, gives pair logits and fits to answers.

:class:`ExpectationModel` is EPS's (``u^_H`` read through the learned dynamics ``T^_A``);
:class:`BradleyTerryModel` is DRLHP's (``sum_t r^``). A :class:`PreferenceLearner` and the
selectors use only this interface, so a new model is one class.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from eps_torchrl.modules.learners import GaussianDynamics, SurrogateReward
from eps_torchrl.preferences.fitting import (
    bradley_terry_pair_logits,
    expectation_pair_logits,
    fit_dynamics,
    fit_reward,
    with_log_t_hat,
)
from eps_torchrl.transforms.reshaped_reward import EnsembleMeanSurrogate


class PreferenceModelError(RuntimeError):
    """A model was asked for a prediction it cannot give yet (no answer has been fitted)."""


class PreferenceModel(Protocol):
    """Maps segment pairs ``[N, 2, k]`` to preference logits ``[N, E]`` and learns from answers."""

    reward: SurrogateReward
    fitted: bool
    transitions_per_observe: int  # fresh buffer transitions :meth:`observe` learns from (0: none)

    def logits(self, pairs: TensorDictBase) -> torch.Tensor:
        """Per-member logits ``[N, E]``; raises :class:`PreferenceModelError` before any fit."""

    def pair_logits(self, pairs: TensorDictBase) -> torch.Tensor: ...

    def observe(self, transitions: TensorDictBase, seed: int) -> dict[str, float]: ...

    def prepare(self, pairs: TensorDictBase) -> TensorDictBase: ...

    def surrogate(self, pessimism: float = 0.0) -> TensorDictModuleBase: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class _RewardModel:
    """What both models share: the reward learner, the fitted flag, the surrogate module."""

    reward: SurrogateReward
    transitions_per_observe = 0

    def __init__(self, reward: SurrogateReward) -> None:
        self.reward, self.fitted = reward, False

    def surrogate(self, pessimism: float = 0.0) -> EnsembleMeanSurrogate:
        """``u = mean - pessimism * std`` over the reward's members, written to ``"surrogate_u"``
        (what :class:`~eps_torchrl.transforms.ReshapedReward` stores per transition)."""
        return EnsembleMeanSurrogate(self.reward, pessimism)

    def observe(self, transitions: TensorDictBase, seed: int) -> dict[str, float]:
        """Learns from fresh transitions of the buffer (only the expectation model does)."""
        return {}

    def prepare(self, pairs: TensorDictBase) -> TensorDictBase:
        """The pairs on the reward's device, with whatever the logits read that a fit holds
        fixed, computed once (the answers are stored on the CPU)."""
        return pairs.to(next(self.reward.parameters()).device)

    def logits(self, pairs: TensorDictBase) -> torch.Tensor:
        """Per-member logits ``[N, E]``; raises :class:`PreferenceModelError` before any fit."""
        self._check_fitted()
        return self.pair_logits(pairs)

    def _check_fitted(self) -> None:
        if not self.fitted:
            raise PreferenceModelError(f"{type(self).__name__} has no answers fitted yet; allowed: ask it "
                                       "after PreferenceLearner's first query round (or call fit first)")

    def state_dict(self) -> dict[str, Any]:
        return {"reward": self.reward.state_dict(), "fitted": self.fitted}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.reward.load_state_dict(state["reward"])
        self.fitted = bool(state.get("fitted", True))


class BradleyTerryModel(_RewardModel):
    """DRLHP: ``P[sigma1 > sigma2] = sigmoid(sum_t r^(1) - sum_t r^(2))`` (Christiano et al. 2017)."""

    def pair_logits(self, pairs: TensorDictBase) -> torch.Tensor:
        """The logits whether or not answers are fitted (the fit's own loss uses them)."""
        return bradley_terry_pair_logits(self.reward, pairs)


class ExpectationModel(_RewardModel):
    """EPS: her score of a segment is ``sum_t u^_H + log T^_A``, so ``T^_A`` is learned beside ``u^_H``.

    Args:
        reward: ``u^_H``.
        dynamics: ``T^_A``, fitted by NLL on fresh buffer transitions at every :meth:`observe`.
        dynamics_steps: gradient steps per :meth:`observe`.
        batch_size: transitions per dynamics step.
        bf16: the dynamics fit's forward in CPU bfloat16 autocast.
    """

    def __init__(self, reward: SurrogateReward, dynamics: GaussianDynamics, dynamics_steps: int = 20,
                 batch_size: int = 256, bf16: bool = False) -> None:
        super().__init__(reward)
        self.dynamics, self.dynamics_steps = dynamics, dynamics_steps
        self.batch_size, self.bf16 = batch_size, bf16
        self.optimizer = torch.optim.Adam(dynamics.parameters(), lr=1e-3)

    @property
    def transitions_per_observe(self) -> int:
        return self.dynamics_steps * self.batch_size

    def pair_logits(self, pairs: TensorDictBase) -> torch.Tensor:
        """The logits whether or not answers are fitted (the fit's own loss uses them)."""
        return expectation_pair_logits(self.reward, self.dynamics, pairs)

    def observe(self, transitions: TensorDictBase, seed: int) -> dict[str, float]:
        """``dynamics_steps`` NLL steps of ``T^_A`` on minibatches of ``batch_size`` drawn from
        ``transitions`` (:attr:`transitions_per_observe` fresh ones from the buffer)."""
        losses = fit_dynamics(self.dynamics, transitions, steps=self.dynamics_steps, batch_size=self.batch_size,
                              optimizer=self.optimizer, seed=seed, bf16=self.bf16)
        return {"prefs/dynamics_nll": losses[-1]}

    def prepare(self, pairs: TensorDictBase) -> TensorDictBase:
        return with_log_t_hat(self.dynamics, super().prepare(pairs))

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "dynamics": self.dynamics.state_dict(),
                "dyn_opt": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.dynamics.load_state_dict(state["dynamics"])
        self.optimizer.load_state_dict(state["dyn_opt"])


@dataclass
class RewardFitter:
    """Fits a model's reward to all answers so far by cross-entropy (fresh AdamW each round)."""

    epochs: int = 20
    lr: float = 1e-3
    batch_size: int = 64
    bf16: bool = False  # the forward in CPU bfloat16 autocast

    def __call__(self, model: PreferenceModel, pairs: TensorDictBase, labels: torch.Tensor,
                 seed: int) -> list[float]:
        """Fits ``model`` on ``pairs`` (already :meth:`~PreferenceModel.prepare`'d) and marks it fitted."""
        losses = fit_reward(model.reward, model.pair_logits, pairs, labels, epochs=self.epochs, lr=self.lr,
                            batch_size=self.batch_size, seed=seed, bf16=self.bf16)
        model.fitted = True
        return losses


MODELS = ("expectation", "bradley_terry")


def make_preference_model(name: str, reward: SurrogateReward, dynamics: GaussianDynamics | None = None,
                          **settings: Any) -> PreferenceModel:
    """``"expectation"`` (needs ``dynamics``) or ``"bradley_terry"``."""
    if name == "expectation":
        if dynamics is None:
            raise ValueError("model='expectation' needs dynamics=GaussianDynamics(...) (T^_A)")
        return ExpectationModel(reward, dynamics, **settings)
    if name == "bradley_terry":
        return BradleyTerryModel(reward)
    raise ValueError(f"model={name!r} is not allowed; allowed: {list(MODELS)}")
