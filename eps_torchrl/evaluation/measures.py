"""Measures of FORMULATION.md that need the synthetic human: explicability of episodes."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from eps_torchrl.evaluation.rollouts import MASK
from eps_torchrl.humans.synthetic import SyntheticHuman


@torch.no_grad()
def explicability(human: SyntheticHuman, episodes: TensorDictBase) -> dict[str, float]:
    """``S_H`` summed over each episode, and her mean per-step ``log T_H``.

    Not ``S_H`` per step: a longer, more expected path spreads the goal's reward over more
    steps, so that average can fall while everything she cares about rises.
    """
    mask = episodes[MASK].float()
    log_t = human.belief.log_prob(episodes["observation"], episodes["action"],
                                  episodes["next", "observation"])
    reward = episodes["next", "reward"].squeeze(-1)
    s_h = ((reward + log_t) * mask).sum(1)
    return {
        "explicability": s_h.mean().item(),
        "explicability_std": s_h.std(unbiased=False).item() if s_h.numel() > 1 else 0.0,
        "belief_log_likelihood_per_step": ((log_t * mask).sum() / mask.sum()).item(),
    }
