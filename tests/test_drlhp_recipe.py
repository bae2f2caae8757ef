"""The DRLHP recipe on a tiny budget: Bradley-Terry ensemble, disagreement queries, no task reward."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from helpers import load_recipe, shaped_sample, tiny_config

from eps_torchrl.preferences import PreferenceDataset

drlhp = load_recipe("drlhp")


def config(run_dir: Path, *overrides: str):
    return tiny_config("drlhp", run_dir, *overrides)




def test_tiny_drlhp_run_learns_a_bradley_terry_ensemble_without_dynamics(tmp_path: Path) -> None:
    cfg = config(tmp_path)
    assert cfg.preferences.model == "bradley_terry" and cfg.preferences.selector == "disagreement"
    result = drlhp.train_drlhp(cfg)
    assert json.loads((tmp_path / "eval.json").read_text()) == result
    assert result["method"] == "drlhp" and result["queries"] == 40
    assert result["bound"] == "none"  # auto: no r_A in its reward
    assert 0.0 <= result["preference_accuracy"] <= 1.0
    assert len(PreferenceDataset.load(tmp_path / "preferences.npz")) == 40
    hook = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=False)["preferences"]
    assert hook["dynamics"] is None  # Bradley-Terry needs no T^_A
    assert all(v.shape[0] == 3 for k, v in hook["reward"].items() if "weight" in k)  # 3 members stacked


def test_drlhp_trains_on_the_learned_reward_alone(tmp_path: Path) -> None:
    """A sampled batch's reward is lam * u_norm: the task reward does not enter it."""
    cfg = config(tmp_path)
    sample, u = shaped_sample(cfg)
    torch.testing.assert_close(sample["next", "reward"].squeeze(-1), cfg.lam * u)
    assert not torch.allclose(sample["next", "reward"], sample["next", "task_reward"])


def test_drlhp_refuses_the_task_reward_bound(tmp_path: Path) -> None:
    """The bound needs ``R_H = r_A`` and ``r_A`` in the reward; DRLHP has neither."""
    from eps_torchrl.training.config import ConfigError, validate

    with pytest.raises(ConfigError, match="preferences.bound='task_reward' is not allowed for method='drlhp'"):
        validate(config(tmp_path, "preferences.bound=task_reward"))
