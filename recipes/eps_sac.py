"""Explicable Policy Search (Algorithm 1) on a navigation domain.

    python recipes/eps_sac.py domain=d1 lam=1.0 seed=0 logger=wandb run_dir=runs/eps_d1
    python recipes/eps_sac.py domain=d1 oracle=true        # exact u_H (the bound for learned EPS)
    python recipes/eps_sac.py domain=d3 human=unbiased     # T_H = T_A: should recover SAC

Every batch: collect -> fit T^_A; every ``preferences.query_every`` frames: slice segment
pairs from the buffer, select, ask the synthetic human, fit u^_H with the expectation model
on all answers, refit the normaliser; SAC updates on r_A + lam * u_norm, computed when the
buffer is sampled.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from eps_torchrl.evaluation.measures import explicability
from eps_torchrl.training.config import register_schema
from eps_torchrl.training.loop import OffPolicyTrainer
from eps_torchrl.training.preference_setup import (
    PREFERENCE_RESUME_KEYS,
    build_preference_parts,
    preference_results,
)
from eps_torchrl.training.run import (
    eval_env_factory,
    finish_run,
    loop_settings,
    make_collector,
    make_sac,
    make_training_env,
    prepare_run,
    run_cli,
)

register_schema()
TASK_WEIGHT = 1.0  # EPS: r_A + lam * u_H (DRLHP uses 0)


def train_eps(cfg: DictConfig, task_weight: float = TASK_WEIGHT) -> dict:
    """Builds the parts, trains (or resumes) and writes the run's outputs."""
    setup = prepare_run(cfg)
    layout = setup.layout
    env = make_training_env(cfg, layout)  # batched, exploring starts
    updater = make_sac(cfg, env)  # SACLoss (TanhNormal actor, twin Q, learned alpha) + Adam
    parts = build_preference_parts(cfg, layout, task_weight)  # human, learners, shaping, hook

    policy = updater.loss.actor_network
    trainer = OffPolicyTrainer(
        collector=make_collector(env, policy, cfg), buffer=parts.buffer, updater=updater,
        policy=policy, settings=loop_settings(cfg), run_dir=setup.run_dir, logger=setup.logger,
        eval_env_fn=eval_env_factory(cfg, layout),
        hooks=[parts.hook], config=setup.config,
    )
    try:
        if setup.checkpoint is not None:
            trainer.resume(setup.checkpoint, must_match=PREFERENCE_RESUME_KEYS)
        trainer.train()
    finally:
        parts.close()  # stops the labelling service of human=web
    extra = preference_results(parts, cfg, layout, setup.run_dir)
    return finish_run(trainer, setup, cfg, extra,
                      measure=lambda episodes: explicability(parts.human, episodes))


@hydra.main(config_path="../configs", config_name="eps_sac", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_cli(train_eps, cfg, lambda r: (
        f"eps {r['domain']} lam {r['lam']} seed {r['seed']}: return {r['return_mean']:.1f}, "
        f"success {r['success_rate']:.0%}, explicability {r['explicability']:.1f}, "
        f"preference accuracy {r['preference_accuracy']}"))


if __name__ == "__main__":
    main()
