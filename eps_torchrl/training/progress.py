"""What every evaluation measures besides return and success, so a run's curves tell its story.

Each measure is a hook ``(episodes, frames) -> metrics`` that ``Run.on_evaluation`` calls at
every evaluation. Its metrics join the learning curve (``learning_curve.json``) and the
logger's ``eval/`` charts, whose x-axis is env frames. ``Run`` calls the hooks under a forked
random state (``eps_torchrl.utils.rng.untouched_rng``), so measuring never changes what a run trains.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from tensordict import TensorDictBase
from torchrl.record.loggers import Logger

from eps_torchrl.envs.domain import Domain
from eps_torchrl.evaluation.rollouts import episode_metrics
from eps_torchrl.preferences.learner import PreferenceLearner
from eps_torchrl.training.loop import EvaluationHook
from eps_torchrl.training.media import EvaluationFigure

# Fresh pairs the model's held-out accuracy is measured on at each evaluation (eval.json's uses
# 1,000). Fewer than at the end: it runs at every evaluation.
HELD_OUT_PROGRESS = 256


def episode_hook(measure: Callable[[TensorDictBase], dict[str, float]]) -> EvaluationHook:
    """A measure of the evaluation episodes alone (explicability, win rate) as a hook."""
    return lambda episodes, frames: measure(episodes)


class PreferenceProgress:
    """The preference learner's state at an evaluation: ``lam``, answers so far (and skipped),
    the normaliser's statistics (``u^_H``'s mean and std, mapped onto the task reward's), and the
    model's held-out accuracy.

    Args:
        learner: the run's preference learner.
        held_out_labelers: ``offset -> labeler``, a fresh copy of her for held-out answers (each
            evaluation's is ``held_out_labelers(frames)``), or None where there is none (people
            label: no held-out oracle).
        pairs: held-out pairs per evaluation.
    """

    def __init__(self, learner: PreferenceLearner, held_out_labelers: Callable[[int], Any] | None,
                 pairs: int = HELD_OUT_PROGRESS) -> None:
        self.learner, self.held_out_labelers, self.pairs = learner, held_out_labelers, pairs

    def __call__(self, episodes: TensorDictBase, frames: int) -> dict[str, float]:
        learner, norm = self.learner, self.learner.shaping.normalizer
        out: dict[str, float] = {
            "lam": learner.shaping.lam, "answers": float(len(learner.dataset)),
            "answers_skipped": float(learner.dataset.skipped.sum()), "asked": float(learner.asked),
            "u_mean": norm.u_mean.item(), "u_std": norm.u_std.item(),
            "task_reward_mean": norm.r_mean.item(), "task_reward_std": norm.r_std.item(),
        }
        if self.held_out_labelers is not None:  # None before the first fit, and then left out
            found = learner.held_out_accuracy(self.held_out_labelers(frames), self.pairs)
            out.update({k: v for k, v in found.items() if v is not None})
        return out


def evaluation_hooks(domain: Domain, logger: Logger | None,
                     measure: Callable[[TensorDictBase], dict[str, float]] | None = None,
                     learner: PreferenceLearner | None = None,
                     held_out_labelers: Callable[[int], Any] | None = None) -> list[EvaluationHook]:
    """A recipe's ``Run.on_evaluation``: the domain's measures and ``measure`` of the episodes,
    a dual lambda's step on the episodes' return (``lam_schedule=auto``), the learner's
    :class:`PreferenceProgress` (preference recipes) and, for W&B, the path figure."""
    def episodes_measured(episodes: TensorDictBase) -> dict[str, float]:
        return {**domain.episode_measures(episodes), **(measure(episodes) if measure is not None else {})}

    hooks = [episode_hook(episodes_measured)]
    if learner is not None and hasattr(learner.lam_schedule, "observe"):  # a dual lambda: one step
        def dual_step(episodes: TensorDictBase, frames: int) -> dict[str, float]:
            found = episode_metrics(episodes, domain.failure_key)
            return learner.lam_schedule.observe(found["return_mean"], found["success_rate"])

        hooks.append(dual_step)
    if learner is not None:
        hooks.append(PreferenceProgress(learner, held_out_labelers))
    hooks.append(EvaluationFigure(domain.evaluation_figure, logger, domain.name.upper()))
    return hooks
