"""SAC on the task reward (the agent's optimum, EPS at lambda = 0), or in her believed world.

    python recipes/sac.py domain=d1 seed=0 frames=30000 logger=wandb run_dir=runs/sac_d1
    python recipes/sac.py resume=runs/sac_d1/checkpoints/last.pt run_dir=runs/sac_d1
    python recipes/sac.py domain=d1 world=human method=expected   # the human-expected policy

The parts, in the order they are built below: the batched env (``world=human``: the dynamics
she believes, so SAC learns the policy she expects); SAC (TorchRL's SACLoss, Adam, soft target
updates); the collector; a uniform replay buffer; then the loop: collect -> store -> SAC update
-> evaluate, log -> checkpoint. Evaluation is always in the real world. Where the domain has a
default human, eval.json also holds her explicability of the episodes (the measure EPS writes);
``world=human`` adds the episodes in her world (``believed_world``, expected_trajectories.pt).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import hydra
from omegaconf import DictConfig

from eps_torchrl.evaluation.measures import explicability
from eps_torchrl.training.config import RecipeConfig, register_schema
from eps_torchrl.training.factories import make_collector, make_replay_buffer, make_sac_updater
from eps_torchrl.training.loop import MetricLog, Run
from eps_torchrl.training.progress import evaluation_hooks
from eps_torchrl.training.run import (
    BuiltRun,
    believed_world_results,
    cli_main,
    finish_run,
    loop_settings,
    make_evaluator,
    prepare_run,
    run_cli,
    sac_settings,
)

register_schema()
SAC_RESUME_KEYS = ("method", "domain", "seed", "world", "sac", "collect")


def build(cfg: DictConfig) -> BuiltRun:
    """Every part of one run, untrained; :func:`train` runs the loop, ``finish`` writes the outputs."""
    setup = prepare_run(cfg, RecipeConfig)  # checks, seeds, logger, the checkpoint to resume
    domain = setup.domain

    # The env: batched, exploring starts (world=human: her believed dynamics).
    env = domain.make_env(cfg.collect.num_envs, cfg.seed, world=cfg.world,
                          exploring_starts=cfg.collect.exploring_starts, device=cfg.device)
    # SAC: TanhNormal actor (categorical for one-hot actions), twin Q, learned alpha, Adam.
    updater = make_sac_updater(env, **sac_settings(cfg))
    policy = updater.loss.actor_network  # the acting policy: the loss's actor (the stacked step syncs it)

    # Scored by her, as EPS is, at every evaluation and the last (None: a domain without one).
    her = domain.default_human()
    measure = partial(explicability, her) if her is not None else None

    # The collector and the replay buffer ([time, env] storage), then the run the loop steps.
    collector = make_collector(env, policy, cfg.collect.frames_per_batch, cfg.collect.init_random_frames,
                               cfg.device)
    buffer = make_replay_buffer(cfg.sac.buffer_size, cfg.sac.batch_size, cfg.device)
    run = Run(collector=collector, buffer=buffer, updater=updater, policy=policy,
              evaluator=make_evaluator(domain, cfg.eval.episodes, cfg.eval.seed, cfg.device),
              settings=loop_settings(cfg), run_dir=setup.run_dir, log=MetricLog(setup.logger),
              config=setup.config, on_evaluation=evaluation_hooks(domain, setup.logger, measure))

    def finish() -> dict[str, Any]:
        extra = {}
        if cfg.world == "human":  # her world too: what she expects to see
            extra = believed_world_results(run, domain, cfg.eval.episodes, cfg.eval.seed, setup.run_dir,
                                           cfg.device)
        if her is None:
            return finish_run(run, setup, cfg, extra)
        extra["measured_with"] = her.name
        return finish_run(run, setup, cfg, extra, measure)

    return BuiltRun(run, setup, SAC_RESUME_KEYS, finish)


def train(run: Run) -> None:
    """The loop, to the frame budget (a resumed run continues where it stopped)."""
    bar = run.progress_bar()
    for batch in run.batches():
        metrics = run.absorb(batch)  # count the frames; into the buffer
        metrics.update(run.update(run.updates_due(batch)))  # SAC updates on sampled batches
        run.record(metrics)  # log; evaluate when due
        if run.checkpoint_due():
            run.save()
        run.show(bar, batch)
    bar.close()


def train_sac(cfg: DictConfig) -> dict[str, Any]:
    """Builds, resumes if asked, trains and writes the run's outputs; returns eval.json's content."""
    return build(cfg).train_and_finish(train)


@hydra.main(config_path="../configs", config_name="sac", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_cli(train_sac, cfg, lambda r: (
        f"sac {r['domain']} seed {r['seed']}: return {r['return_mean']:.1f} +- "
        f"{r['return_std']:.1f}, success {r['success_rate']:.0%}, "
        f"{'crash' if r['domain'] == 'highway' else 'pit'} {r['failure_rate']:.0%}"))


if __name__ == "__main__":
    cli_main(main)
