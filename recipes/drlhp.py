"""DRLHP (Christiano et al. 2017) on a navigation domain: SAC on a learned reward alone.

    python recipes/drlhp.py domain=d1 seed=0
    python recipes/drlhp.py domain=d3 preferences.members=5 human=unbiased

The reward ``r^`` is fitted with the Bradley-Terry model ``S^ = sum_t r^(s_t, a_t)`` by an
ensemble (``preferences.members``, default 3) whose disagreement picks the queries; SAC
learns on ``lam * r^_norm`` only (no task reward), so it follows the human's (biased)
taste fully. Same parts, loop and outputs as EPS (``recipes/eps_sac.py``).
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from eps_torchrl.training.config import register_schema
from eps_torchrl.training.preference_run import summary_line, train_with_preferences
from eps_torchrl.training.run import run_cli

register_schema()
TASK_WEIGHT = 0.0  # DRLHP: the learned reward alone


def train_drlhp(cfg: DictConfig) -> dict:
    """Trains (or resumes) DRLHP and writes the run's outputs; returns eval.json's content."""
    return train_with_preferences(cfg, task_weight=TASK_WEIGHT)


@hydra.main(config_path="../configs", config_name="drlhp", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_cli(train_drlhp, cfg, summary_line)


if __name__ == "__main__":
    main()
