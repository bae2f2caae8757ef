"""The two learners of Algorithm 1 as TensorDictModules: ``T^_A`` and the surrogate ``u^_H``.

Both are Gaussian (appendix: mean and log-std from 2x256 ReLU nets), so ``log T^_A`` is a
closed-form log-density and ``u^_H`` carries the spread of the per-step residual
``R_H + log T_H - log T_A`` around its mean (docs/method.md). Ensembles are a stacked
member dimension, the last batch dimension of their outputs (``[..., E]``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from eps_torchrl.envs.motion import censored_log_prob
from eps_torchrl.modules.ensemble import EnsembleMLP
from eps_torchrl.modules.ranges import checked_range

OBS, ACT, NEXT_OBS = "observation", "action", ("next", "observation")
LOG_STD_MIN, LOG_STD_MAX = -6.0, 2.0


class _GaussianHead(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, out_dim: int, hidden: Sequence[int], members: int,
                 obs_range: tuple[float, float]) -> None:
        super().__init__()
        self.out_dim = out_dim
        self.net = EnsembleMLP(obs_dim + act_dim, 2 * out_dim, hidden, members, obs_dim, obs_range)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raw_mean, raw_log_std = self.net(obs, action.to(obs.dtype)).split(self.out_dim, -1)  # one-hot ints too
        # Soft clamp keeps the log-std's gradient alive at the bounds.
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(raw_log_std) + 1)
        return raw_mean, log_std


class _DynamicsNet(_GaussianHead):
    def __init__(self, obs_dim, act_dim, target_dim, hidden, members, obs_range, target_range):
        super().__init__(obs_dim, act_dim, target_dim, hidden, members, obs_range)
        self.target_range = target_range

    def forward(self, obs, action, base=None):
        delta, log_std = super().forward(obs, action)
        base = obs if base is None else base
        mean = (base.unsqueeze(-2) + delta).clamp(*self.target_range)  # rescaled to the domain
        return mean, log_std


class GaussianDynamics(TensorDictModule):
    """``T^_A(s' | s, a) = N(mean, diag(exp(log_std)^2))`` with the mean inside the domain.

    With ``walls`` (a navigation layout's ``wall_mask()``), the Gaussian is the proposal that
    the world's walls censor: a transition with ``s' == s`` is scored by the proposal's mass on
    walls (:func:`~eps_torchrl.envs.motion.censored_log_prob`), as the world generates it.
    Without, a density on such stuck transitions rewards a collapsing spread without bound.

    Writes ``("dynamics", "loc")`` and ``("dynamics", "log_std")``, each ``[..., E, obs_dim]``.
    ``obs_range`` (required) is the observation's ``(low, high)``, e.g. ``observation_range(env)``;
    the mean is clamped to it (or to ``target_range``).

    By default it models the next observation. ``target=("next", "speed"), base="speed"``
    models one part of the state instead (the driving raters' belief covers the ego's speed
    only): the mean is ``td[base] + delta`` clamped to ``target_range``.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int] = (256, 256),
                 members: int = 1, obs_range: tuple[float, float] | None = None,
                 walls: torch.Tensor | None = None, target: str | tuple[str, ...] = NEXT_OBS,
                 base: str = OBS, target_dim: int | None = None,
                 target_range: tuple[float, float] | None = None) -> None:
        target_dim = obs_dim if target_dim is None else target_dim
        obs_range = checked_range(obs_range, "GaussianDynamics")
        net = _DynamicsNet(obs_dim, act_dim, target_dim, hidden, members, obs_range, target_range or obs_range)
        in_keys = [OBS, ACT] if base == OBS else [OBS, ACT, base]
        super().__init__(net, in_keys=in_keys, out_keys=[("dynamics", "loc"), ("dynamics", "log_std")])
        if walls is not None and (obs_dim != 2 or walls.ndim != 2 or walls.dtype != torch.bool):
            raise ValueError(f"walls must be a [size, size] bool mask of a 2-D layout, got "
                             f"{walls.dtype} {list(walls.shape)} with obs_dim={obs_dim}")
        self.register_buffer("walls", walls, persistent=False)
        self.target, self.base = target, base

    def log_prob(self, td: TensorDictBase) -> torch.Tensor:
        """``log T^_A(s'|s,a)`` ``[..., E]`` of the transitions in ``td``."""
        mean, log_std = self.module(td[OBS], td[ACT], None if self.base == OBS else td[self.base])
        obs, next_obs = td[self.base].unsqueeze(-2), td[self.target].unsqueeze(-2)
        if self.walls is not None:
            return censored_log_prob(mean, log_std.exp(), obs.expand_as(mean), next_obs.expand_as(mean),
                                     self.walls)
        z = (next_obs - mean) / log_std.exp()
        return (-0.5 * z.square() - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)

    def nll(self, td: TensorDictBase) -> torch.Tensor:
        """Mean negative log-likelihood over members and transitions (the fitting loss)."""
        return -self.log_prob(td).mean()


class _RewardNet(_GaussianHead):
    def __init__(self, obs_dim, act_dim, hidden, members, obs_range, clip):
        super().__init__(obs_dim, act_dim, 1, hidden, members, obs_range)
        self.clip = clip

    def forward(self, obs, action):
        raw, log_std = super().forward(obs, action)
        mean = self.clip * torch.tanh(raw / self.clip)  # smooth clip to [-clip, clip]
        return mean.squeeze(-1), log_std.squeeze(-1)


class SurrogateReward(TensorDictModule):
    """``u^_H(s, a) ~ N(mean, exp(log_std)^2)`` with the mean smoothly clipped to ``[-clip, clip]``.

    Writes ``("surrogate", "loc")`` and ``("surrogate", "log_std")``, each ``[..., E]``.
    ``obs_range`` (required) is the observation's ``(low, high)``, e.g. ``observation_range(env)``.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int] = (256, 256),
                 members: int = 1, obs_range: tuple[float, float] | None = None,
                 clip: float = 200.0) -> None:
        if clip <= 0:
            raise ValueError(f"clip={clip} must be > 0")
        obs_range = checked_range(obs_range, "SurrogateReward")
        super().__init__(_RewardNet(obs_dim, act_dim, hidden, members, obs_range, clip),
                         in_keys=[OBS, ACT], out_keys=[("surrogate", "loc"), ("surrogate", "log_std")])

    def predict(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-member ``(mean, log_std)`` ``[..., E]``."""
        return self.module(obs, action)
