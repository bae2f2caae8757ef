"""Matplotlib drawings: a navigation domain with trajectories on top (appendix Figure 1 style), her
belief, a query pair, and a run's learning curves."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on servers or CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from eps_torchrl.envs.layout import GOAL, PIT, WALL, Layout  # noqa: E402
from eps_torchrl.envs.motion import MotionModel, TerrainMotion  # noqa: E402
from eps_torchrl.utils.atomic import atomic_write  # noqa: E402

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


def save_figure(fig: matplotlib.figure.Figure, path: str | Path) -> Path:
    """Writes ``fig`` as a PNG atomically (a kill mid-write leaves the previous picture) and closes it."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    return atomic_write(path, lambda f: f.write(buffer.getvalue()))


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


def paths_figure(layout: Layout, paths: Sequence[torch.Tensor], title: str | None = None,
                 colour: str = "tab:red") -> matplotlib.figure.Figure:
    """The domain with ``paths`` drawn over it, as a figure (the caller closes it)."""
    fig, ax = plt.subplots(figsize=(4, 4), dpi=120)
    draw_domain(layout, ax)
    draw_paths(ax, paths, colour=colour)
    ax.set_title(title or layout.name)
    fig.tight_layout()
    return fig


def save_paths_figure(
    layout: Layout, paths: Sequence[torch.Tensor], path: str | Path, title: str | None = None,
    colour: str = "tab:red",
) -> Path:
    """Writes a PNG of the domain with ``paths`` drawn over it."""
    return save_figure(paths_figure(layout, paths, title, colour), path)


# The learning curves' panels: (learning_curve.json key, axis label); a run draws those it has.
CURVES = (("return_mean", "return"), ("success_rate", "success rate"),
          ("explicability", "explicability (her S_H)"),
          ("preference_accuracy", "held-out preference accuracy"), ("lam", "lambda"))


def save_learning_curves(history: Sequence[dict], path: str | Path, title: str | None = None) -> Path | None:
    """Writes one panel per measure a learning curve holds, against env frames; None if it is empty."""
    def drawn(key: str) -> bool:  # a measure the curve holds; lambda only where it moved (a schedule)
        values = {row[key] for row in history if row.get(key) is not None}
        return len(values) > 1 if key == "lam" else bool(values)

    shown = [(key, label) for key, label in CURVES if drawn(key)]
    if not shown:  # an empty curve holds no measure
        return None
    fig, axes = plt.subplots(1, len(shown), figsize=(3.2 * len(shown), 2.8), dpi=100, squeeze=False)
    for ax, (key, label) in zip(axes[0], shown, strict=True):
        points = [(row["frames"], row[key]) for row in history if row.get(key) is not None]
        ax.plot(*zip(*points, strict=True), marker="o", ms=3)
        ax.set_xlabel("env frames", fontsize=8)
        ax.set_title(label, fontsize=9)
        ax.tick_params(labelsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def pair_picture(layout: Layout, first: torch.Tensor, second: torch.Tensor, pixels: int = 160) -> np.ndarray:
    """A small RGB picture ``[pixels, pixels, 3]`` of a query pair over the domain: the first
    segment's path in blue, the second's in orange, each from an open circle to a dot."""
    fig = plt.figure(figsize=(pixels / 80, pixels / 80), dpi=80)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    draw_domain(layout, ax)
    for points, colour in ((first, "tab:blue"), (second, "tab:orange")):
        xy = torch.as_tensor(points).detach().cpu()
        ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=2, zorder=4)
        ax.plot(xy[0, 0], xy[0, 1], "o", mfc="none", mec=colour, ms=5, zorder=5)
        ax.plot(xy[-1, 0], xy[-1, 1], "o", color=colour, ms=4, zorder=5)
    ax.set_axis_off()
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return image


def motion_grids(motion: MotionModel, layout: Layout, per_cell: int = 8) -> tuple[torch.Tensor, torch.Tensor]:
    """A motion model's spread (std of a step) and speed factor on a fine grid ``[n, n]`` over the layout."""
    n = layout.size * per_cell
    centres = (torch.arange(n, dtype=torch.float32) + 0.5) / per_cell
    pos = torch.stack(torch.meshgrid(centres, centres, indexing="ij"), -1).reshape(-1, 2)
    full_speed = torch.tensor([1.0, 0.0]).expand_as(pos)  # top speed, heading east
    with torch.no_grad():
        mean, std = motion(pos, full_speed)
    speed = (mean - pos).norm(dim=-1) / layout.v_max
    return std[:, 0].reshape(n, n), speed.reshape(n, n)


def save_domain_overview(layouts: Sequence[Layout], beliefs: Sequence[MotionModel], path: str | Path) -> Path:
    """One row per domain: the real world, then the step spread and the speed she believes.

    The spread is the std of one step's Gaussian; the speed is hers over the true one on a log
    scale, so white is "she is right", red "she thinks it faster" and blue "slower".
    """
    rows = len(layouts)
    fig, axes = plt.subplots(rows, 3, figsize=(10.5, 3.4 * rows), dpi=100, squeeze=False)
    for row, (layout, belief) in enumerate(zip(layouts, beliefs, strict=True)):
        true_spread, true_speed = motion_grids(TerrainMotion(layout), layout)
        her_spread, her_speed = motion_grids(belief, layout)
        draw_domain(layout, axes[row, 0]).set_title(f"{layout.name}: the real world", fontsize=10)
        per_cell = her_spread.shape[0] // layout.size
        cells = torch.as_tensor(layout.cell_grid())
        free = ((cells != WALL) & (cells != PIT)).repeat_interleave(per_cell, 0).repeat_interleave(per_cell, 1)
        spreads = sorted({round(v, 3) for v in true_spread[free].tolist()})
        for ax, grid, title, norm, cmap in (
            (axes[row, 1], her_spread, f"step spread she believes (true: {', '.join(map(str, spreads))})",
             matplotlib.colors.Normalize(0.0, 0.65), "magma_r"),
            (axes[row, 2], her_speed / true_speed.clamp_min(1e-6), "her speed / the true speed",
             matplotlib.colors.LogNorm(0.1, 10.0), "coolwarm")):
            shown = torch.where(free, grid, torch.tensor(float("nan")))
            image = ax.imshow(shown.T, origin="lower", extent=(0, layout.size, 0, layout.size),
                              norm=norm, cmap=cmap)
            fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04)
            for x in range(layout.size):
                for y in range(layout.size):
                    if int(cells[x, y]) in (PIT, GOAL):
                        ax.add_patch(Rectangle((x, y), 1, 1, facecolor=KIND_COLOURS[int(cells[x, y])],
                                               edgecolor="none"))
            ax.set_title(title, fontsize=9)
            ax.set_xlim(0, layout.size)
            ax.set_ylim(0, layout.size)
            ax.set_aspect("equal")
    fig.tight_layout()
    return save_figure(fig, path)
