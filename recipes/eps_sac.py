"""Explicable Policy Search (Algorithm 1) on a navigation domain.

    python recipes/eps_sac.py domain=d1 lam=1.0 seed=0 logger=wandb run_dir=runs/eps_d1
    python recipes/eps_sac.py domain=d1 oracle=true        # exact u_H (the bound for learned EPS)
    python recipes/eps_sac.py domain=d3 human=unbiased     # T_H = T_A: should recover SAC
    python recipes/eps_sac.py domain=d1 human=web          # people label in a browser

Every batch: collect -> fit T^_A; every ``preferences.query_every`` frames: slice segment
pairs from the buffer, select, ask the labeler, fit u^_H with the expectation model (which
reads her answers through log T^_A) on all answers, refit the normaliser; SAC updates on
r_A + lam * u_norm, computed when the buffer is sampled. The parts are built in
``eps_torchrl.training.preference_setup``; DRLHP (``recipes/drlhp.py``) shares them.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from eps_torchrl.training.config import register_schema
from eps_torchrl.training.preference_run import summary_line, train_with_preferences
from eps_torchrl.training.run import run_cli

register_schema()
TASK_WEIGHT = 1.0  # EPS: r_A + lam * u_H


def train_eps(cfg: DictConfig) -> dict:
    """Trains (or resumes) EPS and writes the run's outputs; returns eval.json's content."""
    return train_with_preferences(cfg, task_weight=TASK_WEIGHT)


@hydra.main(config_path="../configs", config_name="eps_sac", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_cli(train_eps, cfg, summary_line)


if __name__ == "__main__":
    main()
