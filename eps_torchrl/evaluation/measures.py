"""Measures of docs/method.md: explicability and win rate under the synthetic human, path distances."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from itertools import pairwise
from pathlib import Path

import torch
from tensordict import TensorDictBase

from eps_torchrl.envs.layout import Region
from eps_torchrl.evaluation.rollouts import MASK, episode_paths, load_trajectories, run_folder
from eps_torchrl.humans.synthetic import SyntheticHuman


@torch.no_grad()
def explicability(human: SyntheticHuman, episodes: TensorDictBase) -> dict[str, float]:
    """``S_H`` summed over each episode, and her mean per-step ``log T_H``.

    Not ``S_H`` per step: a longer, more expected path spreads the goal's reward over more
    steps, so that average can fall while everything she cares about rises.
    """
    mask = episodes[MASK].float()
    log_t = human.belief_log_prob(episodes)
    s_h = (human.step_scores(episodes) * mask).sum(1)
    return {
        "explicability": s_h.mean().item(),
        "explicability_std": s_h.std(unbiased=False).item() if s_h.numel() > 1 else 0.0,
        "belief_log_likelihood_per_step": ((log_t * mask).sum() / mask.sum()).item(),
    }


@torch.no_grad()
def win_rate(human: SyntheticHuman, episodes: TensorDictBase, reference: TensorDictBase) -> float:
    """``P_H[tau_method > tau_reference]`` over matched-length segments, averaged over episodes.

    Episode ``i`` of each set is cut to the shorter one's length (both from the start), so
    she compares clips of equal length, as in a query; ``P_H`` is her Bradley-Terry
    probability at her rationality ``beta`` (before mistakes, ties or skips).
    """
    n = min(episodes.shape[0], reference.shape[0])
    horizon = min(episodes.shape[1], reference.shape[1])
    a, b = episodes[:n, :horizon], reference[:n, :horizon]
    steps = torch.minimum(a[MASK].sum(1), b[MASK].sum(1))  # [n]
    keep = (torch.arange(horizon, device=steps.device).unsqueeze(0) < steps.unsqueeze(1)).float()  # [n, T]
    scores = [(human.step_scores(ep) * keep).sum(1) for ep in (a, b)]
    return torch.sigmoid(human.settings.beta * (scores[0] - scores[1])).mean().item()


def path_distance(paths: list[torch.Tensor], reference: list[torch.Tensor]) -> float:
    """Mean distance between two sets of paths: each point to the nearest point of the other
    set, averaged over points, both ways (a symmetric Chamfer distance, in cells)."""
    if not paths or not reference:
        raise ValueError("path_distance needs at least one path in each set")
    a, b = torch.cat(paths), torch.cat(reference)
    d = torch.cdist(a.double(), b.double())
    return 0.5 * (d.min(1).values.mean() + d.min(0).values.mean()).item()


def pit_clearance(paths: list[torch.Tensor], pit: Region) -> float:
    """Closest approach of each path to the pit's area (0 if it enters), averaged over paths,
    in cells: how far a method keeps from the pit (appendix D3: EPS keeps further than SAC)."""
    if not paths:
        raise ValueError("pit_clearance needs at least one path")
    device = paths[0].device
    lo = torch.tensor([pit.x0, pit.y0], dtype=torch.float64, device=device)
    hi = torch.tensor([pit.x1 + 1, pit.y1 + 1], dtype=torch.float64, device=device)  # cells are [x, x + 1)
    closest = [((lo - p.double()).clamp_min(0) + (p.double() - hi).clamp_min(0)).norm(dim=-1).min()
               for p in paths]
    return torch.stack(closest).mean().item()


def comparisons(human: SyntheticHuman, episodes: TensorDictBase, sac_run: str | Path | None = None,
                expected_run: str | Path | None = None) -> dict[str, float]:
    """Measures against other runs' saved episodes: a SAC run (win rate, path distance) and a
    human-expected run (path distance to the paths she expects, in her believed world)."""
    return her_measures(human, sac_run, expected_run, include_explicability=False)(episodes)


def her_measures(human: SyntheticHuman, sac_run: str | Path | None = None,
                 expected_run: str | Path | None = None,
                 include_explicability: bool = True) -> Callable[[TensorDictBase], dict[str, float]]:
    """``episodes -> measures``: :func:`explicability` (unless ``include_explicability=False``) and the
    :func:`comparisons` with the runs given, whose episodes are read once, here (a run measures
    its episodes at every evaluation)."""
    sac = load_trajectories(run_folder(sac_run) / "eval_trajectories.pt") if sac_run else None
    expected = (load_trajectories(run_folder(expected_run) / "expected_trajectories.pt")
                if expected_run else None)
    sac_paths = episode_paths(sac) if sac is not None else None
    expected_paths = episode_paths(expected) if expected is not None else None

    def measure(episodes: TensorDictBase) -> dict[str, float]:
        out = explicability(human, episodes) if include_explicability else {}
        if sac is not None:
            out["win_rate_vs_sac"] = win_rate(human, episodes, sac)
            out["path_distance_to_sac"] = path_distance(episode_paths(episodes), sac_paths)
        if expected is not None:
            out["path_distance_to_expected"] = path_distance(episode_paths(episodes), expected_paths)
        return out

    return measure


def curve_return(history: Sequence[Mapping[str, float]]) -> float:
    """Time-averaged evaluation return of a learning curve (trapezoid rule over its frames).

    One number for "learning curve no worse" (appendix A.1.1 Figure 2): a run that reaches the
    same final return later scores lower, and uneven evaluation spacing is weighted by frames.
    """
    if not history:
        raise ValueError("curve_return needs at least one evaluation point (got an empty learning curve)")
    frames = [float(p["frames"]) for p in history]
    returns = [float(p["return_mean"]) for p in history]
    if any(b <= a for a, b in pairwise(frames)):
        raise ValueError(f"learning-curve frames must increase, got {frames}")
    if len(history) == 1:
        return returns[0]
    y, x = (torch.tensor(v, dtype=torch.float64) for v in (returns, frames))
    return torch.trapezoid(y, x).item() / (frames[-1] - frames[0])
