"""DRLHP (Christiano et al. 2017): SAC on a reward learned from her preferences alone (no task reward).

    python recipes/drlhp.py domain=d1 seed=0
    python recipes/drlhp.py domain=d3 preferences.members=5 human=unbiased

The same parts as EPS (``recipes/eps_sac.py``) put together differently: the reward ``r^`` is
fitted with the Bradley-Terry model ``S^ = sum_t r^(s_t, a_t)`` (no dynamics model: her biases
are not read through ``T^_A``) by an ensemble (``preferences.members``, default 3) whose
disagreement picks the queries, and SAC learns on ``lam * r^_norm`` only (``task_weight=0``),
so it follows her (biased) taste fully. Order below: env, SAC, the reward ensemble and its
Bradley-Terry model, the buffer with the reshaped reward, the preference learner's stages,
the collector, the loop.
"""

from __future__ import annotations

from typing import Any

import hydra
from omegaconf import DictConfig

from eps_torchrl.evaluation.measures import her_measures
from eps_torchrl.preferences import (
    BradleyTerryModel,
    PreferenceLearner,
    QuerySchedule,
    RewardFitter,
    SegmentSampler,
    make_selector,
)
from eps_torchrl.training.config import ConfigError, PreferenceRecipeConfig, register_schema, resolved_bound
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
from eps_torchrl.utils.cpu import resolve_bf16, warn_if_bf16_is_slow

register_schema()


def build(cfg: DictConfig) -> BuiltRun:
    """Every part of one run, untrained; :func:`train` runs the loop, ``finish`` writes the outputs."""
    setup = prepare_run(cfg, PreferenceRecipeConfig)  # checks, seeds, logger, the checkpoint to resume
    domain, p = setup.domain, cfg.preferences
    if cfg.oracle or p.model != "bradley_terry":
        raise ConfigError(f"oracle={cfg.oracle}, preferences.model={p.model!r} is not allowed for DRLHP (it "
                          "learns a Bradley-Terry reward); allowed: oracle=false, "
                          "preferences.model=bradley_terry "
                          "(recipes/eps_sac.py runs the others)")
    human = human_settings(cfg)

    # The env and SAC, as in every recipe.
    env = domain.make_env(cfg.collect.num_envs, cfg.seed, exploring_starts=cfg.collect.exploring_starts,
                          device=cfg.device)
    updater = make_sac_updater(env, **sac_settings(cfg))
    policy = updater.loss.actor_network

    # Her, as the measures see her; the reward ensemble r^ and its Bradley-Terry model.
    her = domain.human(human["measured_kind"], cfg.seed, belief=human["belief"], **human["settings"])
    # What she makes of episodes, at every evaluation and the last: her S_H (explicability), and
    # the win rate against compare.sac_run's episodes where one is given.
    measure = her_measures(her, cfg.compare.sac_run, cfg.compare.expected_run)
    fit_bf16 = resolve_bf16(p.bf16)
    warn_if_bf16_is_slow(fit_bf16)
    _, reward = domain.make_learners("bradley_terry", p.members)
    model = BradleyTerryModel(reward.to(cfg.device))

    # The replay buffer, its sampled reward lam * r^_norm (task_weight=0: no r_A).
    shaping = make_reshaped_reward(model.surrogate(p.pessimism), cfg.lam, task_weight=cfg.task_weight,
                                   bound=resolved_bound(cfg, domain), bound_steps=p.bound_steps,
                                   normalizer=p.normalizer, normalizer_steps=p.normalizer_steps).to(cfg.device)
    buffer = make_replay_buffer(cfg.sac.buffer_size, cfg.sac.batch_size, cfg.device, transform=shaping)

    # The preference learner: segments, the ensemble's disagreement, who answers, the fitter.
    labeler = make_labeler(domain, human["kind"], cfg.seed, setup.run_dir, belief=human["belief"],
                           web=human["web"], domain_spec=human["domain_spec"], **human["settings"])
    learner = PreferenceLearner(
        buffer, shaping, labeler, model,
        sampler=SegmentSampler(buffer, p.segment_length, recent_frames=p.recent_frames),
        selector=make_selector(p.selector, model.pair_logits, seed=cfg.seed),
        fitter=RewardFitter(epochs=p.reward_epochs, lr=p.reward_lr, bf16=fit_bf16),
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

    return BuiltRun(run, setup, PREFERENCE_RESUME_KEYS, finish, close=getattr(labeler, "close", lambda: None))


def train(run: Run) -> None:
    """The loop, to the frame budget (a resumed run continues where it stopped)."""
    bar = run.progress_bar()
    for batch in run.batches():
        metrics = run.absorb(batch)  # count the frames; into the buffer (r^ stored per transition)
        metrics.update(run.preferences.step(batch, run.frames))  # query, label, refit r^
        metrics.update(run.update(run.updates_due(batch)))  # SAC on lam * r^_norm
        run.record(metrics)
        if run.checkpoint_due():
            run.save()
        run.show(bar, batch)
    bar.close()


def train_drlhp(cfg: DictConfig) -> dict[str, Any]:
    """Builds, resumes if asked, trains and writes the run's outputs; returns eval.json's content."""
    return build(cfg).train_and_finish(train)


@hydra.main(config_path="../configs", config_name="drlhp", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_cli(train_drlhp, cfg, summary_line)


if __name__ == "__main__":
    cli_main(main)
