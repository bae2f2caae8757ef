"""Trained policies from finished runs: rebuilds a run's SAC actor from its checkpoint."""

from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf
from torchrl.modules import ProbabilisticActor

from eps_torchrl.envs.highway.domain import DrivingDomain
from eps_torchrl.envs.layout import Layout
from eps_torchrl.training.checkpoint import CheckpointError, load_checkpoint
from eps_torchrl.training.run import make_sac, make_training_env


def checkpoint_of(run: str | Path) -> Path:
    """``run`` itself if it is a file, else ``<run>/checkpoints/last.pt``."""
    run = Path(run)
    return run if run.is_file() else run / "checkpoints" / "last.pt"


def load_trained_actor(run: str | Path, layout: Layout | DrivingDomain, key: str = "run") -> ProbabilisticActor:
    """The SAC actor of a finished run on ``layout`` or the driving domain (``key`` names the setting
    in errors)."""
    path = checkpoint_of(run)
    if not path.is_file():
        raise CheckpointError(f"{key}={str(run)!r}: no checkpoint at {str(path)!r}; give a run "
                              "folder or a checkpoint file")
    state = load_checkpoint(path)
    cfg = OmegaConf.merge({"world": "agent"}, state["config"])  # runs from before `world` existed
    if cfg.domain.name != layout.name:
        raise CheckpointError(f"{key}={str(run)!r} was trained on {cfg.domain.name!r}, not on "
                              f"{layout.name!r}")
    updater = make_sac(cfg, make_training_env(cfg, layout))
    updater.load_state_dict(state["updater"])
    actor = updater.loss.actor_network
    actor.eval()
    return actor
