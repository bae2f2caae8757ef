"""Finding domain layouts by name and building envs from them."""

from __future__ import annotations

from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import torch

from eps_torchrl.envs.layout import Layout, LayoutError
from eps_torchrl.envs.motion import MotionModel
from eps_torchrl.envs.navigation import NavigationEnv
from eps_torchrl.envs.world import NavigationWorld


def domain_dir() -> Path:
    """The folder of shipped layouts (``configs/domain`` in the repo)."""
    return Path(str(resources.files("eps_torchrl.configs") / "domain"))


NON_LAYOUTS = ("highway",)  # shipped domains that are not navigation layouts (the driving domain)


def available_domains() -> list[str]:
    """Names of the shipped navigation layouts, e.g. ``['d1', 'd2', 'd3', 'd4']``."""
    return sorted(p.stem for p in domain_dir().glob("*.yaml") if p.stem not in NON_LAYOUTS)


def load_layout(domain: str | Path | Mapping[str, Any] | Layout) -> Layout:
    """A layout from a shipped name (``"d1"``), a yaml path, a mapping, or a Layout."""
    if isinstance(domain, Layout):
        return domain
    if isinstance(domain, Mapping):
        return Layout.from_dict(domain)
    text = str(domain)
    if text.endswith((".yaml", ".yml")) or Path(text).is_file():
        return Layout.from_yaml(text)
    path = domain_dir() / f"{text.lower()}.yaml"
    if text.lower() in NON_LAYOUTS:
        raise LayoutError(f"{text!r} is the driving domain, not a navigation layout; allowed: "
                          f"{available_domains()} (drive with eps_torchrl.envs.highway.make_highway)")
    if not path.is_file():
        raise LayoutError(
            f"unknown domain {text!r}; allowed: {available_domains()} or a path to a layout yaml"
        )
    return Layout.from_yaml(path)


def make_navigation(
    domain: str | Path | Mapping[str, Any] | Layout = "d1",
    batch_size: int = 1,
    seed: int = 0,
    device: torch.device | str = "cpu",
    motion: MotionModel | None = None,
    exploring_starts: float = 0.0,
) -> NavigationEnv:
    """Builds the batched navigation env of a domain.

    Args:
        domain: shipped name (``"d1"`` .. ``"d4"``), layout yaml path, mapping or Layout.
        batch_size: number of independent envs stepped together.
        seed: seed of the env's generator.
        device: torch device of all tensors.
        motion: the motion model; the layout's true terrain motion when ``None``. Pass a
            human's belief to build the world she imagines.
        exploring_starts: probability that a training episode starts anywhere on the free
            floor rather than at the start cell; 0 (the default) for evaluation.

    Returns:
        A :class:`NavigationEnv` with batch size ``[batch_size]``.
    """
    layout = load_layout(domain)
    return NavigationEnv(NavigationWorld(layout, motion), batch_size=batch_size, seed=seed,
                         device=device, exploring_starts=exploring_starts)
