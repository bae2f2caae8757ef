"""Test helpers: the repo root, loading recipe scripts as modules, a shaped buffer sample."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def load_recipe(name: str):
    """Imports ``recipes/<name>.py`` as a module (recipes are scripts, not package modules)."""
    path = REPO / "recipes" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"recipe_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def shaped_sample(cfg, task_weight: float, batch: int = 64):
    """A preference recipe's shaping buffer filled with 4 x 20 seeded random steps of its
    domain: returns a sampled batch and the normalised ``u`` of its state-actions (flat)."""
    import torch

    from eps_torchrl.envs import make_navigation
    from eps_torchrl.training.config import validate
    from eps_torchrl.training.preference_setup import build_preference_parts

    layout = validate(cfg)
    parts = build_preference_parts(cfg, layout, task_weight=task_weight)
    env = make_navigation(layout, batch_size=4, seed=0)
    torch.manual_seed(0)
    parts.buffer.extend(env.rollout(20, break_when_any_done=False).transpose(0, 1))
    sample = parts.buffer.sample(batch)
    u = parts.shaping.normalizer(parts.shaping.surrogate(sample["observation"], sample["action"]))
    return sample, u.reshape(-1)
