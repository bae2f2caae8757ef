"""One preference-learning run (EPS or DRLHP): SAC on a reshaped reward whose ``u^_H`` is learned
from a labeler's answers through the preference hook. The recipes differ only in the config
(preference model, ensemble, selector) and in ``task_weight`` (1: ``r_A + lam u``; 0: ``lam u``).
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from eps_torchrl.evaluation.measures import comparisons, explicability
from eps_torchrl.training.loop import OffPolicyTrainer
from eps_torchrl.training.preference_setup import (
    PREFERENCE_RESUME_KEYS,
    build_preference_parts,
    preference_results,
)
from eps_torchrl.training.run import (
    BuiltRun,
    eval_env_factory,
    finish_run,
    loop_settings,
    make_collector,
    make_sac,
    make_training_env,
    prepare_run,
)


def build_preference_run(cfg: DictConfig, task_weight: float) -> BuiltRun:
    """Builds the parts and the trainer of one run, untrained (``.run()`` trains and finishes)."""
    setup = prepare_run(cfg)
    layout = setup.layout
    env = make_training_env(cfg, layout)  # batched, exploring starts
    updater = make_sac(cfg, env)  # SACLoss (TanhNormal actor, twin Q, learned alpha) + Adam
    parts = build_preference_parts(cfg, layout, task_weight)  # labeler, learners, shaping, hook

    policy = updater.loss.actor_network
    trainer = OffPolicyTrainer(
        collector=make_collector(env, policy, cfg), buffer=parts.buffer, updater=updater,
        policy=policy, settings=loop_settings(cfg), run_dir=setup.run_dir, logger=setup.logger,
        eval_env_fn=eval_env_factory(cfg, layout),
        hooks=[parts.hook], config=setup.config,
    )

    def finish() -> dict[str, Any]:
        extra = preference_results(parts, cfg, layout, setup.run_dir)
        return finish_run(trainer, setup, cfg, extra, measure=lambda episodes: {
            **explicability(parts.human, episodes),
            **comparisons(parts.human, episodes, cfg.compare.sac_run, cfg.compare.expected_run)})

    # close stops the labelling service of human=web
    return BuiltRun(trainer, setup, PREFERENCE_RESUME_KEYS, finish, close=parts.close)


def train_with_preferences(cfg: DictConfig, task_weight: float) -> dict[str, Any]:
    """Builds the parts, trains (or resumes) and writes the run's outputs; returns eval.json."""
    return build_preference_run(cfg, task_weight).run()


def summary_line(result: dict[str, Any]) -> str:
    """The one line a preference recipe prints at the end."""
    accuracy = result["preference_accuracy"]
    accuracy = "n/a" if accuracy is None else f"{accuracy:.1%}"
    return (f"{result['method']} {result['domain']} lam {result['lam']} seed {result['seed']}: "
            f"return {result['return_mean']:.1f}, success {result['success_rate']:.0%}, "
            f"explicability {result['explicability']:.1f}, preference accuracy {accuracy}")
