"""One SAC gradient step (TorchRL SACLoss or DiscreteSACLoss + Adam + SoftUpdate), optionally compiled."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torchrl.data import OneHot
from torchrl.objectives import DiscreteSACLoss, SACLoss, SoftUpdate

from eps_torchrl.modules.sac import (
    make_discrete_sac_actor,
    make_discrete_sac_qvalue,
    make_sac_actor,
    make_sac_qvalue,
)

METRIC_NAMES = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")


def make_sac_loss(
    obs_dim: int,
    action_spec,
    hidden: tuple[int, ...] = (256, 256),
    gamma: float = 0.99,
    alpha_init: float = 1.0,
    target_entropy: float | str = "auto",
    obs_range: tuple[float, float] | None = None,
    device: torch.device | str = "cpu",
) -> SACLoss:
    """SACLoss on a TanhNormal actor and twin critics, with learned alpha (target -|A| by default).
    ``obs_range`` (required) is the observation's ``(low, high)``, e.g. ``observation_range(env)``."""
    actor = make_sac_actor(obs_dim, action_spec, hidden, obs_range=obs_range, device=device)
    qvalue = make_sac_qvalue(obs_dim, action_spec.shape[-1], hidden, obs_range=obs_range,
                             device=device)
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2, loss_function="l2", alpha_init=alpha_init,
                   target_entropy=target_entropy, action_spec=action_spec, delay_qvalue=True)
    loss.make_value_estimator(gamma=gamma)
    return loss


def make_discrete_sac_loss(
    obs_dim: int,
    action_spec: OneHot,
    hidden: tuple[int, ...] = (256, 256),
    gamma: float = 0.99,
    alpha_init: float = 1.0,
    target_entropy: float | str = "auto",
    target_entropy_weight: float = 0.3,
    obs_range: tuple[float, float] = (-1.0, 1.0),
    device: torch.device | str = "cpu",
) -> DiscreteSACLoss:
    """DiscreteSACLoss on a categorical actor and twin per-action critics, with learned alpha.

    Its "auto" target entropy is ``target_entropy_weight * log(n)``; TorchRL's default weight
    (0.98) asks for a nearly uniform policy, which never commits to braking or swerving, so
    the default here is 0.3 (about 0.48 nats over five meta-actions). A number sets it directly.
    """
    if not 0 < target_entropy_weight <= 1:
        raise ValueError(f"target_entropy_weight={target_entropy_weight} must be in (0, 1]")
    n = action_spec.shape[-1]
    actor = make_discrete_sac_actor(obs_dim, action_spec, hidden, obs_range=obs_range, device=device)
    qvalue = make_discrete_sac_qvalue(n, obs_dim, hidden, obs_range=obs_range, device=device)
    loss = DiscreteSACLoss(actor, qvalue, action_space=action_spec, num_actions=n, num_qvalue_nets=2,
                           loss_function="l2", alpha_init=alpha_init, target_entropy=target_entropy,
                           target_entropy_weight=target_entropy_weight,
                           delay_qvalue=True)
    loss.make_value_estimator(gamma=gamma)
    return loss


class SACUpdater:
    """Runs ``loss -> backward -> Adam -> Polyak`` for one sampled batch.

    One Adam holds the actor, critic and alpha parameters (Adam is per-parameter, so this
    equals three optimisers with the same learning rate, at a third of the Python calls).
    ``compile`` names a ``torch.compile`` backend for the loss forward (its backward is
    compiled with it): ``"aot_eager"`` strips TorchRL's Python overhead and was the fastest
    on CPU here, ``"inductor"`` is the usual choice on GPU. The first calls pay the compile.
    """

    def __init__(self, loss: SACLoss, lr: float = 3e-4, tau: float = 0.005,
                 compile: str | None = None) -> None:
        self.loss = loss
        self.optimizer = torch.optim.Adam(loss.parameters(), lr=lr)
        self.target = SoftUpdate(loss, tau=tau)
        self._forward: Callable[[TensorDictBase], tuple[torch.Tensor, torch.Tensor]] = self._losses
        if compile:
            self._forward = torch.compile(self._losses, backend=compile, dynamic=False)

    def _losses(self, batch: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.loss(batch)
        total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
        metrics = torch.stack([out[k].detach() for k in METRIC_NAMES])
        return total, metrics

    def __call__(self, batch: TensorDictBase) -> torch.Tensor:
        """One update; returns the detached metrics in the order of ``METRIC_NAMES``."""
        self.optimizer.zero_grad(set_to_none=True)
        total, metrics = self._forward(batch)
        total.backward()
        self.optimizer.step()
        self.target.step()
        return metrics

    def state_dict(self) -> dict:
        return {"loss": self.loss.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optimizer.load_state_dict(state["optimizer"])

