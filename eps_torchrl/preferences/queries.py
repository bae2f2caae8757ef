"""Queries: segment pairs sliced from the replay buffer, and the selectors that pick which to ask.

One interface, small implementations: a selector gets candidate pairs ``[M, 2, k]`` and
returns the indices of the ``m`` to send to the labeler.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.data.replay_buffers import SliceSampler

TRAJ_KEY = ("collector", "traj_ids")


def segment_buffer(buffer: ReplayBuffer, segment_length: int) -> TensorDictReplayBuffer:
    """A view of ``buffer``'s storage that samples contiguous segments inside one trajectory."""
    if segment_length < 1:
        raise ValueError(f"segment_length={segment_length} must be >= 1")
    sampler = SliceSampler(slice_len=segment_length, traj_key=TRAJ_KEY, strict_length=True)
    # No default batch size: sample_pairs always says how many, and a default that differed from it
    # made TorchRL warn on every call.
    return TensorDictReplayBuffer(storage=buffer.storage, sampler=sampler)


def recent_segment_buffer(frames: int, segment_length: int, ndim: int = 2,
                          device: torch.device | str = "cpu") -> TensorDictReplayBuffer:
    """A small buffer of the last ``frames`` collected frames that samples segments like
    :func:`segment_buffer`: queries about what the agent does now, where it exploits ``u^_H``.
    ``device``: where it stores them (the run's buffer's, so the selector's models see them there)."""
    if frames < 1:
        raise ValueError(f"frames={frames} must be >= 1")
    sampler = SliceSampler(slice_len=segment_length, traj_key=TRAJ_KEY, strict_length=True)
    return TensorDictReplayBuffer(storage=LazyTensorStorage(frames, ndim=ndim, device=device), sampler=sampler)


def sample_pairs(segments: TensorDictReplayBuffer, n_pairs: int) -> TensorDictBase:
    """``n_pairs`` random segment pairs ``[n, 2, k]`` (each segment from one trajectory)."""
    k = segments.sampler.slice_len
    return segments.sample(2 * n_pairs * k).reshape(n_pairs, 2, k)


class QuerySelector(Protocol):
    def __call__(self, candidates: TensorDictBase, m: int) -> torch.Tensor: ...


class UniformSelector:
    """Picks ``m`` candidates uniformly at random."""

    def __init__(self, seed: int = 0) -> None:
        self._rng = torch.Generator().manual_seed(seed)

    def __call__(self, candidates: TensorDictBase, m: int) -> torch.Tensor:
        return torch.randperm(candidates.shape[0], generator=self._rng)[:m]

    def state_dict(self) -> dict:
        return {"rng": self._rng.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self._rng.set_state(state["rng"])


class DisagreementSelector:
    """Picks the pairs whose predicted preference varies most across ensemble members (DRLHP)."""

    def __init__(self, logits_fn: Callable[[TensorDictBase], torch.Tensor]) -> None:
        self.logits_fn = logits_fn

    @torch.no_grad()
    def __call__(self, candidates: TensorDictBase, m: int) -> torch.Tensor:
        p = torch.sigmoid(self.logits_fn(candidates))  # [M, E]
        if p.ndim < 2 or p.shape[-1] < 2:
            raise ValueError("DisagreementSelector needs an ensemble of at least 2 members")
        return p.var(-1).topk(min(m, p.shape[0])).indices


class EntropySelector:
    """Picks the pairs whose (ensemble-mean) predicted preference is most uncertain."""

    def __init__(self, logits_fn: Callable[[TensorDictBase], torch.Tensor]) -> None:
        self.logits_fn = logits_fn

    @torch.no_grad()
    def __call__(self, candidates: TensorDictBase, m: int) -> torch.Tensor:
        p = torch.sigmoid(self.logits_fn(candidates)).reshape(candidates.shape[0], -1).mean(-1)
        p = p.clamp(1e-6, 1 - 1e-6)
        entropy = -(p * p.log() + (1 - p) * (1 - p).log())
        return entropy.topk(min(m, p.shape[0])).indices


def make_selector(name: str, logits_fn: Callable[[TensorDictBase], torch.Tensor],
                  seed: int = 0) -> QuerySelector:
    """``"uniform"``, ``"entropy"`` or ``"disagreement"``."""
    if name == "uniform":
        return UniformSelector(seed)
    if name == "entropy":
        return EntropySelector(logits_fn)
    if name == "disagreement":
        return DisagreementSelector(logits_fn)
    raise ValueError(f"selector={name!r} is not allowed; allowed: 'uniform', 'entropy', 'disagreement'")
