"""Deterministic evaluation episodes on a batched env, and the measures every recipe reports."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

MASK = "mask"


def first_episode_mask(done: torch.Tensor) -> torch.Tensor:
    """``[B, T]`` mask of the steps up to and including each env's first ``done``."""
    done = done.reshape(done.shape[0], done.shape[1]).long()
    before = done.cumsum(1) - done  # dones strictly before t
    return before == 0


@torch.no_grad()
def run_episodes(
    env: EnvBase, policy: TensorDictModuleBase | None, max_steps: int, deterministic: bool = True
) -> TensorDictBase:
    """One episode per sub-env of ``env`` (``[B, max_steps]``), with a ``"mask"`` of valid steps.

    The policy acts by its mode when ``deterministic`` (``tanh(loc)`` for TanhNormal);
    ``policy=None`` takes uniform random actions.
    Steps after an env's first episode ends are kept in the tensordict but masked out. The
    episodes come back on the CPU, where her measures, the figures and the saved files use them,
    whatever device the env and policy ran on.
    """
    kind = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with set_exploration_type(kind):
        td = env.rollout(max_steps, policy, break_when_any_done=False, auto_cast_to_device=True).cpu()
    td.set(MASK, first_episode_mask(td["next", "done"]))
    return td


def episode_metrics(episodes: TensorDictBase, failure_key: str = "pit") -> dict[str, float]:
    """Return mean/std, success and failure rates (the pit; a crash when driving) and mean
    length of masked episodes."""
    mask = episodes[MASK]
    reward = episodes["next", "reward"].squeeze(-1)
    returns = (reward * mask).sum(1)
    ended = episodes["next", "done"].squeeze(-1) & mask
    success = (episodes["next", "success"].squeeze(-1) & ended).any(1)
    failure = (episodes["next", failure_key].squeeze(-1) & ended).any(1)
    n = returns.numel()
    return {
        "return_mean": returns.mean().item(),
        "return_std": returns.std(unbiased=False).item() if n > 1 else 0.0,
        "success_rate": success.float().mean().item(),
        "failure_rate": failure.float().mean().item(),
        "episode_length": mask.sum(1).float().mean().item(),
        "episodes": n,
    }


def episode_paths(episodes: TensorDictBase) -> list[torch.Tensor]:
    """Each episode's positions ``[len + 1, 2]``: the start, then every realised next state."""
    obs, nxt, mask = episodes["observation"], episodes["next", "observation"], episodes[MASK]
    paths = []
    for b in range(obs.shape[0]):
        steps = int(mask[b].sum())
        paths.append(torch.cat([obs[b, :1], nxt[b, :steps]], 0))
    return paths


def load_trajectories(path: str | Path) -> TensorDictBase:
    """Reads saved episodes (``eval_trajectories.pt``, ``expected_trajectories.pt``) as a TensorDict."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no saved episodes at {str(path)!r}")
    return torch.load(path, map_location="cpu", weights_only=False)


def run_folder(run: str | Path) -> Path:
    """A run's folder from the folder itself or from one of its checkpoints (``<run>/checkpoints/x.pt``)."""
    run = Path(run)
    return run.parent.parent if run.is_file() and run.parent.name == "checkpoints" else run


def finished_return(run: str | Path) -> float | None:
    """A finished run's final evaluation return (its ``eval.json``), or None if it has not finished."""
    finished = run_folder(run) / "eval.json"
    return json.loads(finished.read_text())["return_mean"] if finished.is_file() else None
