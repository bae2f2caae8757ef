"""The factories the recipes share: TorchRL parts built from plain arguments (no config objects).

Each one is a few lines over TorchRL or this package, so a script of your own can call them,
or copy the body and change it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, OneHot, TensorDictReplayBuffer
from torchrl.envs import EnvBase, Transform

from eps_torchrl.envs.domain import Domain
from eps_torchrl.modules.ranges import observation_range
from eps_torchrl.training.sac_update import SACUpdater, make_discrete_sac_loss, make_sac_loss
from eps_torchrl.training.stacked_sac import FusedSACUpdater
from eps_torchrl.transforms import AffineRewardNormalizer, ReshapedReward
from eps_torchrl.utils.cpu import warn_if_bf16_is_slow

UPDATERS = ("torchrl", "stacked")


def make_sac_updater(env: EnvBase, *, updater: str = "stacked", hidden: tuple[int, ...] = (256, 256),
                     gamma: float = 0.99, tau: float = 0.005, lr: float = 3e-4, alpha_init: float = 1.0,
                     target_entropy: float | str = "auto", target_entropy_weight: float = 0.3,
                     compile: str | None = None, bf16: bool = False,
                     device: str = "cpu") -> SACUpdater | FusedSACUpdater:
    """TorchRL's ``SACLoss`` (``DiscreteSACLoss`` for one-hot actions: TanhNormal or categorical
    actor, twin Q, learned alpha) with Adam and soft target updates, sized from ``env``'s specs.

    ``updater="stacked"`` wraps it in :class:`FusedSACUpdater` (the same losses as one batched
    step with fused Adam, cheaper); ``"torchrl"`` steps TorchRL's loss as it is. The acting
    policy is ``.loss.actor_network``: TorchRL's step updates it in place; the stacked step
    updates its own batched copy and writes it back on ``sync()`` (``Run.update`` calls it after
    each round of updates; a loop of your own must too).
    """
    if updater not in UPDATERS:
        raise ValueError(f"updater={updater!r} is not allowed; allowed: {list(UPDATERS)}")
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.action_spec_unbatched
    if isinstance(action_spec, OneHot):
        if updater == "stacked":
            raise ValueError("updater='stacked' is not allowed for one-hot actions (DiscreteSACLoss does not "
                             "stack); allowed: 'torchrl'")
        loss = make_discrete_sac_loss(obs_dim=obs_dim, action_spec=action_spec, hidden=tuple(hidden),
                                      gamma=gamma,
                                      alpha_init=alpha_init, target_entropy=target_entropy,
                                      target_entropy_weight=target_entropy_weight, device=device)
        return SACUpdater(loss, lr=lr, tau=tau, compile=compile)
    loss = make_sac_loss(obs_dim=obs_dim, action_spec=action_spec, hidden=tuple(hidden), gamma=gamma,
                         alpha_init=alpha_init, target_entropy=target_entropy, obs_range=observation_range(env),
                         device=device)
    step = SACUpdater(loss, lr=lr, tau=tau, compile=compile)
    if updater == "torchrl":
        return step
    warn_if_bf16_is_slow(bf16)
    return FusedSACUpdater(step, bf16=bf16)


def make_collector(env: EnvBase, policy: TensorDictModuleBase, frames_per_batch: int,
                   init_random_frames: int = 0, device: str = "cpu") -> Collector:
    """A single-process collector over the batched env, unbounded: the loop stops at its budget.

    Unbounded (``total_frames=-1``) because a bounded collector closes its env as it hands out
    the last batch, before the run's final checkpoint: a stateful env (the driving scenes)
    would lose the state that checkpoint must hold.
    """
    return Collector(env, policy, frames_per_batch=frames_per_batch, total_frames=-1,
                     init_random_frames=init_random_frames, device=device,
                     auto_register_policy_transforms=False)


def make_replay_buffer(size: int, batch_size: int, device: str = "cpu",
                       transform: Transform | None = None) -> TensorDictReplayBuffer:
    """Uniform replay over ``[time, env]`` storage (``ndim=2`` keeps trajectories sliceable for
    the preference queries' segments)."""
    return TensorDictReplayBuffer(storage=LazyTensorStorage(size, ndim=2, device=device),
                                  batch_size=batch_size, transform=transform, prefetch=None)


def make_reshaped_reward(surrogate: TensorDictModuleBase, lam: float, task_weight: float = 1.0,
                         bound: str = "none", bound_steps: str = "nonterminal", normalizer: str = "shift",
                         normalizer_steps: str = "nonterminal") -> ReshapedReward:
    """``r~ = task_weight * r_A + lam * u_norm`` as a replay-buffer transform (``u`` stored on insert)."""
    return ReshapedReward(surrogate, lam=lam, task_weight=task_weight, bound=bound, bound_steps=bound_steps,
                          normalizer=AffineRewardNormalizer(normalizer, normalizer_steps))


WEB_KINDS = ("web", "web_async")


def make_labeler(domain: Domain, kind: str, seed: int, run_dir: str | Path, belief: Any = None,
                 web: dict[str, Any] | None = None, domain_spec: dict[str, Any] | None = None,
                 **settings: Any) -> Any:
    """Who answers the queries: the domain's synthetic labeler, or (``kind="web"`` / ``"web_async"``)
    the people behind a labelling service started here (``web``: host, port, token, timeout_s,
    db, answers_per_pair; ``domain_spec`` is recorded in the label database)."""
    if kind not in WEB_KINDS:
        return domain.labeler(kind, seed, belief=belief, **settings)
    if "people" in domain.unsupported:
        raise ValueError(f"human={kind!r} is not allowed for domain={domain.name} "
                         f"({domain.unsupported['people']})")
    from eps_torchrl.labelling import start_web_labeler

    web, run_dir = dict(web or {}), Path(run_dir)
    background, clips = domain.web_clips()
    return start_web_labeler(
        web.get("db") or run_dir / "labels.sqlite", background, clips, wait=kind == "web",
        timeout_s=web.get("timeout_s", 600.0), host=web.get("host", "127.0.0.1"), port=web.get("port", 8765),
        token=web.get("token"), answers_per_pair=web.get("answers_per_pair", 1), domain=domain_spec,
        info_path=run_dir / "labelling.json")
