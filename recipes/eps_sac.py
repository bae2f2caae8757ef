"""Explicable Policy Search (Algorithm 1): SAC on r~ = r_A + lam * u^_H, u^_H learned from her answers.

    python recipes/eps_sac.py domain=d1 lam=1.0 seed=0 logger=wandb run_dir=runs/eps_d1
    python recipes/eps_sac.py domain=d1 oracle=true        # exact u_H (the bound for learned EPS)
    python recipes/eps_sac.py domain=d3 human=unbiased     # T_H = T_A: should recover SAC
    python recipes/eps_sac.py domain=d1 human=web          # people label in a browser

The parts, in the order they are built below: the batched env; SAC (TorchRL's SACLoss, Adam,
soft target updates); the learners (``T^_A``, the agent's own dynamics, and ``u^_H``) inside
the expectation preference model; the replay buffer with the ``ReshapedReward`` transform
(``u`` stored with each transition on insert, ``r~`` made at every sample); the preference
learner's stages (segment sampler, selector, labeler, model, fitter); the collector; then
the loop: collect -> store -> (fit T^_A; query, label, refit u^_H) -> SAC update -> evaluate,
log -> checkpoint. eval.json holds the return, success, explicability (her ``S_H`` of the
evaluation episodes) and the model's held-out preference accuracy.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import hydra
from omegaconf import DictConfig

from eps_torchrl.evaluation.measures import her_measures
from eps_torchrl.preferences import (
    PreferenceLearner,
    QuerySchedule,
    RewardFitter,
    SegmentSampler,
    make_preference_model,
    make_selector,
)
from eps_torchrl.training.config import PreferenceRecipeConfig, register_schema, resolved_bound
from eps_torchrl.training.factories import (
    make_collector,
    make_labeler,
    make_replay_buffer,
    make_reshaped_reward,
    make_sac_updater,
)
from eps_torchrl.training.loop import MetricLog, Run
from eps_torchrl.training.media import QueryRoundTable
from eps_torchrl.training.preference_outputs import (
    ORACLE_DRAWS,
    PREFERENCE_RESUME_KEYS,
    held_out_labelers,
    human_settings,
    lambda_schedule,
    preference_results,
    summary_line,
)
from eps_torchrl.training.progress import evaluation_hooks
from eps_torchrl.training.run import (
    BuiltRun,
    cli_main,
    finish_run,
    loop_settings,
    make_evaluator,
    prepare_run,
    run_cli,
    sac_settings,
)
from eps_torchrl.transforms import as_surrogate
from eps_torchrl.utils.cpu import resolve_bf16, warn_if_bf16_is_slow

register_schema()


def build(cfg: DictConfig) -> BuiltRun:
    """Every part of one run, untrained; :func:`train` runs the loop, ``finish`` writes the outputs."""
    setup = prepare_run(cfg, PreferenceRecipeConfig)  # checks, seeds, logger, the checkpoint to resume
    domain, p = setup.domain, cfg.preferences
    human = human_settings(cfg)  # who she is: kind, belief, labeler settings (plain values)

    # The env: batched, exploring starts. SAC: TanhNormal actor, twin Q, learned alpha.
    env = domain.make_env(cfg.collect.num_envs, cfg.seed, exploring_starts=cfg.collect.exploring_starts,
                          device=cfg.device)
    updater = make_sac_updater(env, **sac_settings(cfg))
    policy = updater.loss.actor_network  # the acting policy: the loss's actor (the stacked step syncs it)

    # Her, as the measures see her; and u^_H: learned (the model owns T^_A and u^_H) or exact.
    her = domain.human(human["measured_kind"], cfg.seed, belief=human["belief"], **human["settings"])
    # What she makes of episodes, at every evaluation and the last: her S_H (explicability), and
    # the win rate against compare.sac_run's episodes where one is given.
    measure = her_measures(her, cfg.compare.sac_run, cfg.compare.expected_run)
    fit_bf16 = resolve_bf16(p.bf16)
    warn_if_bf16_is_slow(fit_bf16)
    if cfg.oracle:  # the exact u_H: nothing to learn; computed once per transition, so many draws
        model = None
        surrogate = as_surrogate(partial(her.oracle_surrogate, samples=ORACLE_DRAWS))
    else:
        dynamics, reward = domain.make_learners(p.model, p.members)
        reward, dynamics = reward.to(cfg.device), dynamics.to(cfg.device) if dynamics is not None else None
        model = make_preference_model(p.model, reward, dynamics, **(
            {"dynamics_steps": p.dynamics_steps, "bf16": fit_bf16} if p.model == "expectation" else {}))
        surrogate = model.surrogate(p.pessimism)

    # The replay buffer, its sampled reward reshaped: r~ = task_weight * r_A + lam * u_norm.
    shaping = make_reshaped_reward(surrogate, cfg.lam, task_weight=cfg.task_weight,
                                   bound=resolved_bound(cfg, domain), bound_steps=p.bound_steps,
                                   normalizer=p.normalizer, normalizer_steps=p.normalizer_steps).to(cfg.device)
    buffer = make_replay_buffer(cfg.sac.buffer_size, cfg.sac.batch_size, cfg.device, transform=shaping)

    # The preference learner's stages: segments from the buffer, a selector, who answers, a fitter.
    labeler = her if cfg.oracle else make_labeler(
        domain, human["kind"], cfg.seed, setup.run_dir, belief=human["belief"], web=human["web"],
        domain_spec=human["domain_spec"], **human["settings"])
    learner = PreferenceLearner(
        buffer, shaping, labeler, model,
        sampler=SegmentSampler(buffer, p.segment_length, recent_frames=p.recent_frames),
        selector=make_selector(p.selector, model.pair_logits, seed=cfg.seed) if model else None,
        fitter=RewardFitter(epochs=p.reward_epochs, lr=p.reward_lr, bf16=fit_bf16) if model else None,
        schedule=QuerySchedule(queries=p.queries, pairs_per_query=p.pairs_per_query, candidates=p.candidates,
                               query_every=p.query_every, start_after=p.start_after,
                               normalizer_samples=p.normalizer_samples),
        on_round=[QueryRoundTable(setup.logger, picture=domain.pair_picture)],  # a sample of each round, to W&B
        lam_schedule=lambda_schedule(cfg))  # lambda over training: constant, a warm-up, or held to a budget

    # The collector, and the run: what the loop steps and the checkpoint holds. Each evaluation
    # also measures her S_H, the learner's state (lam, answers, u^_H statistics, held-out
    # accuracy) and, with W&B, logs the path figure.
    collector = make_collector(env, policy, cfg.collect.frames_per_batch, cfg.collect.init_random_frames,
                               cfg.device)
    run = Run(collector=collector, buffer=buffer, updater=updater, policy=policy,
              evaluator=make_evaluator(domain, cfg.eval.episodes, cfg.eval.seed, cfg.device),
              settings=loop_settings(cfg), run_dir=setup.run_dir, log=MetricLog(setup.logger),
              preferences=learner, config=setup.config,
              on_evaluation=evaluation_hooks(domain, setup.logger, measure, learner,
                                             held_out_labelers(domain, cfg)))

    def finish() -> dict[str, Any]:
        extra = preference_results(learner, domain, her, cfg, setup.run_dir)
        return finish_run(run, setup, cfg, extra, measure=measure)

    close = getattr(labeler, "close", lambda: None)  # stops the labelling service of human=web
    return BuiltRun(run, setup, PREFERENCE_RESUME_KEYS, finish, close=close)


def train(run: Run) -> None:
    """The loop, to the frame budget (a resumed run continues where it stopped)."""
    bar = run.progress_bar()
    for batch in run.batches():
        metrics = run.absorb(batch)  # count the frames; into the buffer (u^_H stored per transition)
        metrics.update(run.preferences.step(batch, run.frames))  # fit T^_A; query, label, refit u^_H
        metrics.update(run.update(run.updates_due(batch)))  # SAC on r~, reshaped at every sample
        run.record(metrics)  # log; evaluate when due
        if run.checkpoint_due():
            run.save()
        run.show(bar, batch)
    bar.close()


def train_eps(cfg: DictConfig) -> dict[str, Any]:
    """Builds, resumes if asked, trains and writes the run's outputs; returns eval.json's content."""
    return build(cfg).train_and_finish(train)


@hydra.main(config_path="../configs", config_name="eps_sac", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_cli(train_eps, cfg, summary_line)


if __name__ == "__main__":
    cli_main(main)
