"""Explicable Policy Search (Algorithm 1) on a navigation domain.

    python recipes/eps_sac.py domain=d1 lam=1.0 seed=0 logger=wandb run_dir=runs/eps_d1
    python recipes/eps_sac.py domain=d1 oracle=true        # exact u_H (the bound for learned EPS)
    python recipes/eps_sac.py domain=d3 human=unbiased     # T_H = T_A: should recover SAC

Every batch: collect -> fit T^_A; every ``preferences.query_every`` frames: slice segment
pairs from the buffer, select, ask the synthetic human, fit u^_H on all answers, refit the
normaliser; SAC updates on r_A + lam * u_norm computed when the buffer is sampled.
"""

from __future__ import annotations

import sys

import hydra
import torch
from omegaconf import DictConfig

from eps_torchrl.envs import LayoutError, make_navigation
from eps_torchrl.evaluation.measures import explicability
from eps_torchrl.humans import make_human
from eps_torchrl.modules import GaussianDynamics, SurrogateReward
from eps_torchrl.preferences import make_selector, sample_pairs
from eps_torchrl.preferences.models import preference_accuracy
from eps_torchrl.training import SACUpdater, make_sac_loss
from eps_torchrl.training.checkpoint import CheckpointError
from eps_torchrl.training.config import ConfigError, register_schema
from eps_torchrl.training.loop import OffPolicyTrainer
from eps_torchrl.training.preference_hook import PreferenceLearningHook, PreferenceSchedule
from eps_torchrl.training.run import (
    finish_run,
    loop_settings,
    make_collector,
    make_replay_buffer,
    prepare_run,
)
from eps_torchrl.transforms import ReshapedReward, ensemble_mean

register_schema()


def train_eps(cfg: DictConfig) -> dict:
    """Builds the parts, trains (or resumes) and writes the run's outputs."""
    setup = prepare_run(cfg)
    layout, p = setup.layout, cfg.preferences
    obs_range = (0.0, float(layout.size))
    env = make_navigation(layout, batch_size=cfg.collect.num_envs, seed=cfg.seed, device=cfg.device,
                          exploring_starts=cfg.collect.exploring_starts)
    loss = make_sac_loss(
        obs_dim=2, action_spec=env.action_spec_unbatched, hidden=tuple(cfg.sac.hidden),
        gamma=cfg.sac.gamma, alpha_init=cfg.sac.alpha_init, target_entropy=cfg.sac.target_entropy,
        obs_range=obs_range, device=cfg.device,
    )
    updater = SACUpdater(loss, lr=cfg.sac.lr, tau=cfg.sac.tau, compile=cfg.sac.compile)

    labeler = {k: v for k, v in cfg.human.items() if k != "kind"}
    human = make_human(layout, cfg.human.kind, seed=cfg.seed, **labeler)
    if cfg.oracle:  # the exact u_H: nothing to learn
        dynamics = reward = None
        surrogate = lambda obs, act: human.oracle_surrogate(obs, act, samples=16)  # noqa: E731
    else:
        dynamics = GaussianDynamics(2, 2, obs_range=obs_range)
        reward = SurrogateReward(2, 2, members=p.members, obs_range=obs_range)
        surrogate = ensemble_mean(reward)
    shaping = ReshapedReward(surrogate, lam=cfg.lam)  # r_A + lam * u_norm, at sample time
    buffer = make_replay_buffer(cfg, transform=shaping)
    schedule = PreferenceSchedule(
        segment_length=p.segment_length, queries=p.queries, pairs_per_query=p.pairs_per_query,
        candidates=p.candidates, query_every=p.query_every, start_after=p.start_after,
        dynamics_steps=p.dynamics_steps, reward_epochs=p.reward_epochs, reward_lr=p.reward_lr,
        normalizer_samples=p.normalizer_samples, model=p.model,
    )
    hook = PreferenceLearningHook(buffer, shaping, human, schedule, dynamics, reward)
    hook.selector = make_selector(p.selector, hook.logits, seed=cfg.seed)

    policy = loss.actor_network
    trainer = OffPolicyTrainer(
        collector=make_collector(env, policy, cfg), buffer=buffer, updater=updater,
        policy=policy, settings=loop_settings(cfg), run_dir=setup.run_dir, logger=setup.logger,
        eval_env_fn=lambda seed, n: make_navigation(layout, batch_size=n, seed=seed, device=cfg.device),
        hooks=[hook], config=setup.config,
    )
    if setup.checkpoint is not None:
        trainer.resume(setup.checkpoint, must_match=("method", "domain", "seed", "lam", "human",
                                                     "oracle", "sac", "collect", "preferences"))
    trainer.train()

    extra = {"lam": cfg.lam, "human": cfg.human.kind, "oracle": cfg.oracle, "queries": len(hook.dataset),
             "preference_accuracy": None}
    if reward is not None and len(hook.dataset):
        hook.dataset.save(setup.run_dir / "preferences.npz")
        held_out = sample_pairs(hook.segments, 1000)  # fresh pairs, a fresh copy of her
        answers = make_human(layout, cfg.human.kind, seed=cfg.seed + 10_000, **labeler).label(held_out)
        keep = ~answers["skipped"]
        with torch.no_grad():
            extra["preference_accuracy"] = preference_accuracy(hook.logits(held_out[keep]),
                                                               answers["label"][keep])
    return finish_run(trainer, setup, cfg, extra, measure=lambda eps: explicability(human, eps))


@hydra.main(config_path="../configs", config_name="eps_sac", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        r = train_eps(cfg)
    except (ConfigError, LayoutError, CheckpointError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    print(f"eps {r['domain']} lam {r['lam']} seed {r['seed']}: return {r['return_mean']:.1f}, "
          f"success {r['success_rate']:.0%}, explicability {r['explicability']:.1f}, "
          f"preference accuracy {r['preference_accuracy']} ({r['wall_seconds']:.0f} s) -> {cfg.run_dir}")


if __name__ == "__main__":
    main()
