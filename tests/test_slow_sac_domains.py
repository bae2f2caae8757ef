"""SAC at its default budget reaches the goal on every domain (slow: minutes per domain)."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import REPO, load_recipe
from hydra import compose, initialize_config_dir


@pytest.mark.slow
@pytest.mark.parametrize("domain", ["d1", "d2", "d3", "d4"])
def test_sac_default_budget_succeeds(tmp_path: Path, domain: str) -> None:
    sac = load_recipe("sac")
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose("sac", overrides=[f"domain={domain}", "logger=none", f"run_dir={tmp_path}"])
    result = sac.train_sac(cfg)
    assert result["success_rate"] >= 0.9, result
