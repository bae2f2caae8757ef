"""The two preference models and the appendix's cross-entropy loss, as small swappable functions.

Each model maps per-step quantities of pairs ``[N, 2, k, ...]`` (trailing dims such as an
ensemble's members are kept) to the logit of ``P^[sigma1 > sigma2]`` ``[N, ...]``; the loss
takes logits and labels ``mu(1)`` ``[N]``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase


def bradley_terry_logits(reward: torch.Tensor) -> torch.Tensor:
    """DRLHP: ``S^ = sum_t r^``; logit = ``S^(sigma1) - S^(sigma2)``."""
    score = reward.sum(2)
    return score[:, 0] - score[:, 1]


def expectation_logits(u_mean: torch.Tensor, u_log_std: torch.Tensor,
                       log_t_hat: torch.Tensor) -> torch.Tensor:
    """EPS: ``S^ = sum_t u^_H + log T^_A``, with the probit correction for ``u^_H``'s spread.

    ``sigmoid(delta / sqrt(1 + (pi / 8) * sum var))`` approximates the preference averaged
    over the Gaussian residuals (docs/method.md).
    """
    score = (u_mean + log_t_hat).sum(2)
    var = (2 * u_log_std).exp().sum(2).sum(1)
    return (score[:, 0] - score[:, 1]) / torch.sqrt(1 + (math.pi / 8) * var)


def preference_loss(logits: torch.Tensor, labels: torch.Tensor, label_noise: float = 0.0) -> torch.Tensor:
    """Cross-entropy ``-mu(1) log P^ - mu(2) log(1 - P^)``, averaged.

    ``label_noise = eps`` models answers that are random with probability ``eps``:
    ``P = (1 - eps) * sigmoid(logit) + eps / 2``.
    """
    if not 0.0 <= label_noise < 1.0:
        raise ValueError(f"label_noise={label_noise} must be in [0, 1)")
    if labels.ndim != 1 or labels.shape[0] != logits.shape[0]:
        raise ValueError(f"labels {list(labels.shape)} do not match logits {list(logits.shape)}")
    labels = labels.reshape(-1, *([1] * (logits.ndim - 1))).expand_as(logits)
    if label_noise == 0.0:
        return F.binary_cross_entropy_with_logits(logits, labels)
    p = (1 - label_noise) * torch.sigmoid(logits) + label_noise / 2
    return -(labels * p.log() + (1 - labels) * (1 - p).log()).mean()


def preference_accuracy(logits: torch.Tensor, labels: torch.Tensor) -> float:
    """Agreement of the predicted preference with strict labels (ties left out)."""
    strict = labels != 0.5
    if not strict.any():
        return float("nan")
    predicted = logits.reshape(labels.shape[0], -1).mean(1) > 0  # ensemble mean
    return (predicted[strict] == (labels[strict] > 0.5)).float().mean().item()


def her_scores_accuracy(answers: TensorDictBase) -> float:
    """How often her own scores predict her answers (``label``, ``score`` ``[N, 2]``).

    A model that knew her scores exactly would predict the higher-scored segment and still miss
    where she sampled the other one, so no model beats this on these pairs. Her scores use the
    realised next state, which ``u^_H(s, a)`` cannot see, so the reachable accuracy is lower.
    Beside a model's accuracy it tells hard pairs (both low) from a poor model (only it low).
    """
    scores = answers["score"]
    return preference_accuracy(scores[:, 0] - scores[:, 1], answers["label"])
