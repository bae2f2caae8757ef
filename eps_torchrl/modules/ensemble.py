"""MLP ensembles with a stacked member dimension: one batched matmul per layer for all members.

Hand-written because TorchRL's MLP has no member dimension, and the library route
(``TensorDict.from_modules`` + ``torch.vmap``) adds functional-call dispatch on every
forward, which is the overhead that dominates small nets on a CPU.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn


class StackedLinear(nn.Module):
    """``E`` independent linear layers: ``x [E, ..., in] -> [E, ..., out]``."""

    def __init__(self, members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)  # nn.Linear's default init, per member
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(members, 1, out_features).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        flat = x.reshape(shape[0], -1, shape[-1])
        out = torch.baddbmm(self.bias, flat, self.weight)
        return out.reshape(*shape[:-1], out.shape[-1])


class EnsembleMLP(nn.Module):
    """``members`` ReLU MLPs evaluated together; input ``[..., in]`` -> output ``[..., E, out]``.

    The member dimension sits just before the features, so a TensorDict's batch dimensions
    stay in front.

    The observation part of the input is centred to about ``[-1, 1]`` (``obs_range``).
    Under CPU bfloat16 autocast the hidden layers run in bf16 and the output layer in fp32, so
    the outputs (a Gaussian's mean and log-std) keep fp32's resolution.
    """

    def __init__(self, in_features: int, out_features: int, hidden: Sequence[int] = (256, 256),
                 members: int = 1, obs_dim: int = 0,
                 obs_range: tuple[float, float] = (-1.0, 1.0)) -> None:
        super().__init__()
        if members < 1:
            raise ValueError(f"members={members} must be >= 1")
        self.members = members
        sizes = [in_features, *hidden, out_features]
        self.layers = nn.ModuleList(
            StackedLinear(members, a, b) for a, b in zip(sizes, sizes[1:], strict=False))
        lo, hi = obs_range
        scale = torch.ones(in_features)
        shift = torch.zeros(in_features)
        scale[:obs_dim] = (hi - lo) / 2.0
        shift[:obs_dim] = (hi + lo) / 2.0
        self.register_buffer("in_shift", shift)
        self.register_buffer("in_scale", scale)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        x = (torch.cat(inputs, -1) - self.in_shift) / self.in_scale
        x = x.unsqueeze(0).expand(self.members, *x.shape)
        for layer in self.layers[:-1]:
            x = torch.relu(layer(x))
        if torch.is_autocast_enabled(x.device.type):
            with torch.autocast(x.device.type, enabled=False):
                return self.layers[-1](x.float()).movedim(0, -2)
        return self.layers[-1](x).movedim(0, -2)
