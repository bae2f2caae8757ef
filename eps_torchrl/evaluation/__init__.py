"""Evaluation episodes, the measures of docs/method.md, and figures."""

from eps_torchrl.evaluation.plots import draw_domain, draw_paths, save_paths_figure
from eps_torchrl.evaluation.rollouts import (
    episode_metrics,
    episode_paths,
    first_episode_mask,
    run_episodes,
)

__all__ = [
    "draw_domain", "draw_paths", "episode_metrics", "episode_paths", "first_episode_mask",
    "run_episodes", "save_paths_figure",
]
