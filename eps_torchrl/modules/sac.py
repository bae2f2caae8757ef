"""SAC actor and critic builders from TorchRL parts: TanhNormal actor and twin Q critic for
continuous actions; a categorical actor and a per-action Q critic for discrete ones."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, OneHotCategorical, ProbabilisticActor, TanhNormal, ValueOperator

from eps_torchrl.modules.ranges import checked_range

OBS_KEY = "observation"


class ScaledInputMLP(nn.Module):
    """An MLP whose first input (the observation) is mapped affinely to about ``[-1, 1]``.

    Raw positions lie in ``[0, size]``; centring them keeps the ReLU nets well conditioned.
    Further inputs (the action) are concatenated unchanged.
    """

    def __init__(self, in_features: int, out_features: int, hidden: Sequence[int],
                 obs_low: float, obs_high: float, device: torch.device | str) -> None:
        super().__init__()
        self.register_buffer("centre", torch.tensor((obs_high + obs_low) / 2.0, device=device))
        self.register_buffer("half_range", torch.tensor((obs_high - obs_low) / 2.0, device=device))
        self.mlp = MLP(in_features=in_features, out_features=out_features, num_cells=list(hidden),
                       activation_class=nn.ReLU, device=device)

    def forward(self, obs: torch.Tensor, *rest: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat(((obs - self.centre) / self.half_range, *rest), -1))


def _mlp(in_features: int, out_features: int, hidden: Sequence[int],
         obs_range: tuple[float, float], device: torch.device | str) -> ScaledInputMLP:
    return ScaledInputMLP(in_features, out_features, hidden, *obs_range, device=device)


def make_sac_actor(
    obs_dim: int,
    action_spec: TensorSpec,
    hidden: Sequence[int] = (256, 256),
    obs_key: str = OBS_KEY,
    obs_range: tuple[float, float] | None = None,
    device: torch.device | str = "cpu",
) -> ProbabilisticActor:
    """A TanhNormal policy ``a ~ tanh(N(mu(s), sigma(s)))`` scaled to the action spec's box.

    Args:
        obs_dim: size of the observation vector.
        action_spec: a bounded spec; its low/high bound the squashed action.
        hidden: hidden layer widths (ReLU), 2x256 as in the SAC code the paper built on.
        obs_key: the observation key the policy reads.
        obs_range: ``(low, high)`` of the observation, mapped to ``[-1, 1]`` at the input;
            required (e.g. :func:`~eps_torchrl.modules.observation_range` of the env).
        device: where the parameters live.
    """
    action_dim = action_spec.shape[-1]
    obs_range = checked_range(obs_range, "make_sac_actor")
    net = nn.Sequential(
        _mlp(obs_dim, 2 * action_dim, hidden, obs_range, device),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4),
    )
    module = TensorDictModule(net, in_keys=[obs_key], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=False,
        default_interaction_type="random",
    )


def make_sac_qvalue(
    obs_dim: int,
    action_dim: int,
    hidden: Sequence[int] = (256, 256),
    obs_key: str = OBS_KEY,
    obs_range: tuple[float, float] | None = None,
    device: torch.device | str = "cpu",
) -> ValueOperator:
    """A Q critic ``Q(s, a)`` on the concatenated observation and action; SACLoss twins it.
    ``obs_range`` is required, as for :func:`make_sac_actor`."""
    obs_range = checked_range(obs_range, "make_sac_qvalue")
    return ValueOperator(_mlp(obs_dim + action_dim, 1, hidden, obs_range, device), in_keys=[obs_key, "action"],
                         out_keys=["state_action_value"])


def make_discrete_sac_actor(
    obs_dim: int,
    action_spec: TensorSpec,
    hidden: Sequence[int] = (256, 256),
    obs_key: str = OBS_KEY,
    obs_range: tuple[float, float] = (-1.0, 1.0),
    device: torch.device | str = "cpu",
) -> ProbabilisticActor:
    """A categorical policy over a one-hot action spec (its mode is the most likely action)."""
    n = action_spec.shape[-1]
    module = TensorDictModule(_mlp(obs_dim, n, hidden, obs_range, device), in_keys=[obs_key],
                              out_keys=["logits"])
    return ProbabilisticActor(module, in_keys=["logits"], spec=action_spec,
                              distribution_class=OneHotCategorical, return_log_prob=False,
                              default_interaction_type="random")


def make_discrete_sac_qvalue(
    n_actions: int,
    obs_dim: int,
    hidden: Sequence[int] = (256, 256),
    obs_key: str = OBS_KEY,
    obs_range: tuple[float, float] = (-1.0, 1.0),
    device: torch.device | str = "cpu",
) -> TensorDictModule:
    """``Q(s, .)`` for every discrete action at once (``action_value`` ``[..., n]``)."""
    return TensorDictModule(_mlp(obs_dim, n_actions, hidden, obs_range, device), in_keys=[obs_key],
                            out_keys=["action_value"])
