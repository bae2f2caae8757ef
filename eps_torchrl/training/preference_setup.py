"""The parts a preference recipe (EPS, DRLHP) adds to SAC, built once from the config."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig
from torchrl.data import TensorDictReplayBuffer

from eps_torchrl.envs.layout import Layout
from eps_torchrl.humans import SyntheticHuman, make_human
from eps_torchrl.modules import GaussianDynamics, SurrogateReward
from eps_torchrl.preferences import make_selector, sample_pairs
from eps_torchrl.preferences.models import preference_accuracy
from eps_torchrl.training.preference_hook import PreferenceLearningHook, PreferenceSchedule
from eps_torchrl.training.run import make_replay_buffer
from eps_torchrl.transforms import ReshapedReward, ensemble_mean


@dataclass
class PreferenceParts:
    """The human, the learners, the reshaping buffer and the loop hook of one run."""

    human: SyntheticHuman
    dynamics: GaussianDynamics | None
    reward: SurrogateReward | None
    shaping: ReshapedReward
    buffer: TensorDictReplayBuffer
    hook: PreferenceLearningHook


def labeler_settings(cfg: DictConfig) -> dict[str, Any]:
    return {k: v for k, v in cfg.human.items() if k != "kind"}


def build_preference_parts(cfg: DictConfig, layout: Layout, task_weight: float) -> PreferenceParts:
    """Human, ``T^_A`` (expectation model only), ``u^_H`` (or the oracle), shaping buffer, hook.

    ``task_weight`` is 1 for EPS (``r_A + lam u``) and 0 for DRLHP (``lam u`` alone).
    """
    p = cfg.preferences
    obs_range = (0.0, float(layout.size))
    human = make_human(layout, cfg.human.kind, seed=cfg.seed, **labeler_settings(cfg))
    dynamics = reward = None
    if cfg.oracle:  # the exact u_H: nothing to learn
        surrogate = lambda obs, act: human.oracle_surrogate(obs, act, samples=16)  # noqa: E731
    else:
        if p.model == "expectation":
            dynamics = GaussianDynamics(2, 2, obs_range=obs_range)
        reward = SurrogateReward(2, 2, members=p.members, obs_range=obs_range)
        surrogate = ensemble_mean(reward)
    shaping = ReshapedReward(surrogate, lam=cfg.lam, task_weight=task_weight)
    buffer = make_replay_buffer(cfg, transform=shaping)  # reward recomputed at every sample
    schedule = PreferenceSchedule(
        segment_length=p.segment_length, queries=p.queries, pairs_per_query=p.pairs_per_query,
        candidates=p.candidates, query_every=p.query_every, start_after=p.start_after,
        dynamics_steps=p.dynamics_steps, reward_epochs=p.reward_epochs, reward_lr=p.reward_lr,
        normalizer_samples=p.normalizer_samples, model=p.model,
    )
    hook = PreferenceLearningHook(buffer, shaping, human, schedule, dynamics, reward)
    hook.selector = make_selector(p.selector, hook.logits, seed=cfg.seed)
    return PreferenceParts(human, dynamics, reward, shaping, buffer, hook)


def preference_results(parts: PreferenceParts, cfg: DictConfig, layout: Layout,
                       run_dir: Path) -> dict[str, Any]:
    """Saves the answers and measures the model on 1,000 fresh pairs and a fresh copy of her."""
    hook = parts.hook
    extra: dict[str, Any] = {"lam": cfg.lam, "human": cfg.human.kind, "oracle": cfg.oracle,
                             "queries": len(hook.dataset), "preference_accuracy": None}
    if parts.reward is not None and len(hook.dataset):
        hook.dataset.save(run_dir / "preferences.npz")
        held_out = sample_pairs(hook.segments, 1000)
        her = make_human(layout, cfg.human.kind, seed=cfg.seed + 10_000, **labeler_settings(cfg))
        answers = her.label(held_out)
        keep = ~answers["skipped"]
        with torch.no_grad():
            extra["preference_accuracy"] = preference_accuracy(hook.logits(held_out[keep]),
                                                               answers["label"][keep])
    return extra


PREFERENCE_RESUME_KEYS = ("method", "domain", "seed", "lam", "human", "oracle", "sac", "collect",
                          "preferences")
