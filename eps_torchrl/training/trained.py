"""Finished runs, rebuilt from their checkpoints: a run's SAC actor, or its learned preference model."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from torchrl.modules import ProbabilisticActor

from eps_torchrl.envs.highway.domain import DrivingDomain
from eps_torchrl.envs.layout import Layout
from eps_torchrl.training.checkpoint import CheckpointError, load_checkpoint
from eps_torchrl.training.config import validate
from eps_torchrl.training.preference_hook import PreferenceLearningHook
from eps_torchrl.training.preference_setup import WEB_KINDS, build_preference_parts
from eps_torchrl.training.run import make_sac, make_training_env


def checkpoint_of(run: str | Path) -> Path:
    """``run`` itself if it is a file, else ``<run>/checkpoints/last.pt``."""
    run = Path(run)
    return run if run.is_file() else run / "checkpoints" / "last.pt"


def load_run_checkpoint(run: str | Path, key: str = "run") -> dict[str, Any]:
    """The checkpoint of a finished run (folder or file), or an error naming ``key`` and the path."""
    path = checkpoint_of(run)
    if not path.is_file():
        raise CheckpointError(f"{key}={str(run)!r}: no checkpoint at {str(path)!r}; give a run "
                              "folder or a checkpoint file")
    return load_checkpoint(path)


def load_trained_actor(run: str | Path, layout: Layout | DrivingDomain, key: str = "run") -> ProbabilisticActor:
    """The SAC actor of a finished run on ``layout`` or the driving domain (``key`` names the setting
    in errors)."""
    state = load_run_checkpoint(run, key)
    cfg = OmegaConf.merge({"world": "agent"}, state["config"])  # runs from before `world` existed
    if cfg.domain.name != layout.name:
        raise CheckpointError(f"{key}={str(run)!r} was trained on {cfg.domain.name!r}, not on "
                              f"{layout.name!r}")
    updater = make_sac(cfg, make_training_env(cfg, layout))
    updater.load_state_dict(state["updater"])
    actor = updater.loss.actor_network
    actor.eval()
    return actor


@dataclass
class TrainedPreferences:
    """A finished EPS or DRLHP run's config, checkpoint and preference hook (``u^_H``, ``T^_A``)."""

    config: DictConfig
    layout: Layout | DrivingDomain
    hook: PreferenceLearningHook
    state: dict[str, Any]


def load_trained_preferences(run: str | Path, key: str = "run") -> TrainedPreferences:
    """Rebuilds the learned preference model of a finished run (EPS or DRLHP, synthetic human)
    from its checkpoint, for scoring it on pairs it never saw (``hook.logits``)."""
    state = load_run_checkpoint(run, key)
    cfg = OmegaConf.create(state["config"])
    if cfg.get("oracle") or "preferences" not in cfg:
        raise CheckpointError(f"{key}={str(run)!r} learned no preference model (method={cfg.method!r}, "
                              f"oracle={cfg.get('oracle')}); give a learned EPS or DRLHP run")
    if cfg.human.kind in WEB_KINDS:
        raise CheckpointError(f"{key}={str(run)!r} was labelled by people (human={cfg.human.kind!r}); "
                              "rebuilding it would restart the labelling service")
    layout = validate(cfg)
    parts = build_preference_parts(cfg, layout, task_weight=0.0 if cfg.method == "drlhp" else 1.0)
    parts.hook.load_state_dict(state["hooks"]["0"])
    return TrainedPreferences(cfg, layout, parts.hook, state)
