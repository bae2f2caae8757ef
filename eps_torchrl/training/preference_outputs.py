"""What the preference recipes (EPS, DRLHP) read from their config and add to eval.json."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from eps_torchrl.envs.domain import Domain
from eps_torchrl.evaluation.rollouts import finished_return
from eps_torchrl.preferences.learner import PreferenceLearner
from eps_torchrl.training.factories import WEB_KINDS
from eps_torchrl.transforms import DualLambda, LambdaSchedule

HELD_OUT_FINAL = 1000  # fresh pairs eval.json's preference accuracy is measured on

# Monte-Carlo draws of the oracle's u_H per transition. It is computed once, when the transition
# enters the buffer (not on every sample), so many draws cost little and leave little noise in r~.
ORACLE_DRAWS = 1024

# What a resumed run must share with its checkpoint. The labelling service's address and
# token (human.web) may change between sittings; who labels may not.
PREFERENCE_RESUME_KEYS = ("method", "domain", "seed", "lam", "lam_schedule", "lam_warmup", "lam_warmup_shape",
                          "lam_budget", "lam_hold_evals", "lam_hold_success", "task_weight", "oracle", "sac",
                          "collect",
                          "preferences", "human.kind", "human.beta", "human.mistake_rate", "human.equal_margin",
                          "human.skip_threshold", "human.myopic_discount", "human.deterministic",
                          "human.belief", "human.web.db")


def belief_of(cfg: DictConfig) -> Any:
    """``human.belief`` as plain data (a mapping or a path), or None for the domain's shipped one."""
    belief = cfg.human.get("belief")
    return OmegaConf.to_container(belief, resolve=True) if isinstance(belief, DictConfig) else belief


def human_settings(cfg: DictConfig) -> dict[str, Any]:
    """``cfg.human`` as plain values: who labels (``kind``), the synthetic human the measures use
    (``measured_kind``: the labeler's kind, or ``default`` when people label), her ``belief``, her
    labeler ``settings``, the labelling service's ``web`` settings and the ``domain_spec``."""
    human = cfg.human
    return {
        "kind": human.kind,
        "measured_kind": "default" if human.kind in WEB_KINDS else human.kind,
        "belief": belief_of(cfg),
        "settings": {k: v for k, v in human.items() if k not in ("kind", "web", "belief")},
        "web": OmegaConf.to_container(human.web, resolve=True),
        "domain_spec": OmegaConf.to_container(cfg.domain, resolve=True),
    }


def lambda_schedule(cfg: DictConfig) -> LambdaSchedule | DualLambda:
    """The run's lambda over training: ``cfg.lam_schedule``'s, with ``auto``'s reference return
    read from ``compare.sac_run``'s ``eval.json`` (the config checks have made sure it is there)."""
    if cfg.lam_schedule != "auto":
        return LambdaSchedule(cfg.lam, cfg.lam_schedule, cfg.lam_warmup, cfg.lam_warmup_shape)
    return DualLambda(cfg.lam, cfg.lam_budget, finished_return(cfg.compare.sac_run),
                      hold_evals=cfg.lam_hold_evals, hold_success=cfg.lam_hold_success)


def held_out_labelers(domain: Domain, cfg: DictConfig) -> Callable[[int], Any] | None:
    """A maker of fresh copies of her for held-out answers, ``offset -> labeler`` (seeded
    ``seed + 10_000 + offset``), or None when people label (there is no held-out oracle for people)."""
    if cfg.human.kind in WEB_KINDS:
        return None
    human, base = human_settings(cfg), cfg.seed + 10_000
    return lambda offset: domain.labeler(human["measured_kind"], base + offset, belief=human["belief"],
                                         **human["settings"])


def preference_results(learner: PreferenceLearner, domain: Domain, her: Any, cfg: DictConfig,
                       run_dir: Path) -> dict[str, Any]:
    """Saves the answers; measures the model on 1,000 fresh pairs answered by a fresh copy of her."""
    shaping = learner.shaping
    extra: dict[str, Any] = {"lam": cfg.lam, "lam_schedule": cfg.lam_schedule, "human": cfg.human.kind,
                             "oracle": cfg.oracle,
                             "bound": shaping.bound, "queries": len(learner.dataset),
                             "preference_accuracy": None, "preference_accuracy_her_scores": None,
                             "measured_with": her.name,
                             "preferences_bf16": bool(getattr(learner.fitter, "bf16", False))}
    if cfg.lam_schedule == "warmup":
        extra.update(lam_warmup=cfg.lam_warmup, lam_warmup_shape=cfg.lam_warmup_shape)
    if isinstance(learner.lam_schedule, DualLambda):  # where the dual variable ended, and what held it
        dual = learner.lam_schedule
        extra.update(lam_final=dual.lam, lam_budget=dual.budget, lam_reference_return=dual.reference,
                     lam_target_return=dual.target, lam_hold_evals=dual.hold_evals,
                     lam_hold_success=dual.hold_success, lam_held_to_the_end=not dual.learned)
    if shaping.bound != "none":
        extra["bound_steps"] = shaping.bound_steps
    if len(learner.dataset):
        learner.dataset.save(run_dir / "preferences.npz")
    fresh = held_out_labelers(domain, cfg)
    if fresh is not None:
        extra.update(learner.held_out_accuracy(fresh(0), HELD_OUT_FINAL))
    return extra


def summary_line(result: dict[str, Any]) -> str:
    """The one line a preference recipe prints at the end."""
    accuracy = result["preference_accuracy"]
    accuracy = "n/a" if accuracy is None else f"{accuracy:.1%}"
    return (f"{result['method']} {result['domain']} lam {result['lam']} seed {result['seed']}: "
            f"return {result['return_mean']:.1f}, success {result['success_rate']:.0%}, "
            f"explicability {result['explicability']:.1f}, preference accuracy {accuracy}")
