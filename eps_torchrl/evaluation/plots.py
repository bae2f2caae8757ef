"""Matplotlib drawings of a navigation domain with trajectories on top (appendix Figure 1 style)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on servers or CI
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from eps_torchrl.envs.layout import GOAL, PIT, WALL, Layout  # noqa: E402

TERRAIN_COLOURS = {"ice": "#9fd3f0", "sand": "#f2dc8d"}
KIND_COLOURS = {WALL: "#4a4a4a", PIT: "#8b5a2b", GOAL: "#3cb043"}


def terrain_colours(layout: Layout) -> dict[str, str]:
    """A colour per terrain name of the layout: ice blue, sand yellow, the floor white, and any
    other terrain (a user's own) its own pastel, so no patch is drawn as plain floor."""
    colours = {layout.floor.name: "white", **TERRAIN_COLOURS}
    palette = plt.get_cmap("Set2").colors
    others = [t.name for t in layout.terrain if t.name not in colours]
    for i, name in enumerate(dict.fromkeys(others)):
        colours[name] = matplotlib.colors.to_hex(palette[i % len(palette)])
    return colours


def draw_domain(layout: Layout, ax: Axes) -> Axes:
    """Draws walls (dark grey), pit (brown), goal (green), ice (blue), sand (yellow) and any other
    terrain in a colour of its own (:func:`terrain_colours`)."""
    cells = layout.cell_grid()
    names = layout.terrain_name_grid()
    palette = terrain_colours(layout)
    sand_factor = {t.name: t.speed_factor for t in layout.terrain}
    for x in range(layout.size):
        for y in range(layout.size):
            kind = int(cells[x, y])
            colour = KIND_COLOURS.get(kind)
            if colour is None:
                colour = palette[names[x][y]]
                if names[x][y] == "sand" and sand_factor.get("sand", 0.0) >= 0.5:
                    colour = "#d9b54a"  # navigable sand is drawn darker, as in the appendix
            ax.add_patch(Rectangle((x, y), 1, 1, facecolor=colour, edgecolor="#d0d0d0", lw=0.5))
    sx, sy = layout.start_position()
    ax.plot(sx, sy, marker="o", color="black", ms=6, zorder=5)
    ax.set_xlim(0, layout.size)
    ax.set_ylim(0, layout.size)
    ax.set_aspect("equal")
    ax.set_xticks(range(layout.size + 1))
    ax.set_yticks(range(layout.size + 1))
    ax.tick_params(labelsize=7)
    return ax


def draw_paths(
    ax: Axes, paths: Sequence[torch.Tensor], colour: str = "tab:red", alpha: float = 0.6,
    label: str | None = None,
) -> Axes:
    """Overlays trajectories (each ``[T, 2]`` positions) on an axis."""
    for i, path in enumerate(paths):
        xy = torch.as_tensor(path).detach().cpu()
        ax.plot(xy[:, 0], xy[:, 1], color=colour, alpha=alpha, lw=1.5,
                label=label if i == 0 else None, zorder=4)
    return ax


def save_paths_figure(
    layout: Layout, paths: Sequence[torch.Tensor], path: str | Path, title: str | None = None,
    colour: str = "tab:red",
) -> Path:
    """Writes a PNG of the domain with ``paths`` drawn over it."""
    fig, ax = plt.subplots(figsize=(4, 4), dpi=120)
    draw_domain(layout, ax)
    draw_paths(ax, paths, colour=colour)
    ax.set_title(title or layout.name)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
