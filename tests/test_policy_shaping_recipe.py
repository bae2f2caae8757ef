"""The policy-shaping recipe: combines a SAC and a DRLHP run; refuses runs of another domain."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers import load_recipe, run_recipe, tiny_config

from eps_torchrl.evaluation.measures import win_rate
from eps_torchrl.evaluation.rollouts import load_trajectories
from eps_torchrl.humans import make_human
from eps_torchrl.training.checkpoint import CheckpointError

shaping = load_recipe("policy_shaping")
sac = load_recipe("sac")


def config(run_dir: Path, *overrides: str):
    return tiny_config("policy_shaping", run_dir, *overrides)




@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("runs")
    run_recipe("sac", tiny_config("sac", root / "sac"))
    run_recipe("drlhp", tiny_config("drlhp", root / "drlhp"))
    run_recipe("sac", tiny_config("sac", root / "sac_d2", "domain=d2"))
    return {"sac": root / "sac", "drlhp": root / "drlhp", "sac_d2": root / "sac_d2"}


def test_policy_shaping_evaluates_the_product_of_two_runs(tmp_path: Path, runs) -> None:
    result = shaping.train_policy_shaping(config(tmp_path, f"sac_run={runs['sac']}",
                                                 f"drlhp_run={runs['drlhp'] / 'checkpoints' / 'last.pt'}"))
    assert json.loads((tmp_path / "eval.json").read_text()) == result
    assert result["method"] == "policy_shaping" and result["frames"] == 0
    for key in ("return_mean", "success_rate", "explicability", "path_distance_to_sac"):
        assert key in result
    assert 0.0 <= result["win_rate_vs_sac"] <= 1.0  # against the SAC run it combines
    her = make_human("d1", "default", seed=0)  # the recipe's human (human.kind, seed)
    assert result["measured_with"] == her.name
    mine, theirs = (load_trajectories(run / "eval_trajectories.pt") for run in (tmp_path, runs["sac"]))
    assert result["win_rate_vs_sac"] == pytest.approx(win_rate(her, mine, theirs))  # the two saved files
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
