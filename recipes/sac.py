"""SAC on the task reward of a navigation domain (the agent's optimum, EPS at lambda = 0).

    python recipes/sac.py domain=d1 seed=0 frames=30000 logger=wandb run_dir=runs/sac_d1
    python recipes/sac.py resume=runs/sac_d1/checkpoints/last.pt run_dir=runs/sac_d1
    python recipes/sac.py domain=d1 world=human method=expected   # the human-expected policy

Steps: batched env -> Collector -> replay buffer -> SACLoss updates; deterministic
evaluation every ``eval.every`` frames; eval.json, paths.png, eval_trajectories.pt and
checkpoints in ``run_dir``. On the navigation domains eval.json also holds the explicability of
its episodes under the domain's default human (the measure EPS writes), so runs compare
without the episodes. With ``world=human`` SAC learns in the default human's believed
world (her ``T_H`` as the dynamics): the policy she expects. It is evaluated in the real world
(eval.json) and in hers (``believed_world``, expected_trajectories.pt, expected_paths.png).
"""

from __future__ import annotations

from functools import partial

import hydra
from omegaconf import DictConfig

from eps_torchrl.envs.domains import Layout
from eps_torchrl.evaluation.measures import explicability
from eps_torchrl.humans import make_human
from eps_torchrl.training.config import register_schema
from eps_torchrl.training.loop import OffPolicyTrainer
from eps_torchrl.training.run import (
    BuiltRun,
    believed_world_results,
    eval_env_factory,
    finish_run,
    loop_settings,
    make_collector,
    make_replay_buffer,
    make_sac,
    make_training_env,
    prepare_run,
    run_cli,
)

register_schema()
SAC_RESUME_KEYS = ("method", "domain", "seed", "world", "sac", "collect")


def build_sac_run(cfg: DictConfig) -> BuiltRun:
    """Builds the parts and the trainer of one run, untrained (``.run()`` trains and finishes)."""
    setup = prepare_run(cfg)
    layout = setup.layout
    env = make_training_env(cfg, layout)  # batched, exploring starts
    updater = make_sac(cfg, env)  # SACLoss (TanhNormal actor, twin Q, learned alpha) + Adam
    policy = updater.loss.actor_network  # shares its parameters with the loss: updates act at once

    trainer = OffPolicyTrainer(
        collector=make_collector(env, policy, cfg),
        buffer=make_replay_buffer(cfg),
        updater=updater,
        policy=policy,
        eval_env_fn=eval_env_factory(cfg, layout),
        settings=loop_settings(cfg),
        run_dir=setup.run_dir,
        logger=setup.logger,
        config=setup.config,
    )

    def finish() -> dict:
        extra = believed_world_results(trainer, cfg, layout, setup.run_dir) if cfg.world == "human" else {}
        measure = None
        if isinstance(layout, Layout):  # scored by her, as EPS is; driving has its own raters
            human = make_human(layout)
            extra["measured_with"] = human.name
            measure = partial(explicability, human)
        return finish_run(trainer, setup, cfg, extra, measure)

    return BuiltRun(trainer, setup, SAC_RESUME_KEYS, finish)


def train_sac(cfg: DictConfig) -> dict:
    """Builds the parts, trains (or resumes) and writes the run's outputs."""
    return build_sac_run(cfg).run()


@hydra.main(config_path="../configs", config_name="sac", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_cli(train_sac, cfg, lambda r: (
        f"sac {r['domain']} seed {r['seed']}: return {r['return_mean']:.1f} +- "
        f"{r['return_std']:.1f}, success {r['success_rate']:.0%}, "
        f"{'crash' if r['domain'] == 'highway' else 'pit'} {r['failure_rate']:.0%}"))


if __name__ == "__main__":
    main()
