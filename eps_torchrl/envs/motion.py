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


def flat_cell_index(pos: torch.Tensor, size: int) -> torch.Tensor:
    """Index ``x * size + y`` of the cell under each position ``[..., 2]``, clamped like
    :func:`cell_index`, for :func:`take_cells`."""
    cell = pos.floor().long().clamp(0, size - 1)
    return cell[..., 0] * size + cell[..., 1]


def take_cells(table: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``table.reshape(-1)[index]`` for an index of any shape, as one ``index_select``.

    Same values as ``table[cx, cy]``; about a third of the cost of two-tensor advanced
    indexing at batch 4096 on a CPU, and the env's inner loop makes several look-ups a step.
    """
    return table.reshape(-1).index_select(0, index.reshape(-1)).reshape(index.shape)


def cell_lookup(table: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
    """``table[x, y]`` (``[size, size]``) of the cell under each position ``[..., 2]``."""
    return take_cells(table, flat_cell_index(pos, table.shape[0]))


def blocked_probability(mean: torch.Tensor, std: torch.Tensor, walls: torch.Tensor) -> torch.Tensor:
    """Mass of the proposal ``N(mean, diag(std^2))`` ``[..., 2]`` on wall cells or off the grid.

    ``walls`` ``[size, size]`` (indexed ``[x, y]``) marks the cells a move may not end in; the
    world then leaves the agent where it was. Cells are unit squares, so the mass of each is a
    product of two normal CDF differences (exact, no sampling).
    """
    size = walls.shape[0]
    edges = torch.arange(size + 1, dtype=mean.dtype, device=mean.device)
    cdf = torch.special.ndtr((edges - mean.unsqueeze(-1)) / std.unsqueeze(-1))  # [..., 2, S+1]
    cell = cdf.diff(dim=-1)  # [..., 2, S]
    mass = cell[..., 0, :, None] * cell[..., 1, None, :]  # [..., S, S]
    on_grid = mass.sum((-1, -2))
    in_wall = (mass * walls.to(mass.dtype)).sum((-1, -2))
    return (1.0 - on_grid + in_wall).clamp(1e-12, 1.0)


def censored_log_prob(mean: torch.Tensor, std: torch.Tensor, pos: torch.Tensor,
                      next_pos: torch.Tensor, walls: torch.Tensor) -> torch.Tensor:
    """Log-likelihood of ``next_pos`` under a Gaussian proposal that walls censor.

    A move into a wall leaves the agent exactly where it was: that outcome is an atom of
    probability :func:`blocked_probability`, not a density. Evaluating the Gaussian density at
    such a stuck position instead rewards a collapsed spread without bound (a learned model fits
    ``log_std -> min`` there) and leaves ``KL(T_A || T_H)`` undefined. Moves that happened keep
    the Gaussian density. Both parts are taken w.r.t. the same measure (area + the stay atom),
    so differences of such log-likelihoods are well defined.
    """
    stuck = (next_pos == pos).all(-1)
    density = torch.distributions.Normal(mean, std).log_prob(next_pos).sum(-1)
    return torch.where(stuck, blocked_probability(mean, std, walls).log(), density)


class MotionModel(nn.Module, ABC):
    """Gaussian motion ``s' ~ N(mean(s, a), diag(std(s, a)^2))`` before walls are applied.

    ``forward`` gives the Gaussian proposal; ``log_prob`` scores outcomes with the walls, which
    a human's belief knows as well as the world does (she is wrong about noise, not the map).
    """

    def __init__(self, layout: Layout) -> None:
        super().__init__()
        self.layout = layout
        self.register_buffer("walls", layout.wall_mask(), persistent=False)

    @abstractmethod
    def forward(self, pos: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns ``(mean, std)`` of the next position, each shaped like ``pos``."""

    def log_prob(self, pos: torch.Tensor, action: torch.Tensor, next_pos: torch.Tensor) -> torch.Tensor:
        """Log-likelihood of ``next_pos`` as the world makes it: the Gaussian density for a move,
        the walls' stay atom for ``next_pos == pos`` (:func:`censored_log_prob`)."""
        mean, std = self(pos, action)
        return censored_log_prob(mean, std, pos, next_pos, self.walls)


class TerrainMotion(MotionModel):
    """The agent's true motion: terrain under ``s`` scales the speed and sets the noise."""

    def __init__(self, layout: Layout) -> None:
        super().__init__(layout)
        speed, noise = layout.terrain_grids()
        self.register_buffer("speed_factor", speed)
        self.register_buffer("noise", noise)

    def forward(self, pos: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        cell = flat_cell_index(pos, self.layout.size)
        speed, heading = decode_action(action, self.layout.v_max)
        step = (take_cells(self.speed_factor, cell) * speed).unsqueeze(-1) * torch.stack(
            (heading.cos(), heading.sin()), -1)
        std = take_cells(self.noise, cell).unsqueeze(-1).expand_as(pos)
        return pos + step, std
