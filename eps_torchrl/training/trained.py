"""Finished runs, rebuilt from their checkpoints: a run's SAC actor, or its learned preference model."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from torchrl.modules import ProbabilisticActor

from eps_torchrl.envs.domain import Domain
from eps_torchrl.preferences import PreferenceModel, make_preference_model
from eps_torchrl.training.checkpoint import CheckpointError, load_checkpoint
from eps_torchrl.training.config import validate
from eps_torchrl.training.factories import WEB_KINDS, make_sac_updater
from eps_torchrl.training.run import sac_settings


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


def preference_state(state: dict[str, Any]) -> dict[str, Any]:
    """The preference learner's part of a run's checkpoint (``"hooks"``: checkpoints written
    before the learner had its own key)."""
    if state.get("preferences") is not None:
        return state["preferences"]
    if "hooks" in state and "0" in state["hooks"]:
        return state["hooks"]["0"]
    raise CheckpointError(f"checkpoint {state.get('path', '')!r} holds no preference learner; give an EPS or "
                          "DRLHP run")


def load_trained_actor(run: str | Path, domain: Domain, key: str = "run") -> ProbabilisticActor:
    """The SAC actor of a finished run on ``domain`` (``key`` names the setting in errors)."""
    state = load_run_checkpoint(run, key)
    cfg = OmegaConf.merge({"world": "agent"}, state["config"])  # runs from before `world` existed
    if cfg.domain.name != domain.name:
        raise CheckpointError(f"{key}={str(run)!r} was trained on {cfg.domain.name!r}, not on "
                              f"{domain.name!r}")
    settings = sac_settings(cfg)
    settings["updater"] = "torchrl"  # the checkpoint is TorchRL's loss either way; no step is taken
    updater = make_sac_updater(domain.make_env(1, cfg.seed), **settings)
    updater.load_state_dict(state["updater"])
    actor = updater.loss.actor_network
    actor.eval()
    return actor


@dataclass
class TrainedPreferences:
    """A finished EPS or DRLHP run's config, checkpoint and learned preference model."""

    config: DictConfig
    domain: Domain
    model: PreferenceModel
    state: dict[str, Any]

    def logits(self, pairs):
        """The model's preference logits ``[N, E]`` of pairs ``[N, 2, k]``."""
        return self.model.logits(pairs)


def load_trained_preferences(run: str | Path, key: str = "run") -> TrainedPreferences:
    """Rebuilds the learned preference model (``u^_H`` and, for EPS, ``T^_A``) of a finished run
    labelled by a synthetic human, for scoring it on pairs it never saw."""
    state = load_run_checkpoint(run, key)
    cfg = OmegaConf.create(state["config"])
    if cfg.get("oracle") or "preferences" not in cfg:
        raise CheckpointError(f"{key}={str(run)!r} learned no preference model (method={cfg.method!r}, "
                              f"oracle={cfg.get('oracle')}); give a learned EPS or DRLHP run")
    if cfg.human.kind in WEB_KINDS:
        raise CheckpointError(f"{key}={str(run)!r} was labelled by people (human={cfg.human.kind!r}); "
                              "rebuilding it would restart the labelling service")
    domain = validate(cfg)
    p = cfg.preferences
    dynamics, reward = domain.make_learners(p.model, p.members)
    model = make_preference_model(p.model, reward, dynamics)
    model.load_state_dict(preference_state(state))
    return TrainedPreferences(cfg, domain, model, state)
