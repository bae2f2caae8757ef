"""Navigation layouts as data: walls, start, goal, pit and terrain regions of a square grid.

A layout is read from a plain mapping (a ``configs/domain/*.yaml`` file or a hydra node) and
checked completely before any env is built, so a bad layout fails with one line that names
the bad value and what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import yaml

# Cell kinds of the grid returned by :meth:`Layout.cell_grid`.
FLOOR, WALL, PIT, GOAL = 0, 1, 2, 3

_LAYOUT_KEYS = {
    "name", "size", "start", "goal", "pit", "walls", "floor", "terrain", "v_max",
    "start_noise", "horizon", "progress_scale", "living_reward", "goal_reward", "pit_reward",
}
_REGION_KEYS = {"x", "y"}
_TERRAIN_KEYS = {"name", "x", "y", "speed_factor", "noise"}


class LayoutError(ValueError):
    """A layout value is out of range or inconsistent; the message names it."""


@dataclass(frozen=True)
class Region:
    """An axis-aligned block of cells, ``x0..x1`` by ``y0..y1`` inclusive (cell units)."""

    x0: int
    x1: int
    y0: int
    y1: int

    def cells(self) -> list[tuple[int, int]]:
        return [(x, y) for x in range(self.x0, self.x1 + 1) for y in range(self.y0, self.y1 + 1)]

    def contains(self, x: int, y: int) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1


@dataclass(frozen=True)
class Terrain:
    """A terrain patch: the agent's speed is scaled by ``speed_factor`` and its noise is ``noise``."""

    name: str
    region: Region | None
    speed_factor: float
    noise: float


@dataclass(frozen=True)
class Layout:
    """A navigation domain: grid geometry, terrain, rewards and horizon.

    Cell ``(i, j)`` spans ``[i, i+1] x [j, j+1]`` with row 0 at the bottom; the border cells are
    always walls. Later terrain regions override earlier ones.
    """

    name: str
    size: int
    start: tuple[int, int]
    goal: Region
    pit: Region | None
    walls: tuple[Region, ...]
    floor: Terrain
    terrain: tuple[Terrain, ...]
    v_max: float = 0.5
    start_noise: float = 0.1
    horizon: int = 50
    progress_scale: float = 10.0
    living_reward: float = -1.0
    goal_reward: float = 100.0
    pit_reward: float = -100.0

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Layout:
        """Builds and validates a layout from a mapping (yaml or hydra node)."""
        data = dict(data)
        name = str(data.get("name", "<unnamed>"))
        unknown = sorted(set(data) - _LAYOUT_KEYS)
        if unknown:
            raise LayoutError(
                f"layout {name!r}: unknown key(s) {unknown}; allowed: {sorted(_LAYOUT_KEYS)}"
            )
        for key in ("size", "start", "goal"):
            if key not in data:
                raise LayoutError(f"layout {name!r}: missing required key {key!r}")
        size = _int(name, "size", data["size"])
        if size < 3:
            raise LayoutError(f"layout {name!r}: size={size} must be >= 3 (border walls + floor)")
        start = data["start"]
        if not (isinstance(start, (list, tuple)) and len(start) == 2):
            raise LayoutError(f"layout {name!r}: start={start!r} must be a cell [x, y]")
        start = (_int(name, "start.x", start[0]), _int(name, "start.y", start[1]))
        goal = _region(name, "goal", data["goal"], size)
        pit = _region(name, "pit", data["pit"], size) if data.get("pit") is not None else None
        walls = tuple(
            _region(name, f"walls[{i}]", w, size) for i, w in enumerate(data.get("walls") or [])
        )
        floor = _terrain(name, "floor", {"name": "floor", **dict(data.get("floor") or {})}, size,
                         needs_region=False)
        terrain = tuple(
            _terrain(name, f"terrain[{i}]", t, size, needs_region=True)
            for i, t in enumerate(data.get("terrain") or [])
        )
        scalars = {}
        for key, kind, positive in (
            ("v_max", float, True), ("start_noise", float, False), ("horizon", int, True),
            ("progress_scale", float, False), ("living_reward", float, None),
            ("goal_reward", float, None), ("pit_reward", float, None),
        ):
            if key in data:
                value = _int(name, key, data[key]) if kind is int else _float(name, key, data[key])
                if positive is True and value <= 0:
                    raise LayoutError(f"layout {name!r}: {key}={value} must be > 0")
                if positive is False and value < 0:
                    raise LayoutError(f"layout {name!r}: {key}={value} must be >= 0")
                scalars[key] = value
        if scalars.get("start_noise", 0.0) >= 0.5:
            raise LayoutError(
                f"layout {name!r}: start_noise={scalars['start_noise']} must be < 0.5 "
                "(the start must stay inside its cell)"
            )
        layout = cls(name=name, size=size, start=start, goal=goal, pit=pit, walls=walls,
                     floor=floor, terrain=terrain, **scalars)
        layout._check_geometry()
        return layout

    @classmethod
    def from_yaml(cls, path: str | Path) -> Layout:
        """Reads a layout file; the error names the file if it is missing or not yaml."""
        path = Path(path)
        if not path.is_file():
            raise LayoutError(f"layout file {str(path)!r} does not exist")
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as err:
            raise LayoutError(f"layout file {str(path)!r} is not valid yaml: {err}") from err
        if not isinstance(data, Mapping):
            raise LayoutError(f"layout file {str(path)!r} must hold a mapping, got {type(data)}")
        return cls.from_dict(data)

    def _check_geometry(self) -> None:
        grid = self.cell_grid()
        sx, sy = self.start
        if not (0 <= sx < self.size and 0 <= sy < self.size):
            raise LayoutError(
                f"layout {self.name!r}: start={list(self.start)} is off the grid "
                f"(cells 1..{self.size - 2} are floor)"
            )
        kind = int(grid[sx, sy])
        if kind == WALL:
            raise LayoutError(
                f"layout {self.name!r}: start={list(self.start)} is in a wall; "
                f"allowed: a floor cell inside 1..{self.size - 2}"
            )
        if kind in (PIT, GOAL):
            what = "pit" if kind == PIT else "goal"
            raise LayoutError(f"layout {self.name!r}: start={list(self.start)} is in the {what}")
        if self.pit is not None:
            overlap = set(self.goal.cells()) & set(self.pit.cells())
            if overlap:
                raise LayoutError(
                    f"layout {self.name!r}: goal and pit overlap at cell(s) {sorted(overlap)}"
                )
        for what, region in (("goal", self.goal), ("pit", self.pit)):
            if region is None:
                continue
            blocked = [c for c in region.cells() if self._is_wall(*c)]
            if blocked:
                raise LayoutError(
                    f"layout {self.name!r}: {what} cell(s) {blocked} lie in a wall"
                )

    # ------------------------------------------------------------------ queries
    def _is_wall(self, x: int, y: int) -> bool:
        border = x in (0, self.size - 1) or y in (0, self.size - 1)
        return border or any(w.contains(x, y) for w in self.walls)

    def cell_grid(self, device: torch.device | str = "cpu") -> torch.Tensor:
        """Cell kinds ``[size, size]`` indexed ``[x, y]``: FLOOR, WALL, PIT or GOAL."""
        grid = torch.full((self.size, self.size), FLOOR, dtype=torch.long)
        for x in range(self.size):
            for y in range(self.size):
                if self._is_wall(x, y):
                    grid[x, y] = WALL
        if self.pit is not None:
            for x, y in self.pit.cells():
                grid[x, y] = PIT
        for x, y in self.goal.cells():
            grid[x, y] = GOAL
        return grid.to(device)

    def wall_mask(self, device: torch.device | str = "cpu") -> torch.Tensor:
        """``[size, size]`` bool, indexed ``[x, y]``: the cells a move may not end in."""
        return self.cell_grid(device) == WALL

    def terrain_grids(self, device: torch.device | str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
        """Per-cell speed factor and noise std ``[size, size]`` (floor where no region says)."""
        speed = torch.full((self.size, self.size), self.floor.speed_factor)
        noise = torch.full((self.size, self.size), self.floor.noise)
        for patch in self.terrain:
            for x, y in patch.region.cells():
                speed[x, y] = patch.speed_factor
                noise[x, y] = patch.noise
        return speed.to(device), noise.to(device)

    def terrain_name_grid(self) -> list[list[str]]:
        """Terrain name of each cell, indexed ``[x][y]`` (for drawing)."""
        names = [[self.floor.name] * self.size for _ in range(self.size)]
        for patch in self.terrain:
            for x, y in patch.region.cells():
                names[x][y] = patch.name
        return names

    def start_position(self) -> tuple[float, float]:
        """Centre of the start cell."""
        return (self.start[0] + 0.5, self.start[1] + 0.5)


def _int(name: str, key: str, value: Any) -> int:
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
            or int(value) != value):
        raise LayoutError(f"layout {name!r}: {key}={value!r} must be an integer")
    return int(value)


def _float(name: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise LayoutError(f"layout {name!r}: {key}={value!r} must be a finite number")
    return float(value)


def _region(name: str, key: str, value: Any, size: int) -> Region:
    if not isinstance(value, Mapping) or not _REGION_KEYS <= set(value):
        raise LayoutError(
            f"layout {name!r}: {key}={value!r} must be a region {{x: [x0, x1], y: [y0, y1]}}"
        )
    extra = sorted(set(value) - _REGION_KEYS - {"name", "speed_factor", "noise"})
    if extra:
        raise LayoutError(f"layout {name!r}: {key} has unknown key(s) {extra}; allowed: x, y")
    bounds = []
    for axis in ("x", "y"):
        rng = value[axis]
        if not (isinstance(rng, (list, tuple)) and len(rng) == 2):
            raise LayoutError(f"layout {name!r}: {key}.{axis}={rng!r} must be [lo, hi] cells")
        lo, hi = _int(name, f"{key}.{axis}", rng[0]), _int(name, f"{key}.{axis}", rng[1])
        if lo > hi:
            raise LayoutError(f"layout {name!r}: {key}.{axis}={[lo, hi]} has lo > hi")
        if lo < 0 or hi > size - 1:
            raise LayoutError(
                f"layout {name!r}: {key}.{axis}={[lo, hi]} is off the grid; allowed cells 0..{size - 1}"
            )
        bounds += [lo, hi]
    return Region(*bounds)


def _terrain(name: str, key: str, value: Any, size: int, needs_region: bool) -> Terrain:
    if not isinstance(value, Mapping):
        raise LayoutError(f"layout {name!r}: {key}={value!r} must be a mapping")
    allowed = _TERRAIN_KEYS if needs_region else {"name", "speed_factor", "noise"}
    extra = sorted(set(value) - allowed)
    if extra:
        raise LayoutError(f"layout {name!r}: {key} has unknown key(s) {extra}; allowed: {sorted(allowed)}")
    speed = _float(name, f"{key}.speed_factor", value.get("speed_factor", 1.0))
    noise = _float(name, f"{key}.noise", value.get("noise", 0.05))
    if speed <= 0:
        raise LayoutError(f"layout {name!r}: {key}.speed_factor={speed} must be > 0")
    if noise <= 0:
        raise LayoutError(f"layout {name!r}: {key}.noise={noise} must be > 0 (a Gaussian std)")
    region = _region(name, key, value, size) if needs_region else None
    return Terrain(name=str(value.get("name", key)), region=region, speed_factor=speed, noise=noise)
