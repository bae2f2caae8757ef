"""Motion models: the Gaussian distribution of the next position given a position and action.

The env samples its dynamics from a :class:`MotionModel`, so the same domain can run with the
agent's true motion (:class:`TerrainMotion`) or with a human's believed motion (any other
subclass), which is how the human-expected policy is trained in her believed world.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import torch
from torch import nn

from eps_torchrl.envs.layout import Layout


def decode_action(action: torch.Tensor, v_max: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Maps a squashed action in ``[-1, 1]^2`` to ``(speed in [0, v_max], heading in [-pi, pi])``."""
    speed = (action[..., 0].clamp(-1.0, 1.0) + 1.0) * (0.5 * v_max)
    heading = action[..., 1].clamp(-1.0, 1.0) * math.pi
    return speed, heading


def cell_index(pos: torch.Tensor, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Integer cell ``(x, y)`` under each position, clamped to the grid for table look-ups."""
    cell = pos.floor().long().clamp(0, size - 1)
    return cell[..., 0], cell[..., 1]


class MotionModel(nn.Module, ABC):
    """Gaussian motion ``s' ~ N(mean(s, a), diag(std(s, a)^2))`` before walls are applied."""

    def __init__(self, layout: Layout) -> None:
        super().__init__()
        self.layout = layout

    @abstractmethod
    def forward(self, pos: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns ``(mean, std)`` of the next position, each shaped like ``pos``."""

    def log_prob(self, pos: torch.Tensor, action: torch.Tensor, next_pos: torch.Tensor) -> torch.Tensor:
        """Gaussian log-density of ``next_pos`` (ignores walls, which clip the real motion)."""
        mean, std = self(pos, action)
        return torch.distributions.Normal(mean, std).log_prob(next_pos).sum(-1)


class TerrainMotion(MotionModel):
    """The agent's true motion: terrain under ``s`` scales the speed and sets the noise."""

    def __init__(self, layout: Layout) -> None:
        super().__init__(layout)
        speed, noise = layout.terrain_grids()
        self.register_buffer("speed_factor", speed)
        self.register_buffer("noise", noise)

    def forward(self, pos: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        cx, cy = cell_index(pos, self.layout.size)
        factor = self.speed_factor[cx, cy]
        speed, heading = decode_action(action, self.layout.v_max)
        step = (factor * speed).unsqueeze(-1) * torch.stack((heading.cos(), heading.sin()), -1)
        std = self.noise[cx, cy].unsqueeze(-1).expand_as(pos)
        return pos + step, std
