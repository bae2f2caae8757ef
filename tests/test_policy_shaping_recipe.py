"""The policy-shaping recipe: combines a SAC and a DRLHP run; refuses runs of another domain."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import test_drlhp_recipe
import test_sac_recipe
from helpers import REPO, load_recipe
from hydra import compose, initialize_config_dir

from eps_torchrl.training.checkpoint import CheckpointError

shaping = load_recipe("policy_shaping")
sac = load_recipe("sac")


def config(run_dir: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        return compose("policy_shaping", overrides=[f"run_dir={run_dir}", "eval.episodes=8",
                                                    *overrides])


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("runs")
    sac.train_sac(test_sac_recipe.config(root / "sac"))
    test_drlhp_recipe.drlhp.train_drlhp(test_drlhp_recipe.config(root / "drlhp"))
    sac.train_sac(test_sac_recipe.config(root / "sac_d2", "domain=d2"))
    return {"sac": root / "sac", "drlhp": root / "drlhp", "sac_d2": root / "sac_d2"}


def test_policy_shaping_evaluates_the_product_of_two_runs(tmp_path: Path, runs) -> None:
    result = shaping.train_policy_shaping(config(tmp_path, f"sac_run={runs['sac']}",
                                                 f"drlhp_run={runs['drlhp'] / 'checkpoints' / 'last.pt'}"))
    assert json.loads((tmp_path / "eval.json").read_text()) == result
    assert result["method"] == "policy_shaping" and result["frames"] == 0
    for key in ("return_mean", "success_rate", "explicability", "path_distance_to_sac"):
        assert key in result
    assert 0.0 <= result["win_rate_vs_sac"] <= 1.0  # against the SAC run it combines
    assert (tmp_path / "paths.png").is_file() and (tmp_path / "eval_trajectories.pt").is_file()
    again = shaping.train_policy_shaping(config(tmp_path / "again", f"sac_run={runs['sac']}",
                                                f"drlhp_run={runs['drlhp']}"))
    assert again["return_mean"] == result["return_mean"]  # deterministic evaluation


def test_runs_of_another_domain_or_missing_runs_are_refused(tmp_path: Path, runs) -> None:
    with pytest.raises(CheckpointError, match="sac_run=.* was trained on 'd2', not on 'd1'"):
        shaping.train_policy_shaping(config(tmp_path, f"sac_run={runs['sac_d2']}",
                                            f"drlhp_run={runs['drlhp']}"))
    with pytest.raises(CheckpointError, match="drlhp_run=.*no checkpoint"):
        shaping.train_policy_shaping(config(tmp_path, f"sac_run={runs['sac']}",
                                            f"drlhp_run={tmp_path / 'nothing'}"))
