"""The navigation world: one batched step of the domain's dynamics and rewards, in plain torch.

Shared by the batched TorchRL env and the per-step gymnasium env, so both run exactly the
same dynamics. Knows nothing of TorchRL, humans or learners.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from eps_torchrl.envs.layout import FLOOR, GOAL, PIT, WALL, Layout
from eps_torchrl.envs.motion import MotionModel, TerrainMotion, cell_lookup, take_cells


@dataclass
class Transition:
    """The outcome of one step for a batch of agents."""

    next_pos: torch.Tensor  # [..., 2]
    reward: torch.Tensor  # [...]
    at_goal: torch.Tensor  # [...] bool
    in_pit: torch.Tensor  # [...] bool


class NavigationWorld(nn.Module):
    """Layout + motion model: samples ``s'``, applies walls, pays progress, goal and pit rewards.

    Args:
        layout: the domain.
        motion: the motion model that moves the agent; the layout's true terrain motion by
            default. Pass a human's belief to simulate the world she imagines.
    """

    def __init__(self, layout: Layout, motion: MotionModel | None = None) -> None:
        super().__init__()
        self.layout = layout
        self.motion = motion if motion is not None else TerrainMotion(layout)
        self.register_buffer("cells", layout.cell_grid())
        border = torch.cat([self.cells[0], self.cells[-1], self.cells[:, 0], self.cells[:, -1]])
        if (border != WALL).any():  # cell_kind relies on it: off-grid positions clamp onto the border
            raise ValueError(f"layout {layout.name!r} has a goal or pit on its border; allowed: walls all "
                             "around (cells 1..size-2 hold the floor, goal and pit)")
        goal = layout.goal
        centre = [(goal.x0 + goal.x1 + 1) / 2.0, (goal.y0 + goal.y1 + 1) / 2.0]
        self.register_buffer("goal_centre", torch.tensor(centre, dtype=torch.float32))
        self.register_buffer("start", torch.tensor(layout.start_position(), dtype=torch.float32))
        floor = (self.cells == FLOOR).nonzero().to(torch.float32)  # [n_free, 2] cell corners
        self.register_buffer("floor_cells", floor)
        # Columns-first copy: gathering whole columns costs a tenth of gathering [n, 2] rows.
        self.register_buffer("floor_cells_by_column", floor.T.contiguous(), persistent=False)
        # The reward a step ending in each cell kind adds (goal or pit), looked up by kind.
        bonus = torch.zeros(max(FLOOR, WALL, PIT, GOAL) + 1)
        bonus[GOAL], bonus[PIT] = layout.goal_reward, layout.pit_reward
        self.register_buffer("kind_bonus", bonus, persistent=False)

    def cell_kind(self, pos: torch.Tensor) -> torch.Tensor:
        """FLOOR/WALL/PIT/GOAL under each position; anything off the grid counts as wall.

        Off-grid positions clamp onto the border cells, which every layout makes walls (the
        layout refuses a goal or pit there), so no separate off-grid test is needed.
        """
        return cell_lookup(self.cells, pos)

    def goal_distance(self, pos: torch.Tensor) -> torch.Tensor:
        """Euclidean distance from each position to the goal region's centre.

        The centre (not the nearest point of the region) makes the progress reward point
        into the goal cell: next to the pit in D1 the nearest point is the goal's corner,
        whose straight line cuts through the pit.
        """
        return (pos - self.goal_centre).norm(dim=-1)

    def reset_positions(
        self, n: int, generator: torch.Generator | None = None, exploring_starts: float = 0.0
    ) -> torch.Tensor:
        """``n`` start positions: the start cell's centre plus uniform jitter of ``start_noise``.

        With ``exploring_starts = p``, each episode instead starts with probability ``p``
        anywhere on the free floor (Sutton & Barto's exploring starts): a training aid for
        domains whose goal a random walk from the start almost never reaches. Evaluation
        always uses the layout's start.
        """
        device = self.start.device
        jitter = torch.rand((n, 2), generator=generator, device=device)
        pos = self.start + (2.0 * jitter - 1.0) * self.layout.start_noise
        # Draw the alternatives even when p == 0 so the generator's stream does not depend on p.
        pick = torch.randint(len(self.floor_cells), (n,), generator=generator, device=device)
        inside = 0.05 + 0.9 * torch.rand((n, 2), generator=generator, device=device)
        # contiguous: a strided position would change how later norms round
        anywhere = self.floor_cells_by_column.index_select(1, pick).T.contiguous() + inside
        explore = torch.rand((n, 1), generator=generator, device=device) < exploring_starts
        return torch.where(explore, anywhere, pos)

    def step(
        self, pos: torch.Tensor, action: torch.Tensor, generator: torch.Generator | None = None
    ) -> Transition:
        """One step: Gaussian move, walls hold the agent in place, rewards on the realised move."""
        mean, std = self.motion(pos, action)
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        proposal = mean + std * noise
        blocked = self.cell_kind(proposal) == WALL
        next_pos = torch.where(blocked.unsqueeze(-1), pos, proposal)
        kind = self.cell_kind(next_pos)
        at_goal, in_pit = kind == GOAL, kind == PIT
        lay = self.layout
        reward = lay.progress_scale * (self.goal_distance(pos) - self.goal_distance(next_pos))
        reward = reward + lay.living_reward
        reward = reward + take_cells(self.kind_bonus, kind)
        return Transition(next_pos=next_pos, reward=reward, at_goal=at_goal, in_pit=in_pit)
