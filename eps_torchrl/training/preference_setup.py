"""The parts a preference recipe (EPS, DRLHP) adds to SAC, built once from the config."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.data import TensorDictReplayBuffer

from eps_torchrl.envs.highway.domain import DrivingDomain
from eps_torchrl.envs.layout import Layout
from eps_torchrl.humans import SyntheticHuman, make_human
from eps_torchrl.humans.scoring import ScoringLabeler
from eps_torchrl.modules import GaussianDynamics, SurrogateReward
from eps_torchrl.preferences import make_selector, sample_pairs
from eps_torchrl.preferences.models import her_scores_accuracy, preference_accuracy
from eps_torchrl.training.config import resolved_bound
from eps_torchrl.training.preference_hook import Labeler, PreferenceLearningHook, PreferenceSchedule
from eps_torchrl.training.run import make_replay_buffer
from eps_torchrl.transforms import AffineRewardNormalizer, ReshapedReward, ensemble_mean
from eps_torchrl.utils.cpu import resolve_bf16, warn_if_bf16_is_slow

if TYPE_CHECKING:  # the raters import the driving features only when driving
    from eps_torchrl.humans.raters import RaterPanel


@dataclass
class PreferenceParts:
    """Who answers, the human the measures use, the learners, the reshaping buffer and the hook.

    ``human`` is the synthetic human of the measures (explicability, held-out accuracy): the
    labeler itself when she is synthetic, the domain's default human when people label.
    """

    labeler: Labeler
    human: ScoringLabeler  # a SyntheticHuman, or the typical rater when driving
    dynamics: GaussianDynamics | None
    reward: SurrogateReward | None
    shaping: ReshapedReward
    buffer: TensorDictReplayBuffer
    hook: PreferenceLearningHook

    def close(self) -> None:
        """Stops a labelling service the run started (nothing to do for synthetic humans)."""
        close = getattr(self.labeler, "close", None)
        if close is not None:
            close()


WEB_KINDS = ("web", "web_async")
# Monte-Carlo draws of the oracle's u_H per transition. It is computed once, when the transition
# enters the buffer (not on every sample), so 1,024 draws cost about 6 s a 30,000-frame run; 16
# draws left a std of about 12 * lambda in r~ at steps that may end in the pit or goal.
ORACLE_DRAWS = 1024


def labeler_settings(cfg: DictConfig) -> dict[str, Any]:
    return {k: v for k, v in cfg.human.items() if k not in ("kind", "web", "belief")}


def belief_of(cfg: DictConfig) -> Any:
    """``human.belief`` as plain data (a mapping or a path), or None for the domain's shipped one."""
    belief = cfg.human.get("belief")
    return OmegaConf.to_container(belief, resolve=True) if isinstance(belief, DictConfig) else belief


def measuring_kind(cfg: DictConfig) -> str:
    """The synthetic human the measures use: the labeler's kind, or ``default`` for people."""
    return "default" if cfg.human.kind in WEB_KINDS else cfg.human.kind


def make_labeler(cfg: DictConfig, layout: Layout, human: SyntheticHuman) -> Labeler:
    """``human`` itself, or (``human=web``/``web_async``) the people behind a started service."""
    if cfg.human.kind not in WEB_KINDS:
        return human
    from eps_torchrl.labelling import domain_png, navigation_clips, start_web_labeler

    web, run_dir = cfg.human.web, Path(cfg.run_dir)
    return start_web_labeler(
        web.db or run_dir / "labels.sqlite", domain_png(layout),
        lambda pairs: navigation_clips(pairs, layout.size), wait=cfg.human.kind == "web",
        timeout_s=web.timeout_s, host=web.host, port=web.port, token=web.token,
        answers_per_pair=web.answers_per_pair,
        domain=OmegaConf.to_container(cfg.domain, resolve=True), info_path=run_dir / "labelling.json")


def driving_panel(cfg: DictConfig, domain: DrivingDomain, seed_offset: int = 0) -> RaterPanel:
    """The training rater panel (dry-road belief; ``human=unbiased``: they know the road)."""
    from eps_torchrl.humans.raters import RaterPanel, training_and_test_panels

    belief = "true" if cfg.human.kind == "unbiased" else "dry"
    train, _ = training_and_test_panels(domain.train_raters, domain.test_raters, domain.raters_seed, belief)
    return RaterPanel(train, horizon=domain.horizon, seed=cfg.seed + seed_offset)


def _learners(cfg: DictConfig,
              layout: Layout | DrivingDomain) -> tuple[GaussianDynamics | None, SurrogateReward]:
    """``T^_A`` (expectation model only) and ``u^_H`` sized for the domain.

    Navigation: positions in ``[0, size]``, censored by the walls. Driving: the flat
    kinematics (already in ``[-1, 1]``) and the one-hot meta-action; ``T^_A`` models the ego's
    next speed, the part of the state the raters' belief is about.
    """
    p = cfg.preferences
    if isinstance(layout, DrivingDomain):
        obs_dim, act_dim, obs_range = 5 * 5, 5, (-1.0, 1.0)
        dyn_kwargs = {"target": ("next", "speed"), "base": "speed", "target_dim": 1,
                      "target_range": (0.0, 40.0)}
    else:
        obs_dim, act_dim, obs_range = 2, 2, (0.0, float(layout.size))
        dyn_kwargs = {"walls": layout.wall_mask()}
    dynamics = None
    if p.model == "expectation":
        dynamics = GaussianDynamics(obs_dim, act_dim, obs_range=obs_range, **dyn_kwargs)
    return dynamics, SurrogateReward(obs_dim, act_dim, members=p.members, obs_range=obs_range)


def build_preference_parts(cfg: DictConfig, layout: Layout | DrivingDomain,
                           task_weight: float) -> PreferenceParts:
    """Human, ``T^_A`` (expectation model only), ``u^_H`` (or the oracle), shaping buffer, hook.

    ``task_weight`` is 1 for EPS (``r_A + lam u``) and 0 for DRLHP (``lam u`` alone). Driving:
    the training panel answers; the measures use its typical rater.
    """
    p = cfg.preferences
    if isinstance(layout, DrivingDomain):
        from eps_torchrl.humans.raters import SyntheticRater, typical_rater

        panel = driving_panel(cfg, layout)
        belief = "true" if cfg.human.kind == "unbiased" else "dry"
        human = SyntheticRater(typical_rater([r.profile for r in panel.raters], belief), horizon=layout.horizon)
    else:
        human = make_human(layout, measuring_kind(cfg), seed=cfg.seed, belief=belief_of(cfg),
                           **labeler_settings(cfg))
    dynamics = reward = None
    if cfg.oracle:  # the exact u_H: nothing to learn; computed once per transition, so many draws
        surrogate = lambda obs, act: human.oracle_surrogate(obs, act, samples=ORACLE_DRAWS)  # noqa: E731
    else:
        dynamics, reward = _learners(cfg, layout)
        surrogate = ensemble_mean(reward, pessimism=p.pessimism)
    shaping = ReshapedReward(surrogate, lam=cfg.lam, task_weight=task_weight, bound=resolved_bound(cfg),
                             bound_steps=p.bound_steps,
                             normalizer=AffineRewardNormalizer(p.normalizer, p.normalizer_steps))
    buffer = make_replay_buffer(cfg, transform=shaping)  # u stored on insert, r~ made at every sample
    schedule = PreferenceSchedule(
        segment_length=p.segment_length, queries=p.queries, pairs_per_query=p.pairs_per_query,
        candidates=p.candidates, query_every=p.query_every, start_after=p.start_after,
        dynamics_steps=p.dynamics_steps, reward_epochs=p.reward_epochs, reward_lr=p.reward_lr,
        normalizer_samples=p.normalizer_samples, model=p.model, recent_frames=p.recent_frames,
        fit_bf16=resolve_bf16(p.bf16),
    )
    warn_if_bf16_is_slow(schedule.fit_bf16)
    if isinstance(layout, DrivingDomain):
        labeler = panel
    else:
        labeler = make_labeler(cfg, layout, human) if not cfg.oracle else human
    hook = PreferenceLearningHook(buffer, shaping, labeler, schedule, dynamics, reward)
    hook.selector = make_selector(p.selector, hook.logits, seed=cfg.seed)
    return PreferenceParts(labeler, human, dynamics, reward, shaping, buffer, hook)


def preference_results(parts: PreferenceParts, cfg: DictConfig, layout: Layout | DrivingDomain,
                       run_dir: Path) -> dict[str, Any]:
    """Saves the answers and measures the model on 1,000 fresh pairs and a fresh copy of her."""
    hook = parts.hook
    extra: dict[str, Any] = {"lam": cfg.lam, "human": cfg.human.kind, "oracle": cfg.oracle,
                             "bound": parts.shaping.bound, "queries": len(hook.dataset),
                             "preference_accuracy": None, "preference_accuracy_her_scores": None,
                             "measured_with": parts.human.name,
                             "preferences_bf16": hook.schedule.fit_bf16}
    if parts.shaping.bound != "none":
        extra["bound_steps"] = parts.shaping.bound_steps
    if len(hook.dataset):
        hook.dataset.save(run_dir / "preferences.npz")
    if parts.reward is not None and len(hook.dataset) and cfg.human.kind not in WEB_KINDS:
        # Held-out answers need a synthetic human; for people there is no held-out oracle.
        held_out = sample_pairs(hook.segments, 1000)
        if isinstance(layout, DrivingDomain):  # the same panel, answering afresh
            her = driving_panel(cfg, layout, seed_offset=10_000)
        else:
            her = make_human(layout, measuring_kind(cfg), seed=cfg.seed + 10_000, belief=belief_of(cfg),
                             **labeler_settings(cfg))
        answers = her.label(held_out)
        keep = ~answers["skipped"]
        with torch.no_grad():
            extra["preference_accuracy"] = preference_accuracy(hook.logits(held_out[keep]),
                                                               answers["label"][keep])
        extra["preference_accuracy_her_scores"] = her_scores_accuracy(answers[keep])
    return extra


# What a resumed run must share with its checkpoint. The labelling service's address and
# token (human.web) may change between sittings; who labels may not.
PREFERENCE_RESUME_KEYS = ("method", "domain", "seed", "lam", "oracle", "sac", "collect", "preferences",
                          "human.kind", "human.beta", "human.mistake_rate", "human.equal_margin",
                          "human.skip_threshold", "human.myopic_discount", "human.deterministic",
                          "human.belief", "human.web.db")
