"""Steps 2-4 of Algorithm 1 as a training-loop hook: fit ``T^_A``, query, fit ``u^_H``, renormalise.

The same hook serves EPS (expectation model, ``r_A + lambda u``) and DRLHP (Bradley-Terry,
``u`` alone); with an oracle it skips learning and only keeps the normaliser current.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import torch
from tensordict import TensorDictBase
from torchrl.data import ReplayBuffer, TensorDictReplayBuffer

from eps_torchrl.modules.learners import GaussianDynamics, SurrogateReward
from eps_torchrl.preferences.dataset import PreferenceDataset
from eps_torchrl.preferences.models import preference_accuracy
from eps_torchrl.preferences.queries import (
    QuerySelector,
    recent_segment_buffer,
    sample_pairs,
    segment_buffer,
)
from eps_torchrl.training.fit import (
    bradley_terry_pair_logits,
    expectation_pair_logits,
    fit_dynamics,
    fit_reward,
    with_log_t_hat,
)
from eps_torchrl.transforms.reshaped_reward import SURROGATE, ReshapedReward

MODELS = ("expectation", "bradley_terry")


class Labeler(Protocol):
    """Who answers queries: a :class:`~eps_torchrl.humans.SyntheticHuman` or people on the web.

    ``answer`` receives one round's pairs and returns the answers that are in, as a dataset
    (a synthetic human answers them all at once; people may answer later rounds late).
    """

    name: str

    def answer(self, pairs: TensorDictBase) -> PreferenceDataset: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@dataclass
class PreferenceSchedule:
    """When and how much to query and fit (frames count env steps)."""

    segment_length: int = 10
    queries: int = 1500  # total labelled pairs (the human's budget)
    pairs_per_query: int = 150  # m pairs per round
    candidates: int = 500  # pairs the selector chooses from
    query_every: int = 2000
    start_after: int = 2000
    dynamics_steps: int = 20  # T^_A gradient steps per collected batch
    reward_epochs: int = 20  # u^_H epochs over the dataset after each round
    reward_lr: float = 1e-3
    normalizer_samples: int = 4096
    model: str = "expectation"
    recent_frames: int = 0  # > 0: candidates come from the last this many frames only
    fit_bf16: bool = False  # the u^_H and T^_A fits' forward in bf16 autocast (``fit.py``'s ``bf16``)

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"preferences.model={self.model!r} is not allowed; allowed: {list(MODELS)}")
        if self.recent_frames < 0:
            raise ValueError(f"preferences.recent_frames={self.recent_frames} must be >= 0")
        for key in ("segment_length", "pairs_per_query", "candidates", "query_every"):
            if getattr(self, key) < 1:
                raise ValueError(f"preferences.{key}={getattr(self, key)} must be >= 1")
        if self.queries < 0:
            raise ValueError(f"preferences.queries={self.queries} must be >= 0")


class PreferenceLearningHook:
    """Runs on each collected batch of an :class:`~eps_torchrl.training.loop.OffPolicyTrainer`.

    Args:
        buffer: the trainer's replay buffer (its storage is read without its transform).
        shaping: the buffer's :class:`ReshapedReward`; its normaliser is refitted here.
        human: the labeler.
        schedule: when to query and how much to fit.
        dynamics: ``T^_A`` (``None`` with an oracle or Bradley-Terry).
        reward: ``u^_H`` (``None`` with an oracle: the shaping's surrogate is then fixed).
        selector: picks queries among candidates.
        dataset: where answers go (a fresh one by default).
    """

    def __init__(self, buffer: ReplayBuffer, shaping: ReshapedReward, human: Labeler,
                 schedule: PreferenceSchedule, dynamics: GaussianDynamics | None = None,
                 reward: SurrogateReward | None = None, selector: QuerySelector | None = None,
                 dataset: PreferenceDataset | None = None) -> None:
        self.shaping, self.human, self.schedule = shaping, human, schedule
        self.dynamics, self.reward, self.selector = dynamics, reward, selector
        self.dataset = dataset if dataset is not None else PreferenceDataset(
            schedule.segment_length, extra_keys=getattr(human, "extra_keys", ()))
        self.asked = len(self.dataset)  # pairs sent to the labeler (people may not have answered)
        self.raw = TensorDictReplayBuffer(storage=buffer.storage, batch_size=256)  # no transform
        self.segments = segment_buffer(buffer, schedule.segment_length)
        self.recent = (recent_segment_buffer(schedule.recent_frames, schedule.segment_length)
                       if schedule.recent_frames else None)
        self.dyn_opt = torch.optim.Adam(dynamics.parameters(), lr=1e-3) if dynamics else None
        self.next_query = schedule.start_after
        self.last_accuracy = float("nan")

    def logits(self, pairs: TensorDictBase) -> torch.Tensor:
        if self.schedule.model == "expectation":
            return expectation_pair_logits(self.reward, self.dynamics, pairs)
        return bradley_terry_pair_logits(self.reward, pairs)

    def __call__(self, trainer: Any, batch: TensorDictBase) -> dict[str, float]:
        s, metrics = self.schedule, {}
        if self.recent is not None:
            self.recent.extend(batch)
        if self.dynamics is not None and trainer.frames >= s.start_after:
            # Fresh transitions for every gradient step, not one batch reused.
            fresh = self.raw.sample(self.raw.batch_size * s.dynamics_steps)
            losses = fit_dynamics(self.dynamics, fresh, steps=s.dynamics_steps,
                                  batch_size=self.raw.batch_size, optimizer=self.dyn_opt,
                                  seed=trainer.frames, bf16=s.fit_bf16)
            metrics["prefs/dynamics_nll"] = losses[-1]
        if trainer.frames < self.next_query:
            return metrics
        self.next_query += s.query_every
        if self.reward is not None and self.asked < s.queries:
            metrics.update(self._query_and_fit(trainer.frames))
            self.shaping.refresh(self.raw.storage)  # the stored u of every transition, refit
        self.shaping.refit(self.raw.sample(s.normalizer_samples))
        metrics["prefs/labelled"] = float(len(self.dataset))
        return metrics

    def _query_and_fit(self, frames: int) -> dict[str, float]:
        s = self.schedule
        candidates = sample_pairs(self.recent if self.recent is not None else self.segments, s.candidates)
        m = min(s.pairs_per_query, s.queries - self.asked)
        if self.selector is not None and len(self.dataset) > 0:
            chosen = candidates[self.selector(candidates, m)]
        else:  # nothing learned yet: any pairs are as informative as others
            chosen = candidates[:m]
        self.dataset.extend(self.human.answer(chosen))
        self.asked += m
        if len(self.dataset) == 0 or bool(self.dataset.skipped.all()):
            return {}  # no usable answer yet (people labelling asynchronously)
        pairs, labels = self.dataset.trainable()
        if s.model == "expectation":
            pairs = with_log_t_hat(self.dynamics, pairs)
        losses = fit_reward(self.reward, self.logits, pairs, labels, epochs=s.reward_epochs,
                            lr=s.reward_lr, seed=frames, bf16=s.fit_bf16)
        with torch.no_grad():
            self.last_accuracy = preference_accuracy(self.logits(pairs), labels)
        return {"prefs/reward_loss": losses[-1], "prefs/train_accuracy": self.last_accuracy}

    # ------------------------------------------------------------------ checkpoint support
    def state_dict(self) -> dict[str, Any]:
        data = self.dataset
        return {
            "next_query": self.next_query,
            "asked": self.asked,
            "recent": self.recent.state_dict() if self.recent is not None else None,
            "dynamics": self.dynamics.state_dict() if self.dynamics else None,
            "dyn_opt": self.dyn_opt.state_dict() if self.dyn_opt else None,
            "reward": self.reward.state_dict() if self.reward else None,
            "normalizer": self.shaping.normalizer.state_dict(),
            "labeler": self.human.state_dict(),
            "dataset": None if data.pairs is None else {
                "pairs": data.pairs, "labels": data.labels, "skipped": data.skipped,
                "annotator_ids": data.annotator_ids, "times": data.times,
                "annotators": data.annotators},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.next_query = state["next_query"]
        if self.dynamics is not None:
            self.dynamics.load_state_dict(state["dynamics"])
            self.dyn_opt.load_state_dict(state["dyn_opt"])
        if self.reward is not None:
            self.reward.load_state_dict(state["reward"])
        self.shaping.normalizer.load_state_dict(state["normalizer"])
        self.human.load_state_dict(state["labeler"])
        if state["dataset"] is not None:
            for key, value in state["dataset"].items():
                setattr(self.dataset, key, list(value) if key == "annotators" else value)
        self.asked = state["asked"]
        if self.recent is not None:
            self.recent.load_state_dict(state["recent"])
        storage = self.raw.storage
        if len(storage) and SURROGATE not in storage[:1].keys():  # a buffer saved before u was stored
            self.shaping.refresh(storage)
