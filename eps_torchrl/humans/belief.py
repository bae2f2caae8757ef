"""A human's believed motion of the agent: terrain she misjudges and fear near the pit.

Her belief ``T_H`` is a Gaussian motion model like the agent's true one, so the same env can
simulate the world she imagines, and ``log T_H`` and ``KL(T_A || T_H)`` stay closed-form.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch

from eps_torchrl.envs.layout import Layout
from eps_torchrl.envs.motion import MotionModel, cell_index, decode_action


def region_distance(pos: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Euclidean distance from each position to an axis-aligned box (0 inside)."""
    nearest = torch.maximum(torch.minimum(pos, hi), lo)
    return (pos - nearest).norm(dim=-1)


class BeliefMotion(MotionModel):
    """Her believed motion: per-terrain speed factor and noise, plus fear near the pit.

    ``sd_H(s) = noise_H(terrain(s)) + amplitude * exp(-d_pit(s) / length)``, and the mean
    moves with her believed speed factor of the terrain under ``s``.

    Args:
        layout: the domain.
        terrain: per terrain name, what she believes instead of the truth, e.g.
            ``{"ice": {"noise": 0.6}, "sand": {"speed_factor": 1.0}}``; terrains she is not
            wrong about are omitted (``"floor"`` names the plain floor).
        pit_fear_amplitude: extra spread she expects right at the pit's edge.
        pit_fear_length: how fast that extra spread decays with distance to the pit.
    """

    def __init__(
        self,
        layout: Layout,
        terrain: Mapping[str, Mapping[str, float]] | None = None,
        pit_fear_amplitude: float = 0.0,
        pit_fear_length: float = 1.0,
    ) -> None:
        super().__init__(layout)
        terrain = dict(terrain or {})
        known = {layout.floor.name, *(t.name for t in layout.terrain)}
        unknown = sorted(set(terrain) - known)
        if unknown:
            raise ValueError(
                f"belief terrain {unknown} not in layout {layout.name!r}; allowed: {sorted(known)}")
        if not (math.isfinite(pit_fear_amplitude) and pit_fear_amplitude >= 0):
            raise ValueError(f"pit_fear_amplitude={pit_fear_amplitude} must be a finite number >= 0")
        if not (math.isfinite(pit_fear_length) and pit_fear_length > 0):
            raise ValueError(f"pit_fear_length={pit_fear_length} must be a finite number > 0")
        speed, noise = layout.terrain_grids()
        names = layout.terrain_name_grid()
        for x in range(layout.size):
            for y in range(layout.size):
                belief = terrain.get(names[x][y], {})
                extra = sorted(set(belief) - {"speed_factor", "noise"})
                if extra:
                    raise ValueError(f"belief of {names[x][y]!r} has unknown key(s) {extra}; "
                                     "allowed: speed_factor, noise")
                for key, value in belief.items():
                    if isinstance(value, bool) or not isinstance(value, (int, float)):
                        raise ValueError(f"belief of {names[x][y]!r}: {key}={value!r} must be a number")
                speed[x, y] = float(belief.get("speed_factor", speed[x, y]))
                noise[x, y] = float(belief.get("noise", noise[x, y]))
        if not (torch.isfinite(speed).all() and torch.isfinite(noise).all()):
            raise ValueError("believed speed factors and noise must be finite numbers > 0")
        if (speed <= 0).any() or (noise <= 0).any():
            raise ValueError("believed speed factors and noise must be > 0")
        self.register_buffer("speed_factor", speed)
        self.register_buffer("noise", noise)
        self.pit_fear_amplitude = float(pit_fear_amplitude)
        self.pit_fear_length = float(pit_fear_length)
        pit = layout.pit
        lo = [pit.x0, pit.y0] if pit else [0.0, 0.0]
        hi = [pit.x1 + 1, pit.y1 + 1] if pit else [0.0, 0.0]
        self.register_buffer("pit_lo", torch.tensor(lo, dtype=torch.float32))
        self.register_buffer("pit_hi", torch.tensor(hi, dtype=torch.float32))
        self.has_pit = pit is not None

    def forward(self, pos: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        cx, cy = cell_index(pos, self.layout.size)
        speed, heading = decode_action(action, self.layout.v_max)
        step = (self.speed_factor[cx, cy] * speed).unsqueeze(-1) * torch.stack(
            (heading.cos(), heading.sin()), -1)
        std = self.noise[cx, cy]
        if self.has_pit and self.pit_fear_amplitude > 0:
            d_pit = region_distance(pos, self.pit_lo, self.pit_hi)
            std = std + self.pit_fear_amplitude * torch.exp(-d_pit / self.pit_fear_length)
        return pos + step, std.unsqueeze(-1).expand_as(pos)


def gaussian_kl(mean_p: torch.Tensor, std_p: torch.Tensor, mean_q: torch.Tensor,
                std_q: torch.Tensor) -> torch.Tensor:
    """``KL(N(mean_p, std_p^2) || N(mean_q, std_q^2))`` for diagonal Gaussians, summed over the last dim."""
    var_p, var_q = std_p.square(), std_q.square()
    kl = torch.log(std_q / std_p) + (var_p + (mean_p - mean_q).square()) / (2 * var_q) - 0.5
    return kl.sum(-1)
