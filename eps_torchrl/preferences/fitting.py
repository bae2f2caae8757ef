"""Fitting the learners: ``T^_A`` by NLL on transitions, ``u^_H`` on labelled pairs."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase

from eps_torchrl.modules.learners import GaussianDynamics, SurrogateReward
from eps_torchrl.preferences.models import (
    bradley_terry_logits,
    expectation_logits,
    preference_loss,
)


def fit_dynamics(model: GaussianDynamics, transitions: TensorDictBase, steps: int = 1000,
                 batch_size: int = 256, lr: float = 1e-3, seed: int = 0,
                 optimizer: torch.optim.Optimizer | None = None, bf16: bool = False) -> list[float]:
    """Minimises the NLL of ``s'`` over minibatches of flat transitions ``[M]``; returns losses.

    ``bf16``: the forward in CPU bfloat16 autocast (the hidden layers' matmuls in bf16, the
    output layer, the loss, the weights and Adam in fp32; faster only on CPUs with bf16 instructions)."""
    data = transitions.reshape(-1)
    device = next(model.parameters()).device
    opt = optimizer or torch.optim.Adam(model.parameters(), lr=lr)
    g = torch.Generator().manual_seed(seed)
    losses = []
    for _ in range(steps):
        idx = torch.randint(data.shape[0], (min(batch_size, data.shape[0]),), generator=g)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            loss = model.nll(data[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


LOG_T_HAT = "log_t_hat"


@torch.no_grad()
def with_log_t_hat(dynamics: GaussianDynamics, pairs: TensorDictBase) -> TensorDictBase:
    """Stores ``log T^_A(s'|s,a)`` (ensemble mean) in the pairs, so a reward fit, which holds
    ``T^_A`` fixed, computes it once instead of once per minibatch and epoch."""
    return pairs.set(LOG_T_HAT, dynamics.log_prob(pairs).mean(-1, keepdim=True))


def expectation_pair_logits(reward: SurrogateReward, dynamics: GaussianDynamics,
                            pairs: TensorDictBase) -> torch.Tensor:
    """EPS preference logits ``[N, E]`` of pairs ``[N, 2, k]`` (``log T^_A`` held fixed)."""
    mean, log_std = reward.predict(pairs["observation"], pairs["action"])
    if LOG_T_HAT in pairs.keys():
        log_t = pairs[LOG_T_HAT]
    else:
        with torch.no_grad():
            log_t = dynamics.log_prob(pairs).mean(-1, keepdim=True)  # ensemble mean of T^_A
    return expectation_logits(mean, log_std, log_t.expand_as(mean))


def bradley_terry_pair_logits(reward: SurrogateReward, pairs: TensorDictBase) -> torch.Tensor:
    """DRLHP preference logits ``[N, E]`` from the reward's mean alone."""
    mean, _ = reward.predict(pairs["observation"], pairs["action"])
    return bradley_terry_logits(mean)


def fit_reward(reward: SurrogateReward, logits_fn: Callable[[TensorDictBase], torch.Tensor],
               pairs: TensorDictBase, labels: torch.Tensor, epochs: int = 50,
               batch_size: int = 64, lr: float = 3e-4, label_noise: float = 0.0,
               seed: int = 0, weight_decay: float = 0.0, bf16: bool = False) -> list[float]:
    """Cross-entropy fit of ``reward`` to labelled pairs; ``logits_fn(pairs)`` picks the model.

    ``bf16``: the forward in CPU bfloat16 autocast, as in :func:`fit_dynamics`."""
    opt = torch.optim.AdamW(reward.parameters(), lr=lr, weight_decay=weight_decay)
    g = torch.Generator().manual_seed(seed)  # on the CPU: the same minibatch order on every device
    device = next(reward.parameters()).device
    pairs, labels = pairs.to(device), labels.to(device)
    n, losses = labels.shape[0], []
    for _ in range(epochs):
        order = torch.randperm(n, generator=g)
        for start in range(0, n, batch_size):
            idx = order[start:start + batch_size]
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                loss = preference_loss(logits_fn(pairs[idx]), labels[idx], label_noise)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(loss.item())
    return losses
