"""Steps 2-4 of Algorithm 1 as one object over a replay buffer: query, label, fit, renormalise.

A :class:`PreferenceLearner` is built from swappable stages, each with one job:

- a :class:`SegmentSampler` slices candidate segment pairs from the buffer's storage;
- a :class:`~eps_torchrl.preferences.QuerySelector` picks which candidates to ask;
- a labeler answers them (a synthetic human, a rater panel, people in a browser);
- a :class:`~eps_torchrl.preferences.preference_model.PreferenceModel` owns the learners and
  the pair logits (EPS's expectation model, DRLHP's Bradley-Terry);
- a :class:`~eps_torchrl.preferences.preference_model.RewardFitter` fits it to all answers.

Call :meth:`PreferenceLearner.step` after each collected batch has gone into the buffer. In
order it (0) sets ``shaping.lam`` from its lambda schedule, if it has one, (1) fits ``T^_A`` on
fresh transitions (expectation model, after ``start_after``), and every ``query_every`` frames
(2) asks a round of queries (uniform picks until the model has answers, then the selector's),
(3) refits the model on every answer so far, (4) recomputes the ``u`` stored with every
transition (``shaping.refresh``) and (5) refits the reward normaliser on a raw (unshaped)
sample. With no model (the oracle's exact ``u_H``) only steps 0 and 5 run.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import torch
from tensordict import TensorDictBase
from torchrl.data import ReplayBuffer, Storage, TensorDictReplayBuffer

from eps_torchrl.preferences.dataset import PreferenceDataset
from eps_torchrl.preferences.models import her_scores_accuracy, preference_accuracy
from eps_torchrl.preferences.preference_model import PreferenceModel, RewardFitter
from eps_torchrl.preferences.queries import QuerySelector, recent_segment_buffer, sample_pairs, segment_buffer
from eps_torchrl.transforms.reshaped_reward import SURROGATE, ReshapedReward
from eps_torchrl.utils.rng import untouched_rng


class Labeler(Protocol):
    """Who answers queries: a synthetic human, a rater panel, or people on the web.

    ``answer`` receives one round's pairs and returns the answers that are in, as a dataset
    (a synthetic human answers them all at once; people may answer later rounds late).
    """

    name: str

    def answer(self, pairs: TensorDictBase) -> PreferenceDataset: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class SegmentSampler:
    """Random pairs of contiguous segments ``[n, 2, k]``, each inside one trajectory of the buffer.

    ``recent_frames > 0`` draws the candidates from the last that many collected frames only
    (call :meth:`extend` with every batch); :meth:`sample_buffer` always draws from the whole buffer.
    The buffer's storage keeps time as its first dimension (``[time, env]``, ``ndim=2``, for a
    batched env; ``[time]`` for a single one) and the collector's ``("collector", "traj_ids")``,
    so segments are sliced inside one trajectory.
    """

    def __init__(self, buffer: ReplayBuffer, segment_length: int, recent_frames: int = 0) -> None:
        if recent_frames < 0:
            raise ValueError(f"recent_frames={recent_frames} is not allowed; allowed: >= 0")
        self.segment_length = segment_length
        self.segments = segment_buffer(buffer, segment_length)
        self.recent = (recent_segment_buffer(recent_frames, segment_length, ndim=buffer.storage.ndim,
                                             device=buffer.storage.device or "cpu")
                       if recent_frames else None)

    def extend(self, batch: TensorDictBase) -> None:
        if self.recent is not None:
            self.recent.extend(batch)

    def sample(self, n: int) -> TensorDictBase:
        """``n`` candidate pairs (from the recent frames where asked)."""
        return sample_pairs(self.recent if self.recent is not None else self.segments, n)

    def sample_buffer(self, n: int) -> TensorDictBase:
        """``n`` pairs from the whole buffer."""
        return sample_pairs(self.segments, n)

    def state_dict(self) -> dict[str, Any] | None:
        return self.recent.state_dict() if self.recent is not None else None

    def load_state_dict(self, state: dict[str, Any] | None) -> None:
        if self.recent is not None:
            self.recent.load_state_dict(state)


@dataclass
class QuerySchedule:
    """When and how much to ask (frames count env steps)."""

    queries: int = 1500  # total pairs sent to the labeler (her budget)
    pairs_per_query: int = 150  # pairs per round
    candidates: int = 500  # pairs the selector chooses from
    query_every: int = 2000
    start_after: int = 2000  # frames before the first round (and before T^_A's first fit)
    normalizer_samples: int = 4096  # raw transitions the normaliser is refitted on

    def __post_init__(self) -> None:
        for key in ("pairs_per_query", "candidates", "query_every"):
            if getattr(self, key) < 1:
                raise ValueError(f"preferences.{key}={getattr(self, key)} is not allowed; allowed: >= 1")
        for key in ("queries", "start_after"):
            if getattr(self, key) < 0:
                raise ValueError(f"preferences.{key}={getattr(self, key)} is not allowed; allowed: >= 0")


@dataclass
class QueryRound:
    """One round of queries as the learner saw it, handed to each of its ``on_round`` observers.

    ``answers`` are the answers that came in this round (people may answer earlier rounds
    late), the dataset's answers ``first`` to ``first + len(answers) - 1`` (as saved in
    ``preferences.npz``); ``before`` and ``after`` are the model's ``P(first preferred)`` of
    each, before and after the refit on them (``before`` is None until the model has been
    fitted once).
    """

    frames: int
    answers: PreferenceDataset
    first: int
    before: torch.Tensor | None
    after: torch.Tensor | None


class PreferenceLearner:
    """Learns ``u^_H`` from a labeler's answers about segments of ``buffer`` and keeps ``shaping`` current.

    Args:
        buffer: the replay buffer SAC samples (its storage is read raw, without its transform).
        shaping: the buffer's :class:`ReshapedReward`, whose surrogate is ``model.surrogate()``.
        labeler: who answers.
        model: the preference model, or ``None`` when the surrogate is fixed (the oracle).
        sampler: slices candidate pairs from ``buffer``.
        selector: picks the pairs to ask among candidates (uniform while nothing is fitted).
        fitter: fits ``model`` on all answers after each round.
        schedule: when and how much to ask.
        dataset: where answers go (a fresh one by default).
        on_round: observers of each round (``QueryRound -> None``), e.g. the W&B table of
            ``eps_torchrl.training.media``; the model's predictions they get are computed only
            for observers whose ``active`` is not False.
        lam_schedule: ``frames -> lambda`` (``eps_torchrl.transforms.LambdaSchedule``), set on
            ``shaping`` at every step; None keeps ``shaping.lam`` as it is.
    """

    def __init__(self, buffer: ReplayBuffer, shaping: ReshapedReward, labeler: Labeler,
                 model: PreferenceModel | None, sampler: SegmentSampler, selector: QuerySelector | None,
                 fitter: RewardFitter | None, schedule: QuerySchedule,
                 dataset: PreferenceDataset | None = None,
                 on_round: Sequence[Callable[[QueryRound], None]] = (),
                 lam_schedule: Callable[[int], float] | None = None) -> None:
        if model is not None and fitter is None:
            raise ValueError("a PreferenceLearner with a model needs fitter=RewardFitter(...)")
        self.shaping, self.labeler, self.model, self.sampler = shaping, labeler, model, sampler
        self.selector, self.fitter, self.schedule = selector, fitter, schedule
        self.dataset = dataset if dataset is not None else PreferenceDataset(
            sampler.segment_length, extra_keys=getattr(labeler, "extra_keys", ()))
        self.asked = len(self.dataset)  # pairs sent to the labeler (people may not have answered)
        # The storage without the transform (r_A, not r~); no default batch size: every draw says
        # how many, and a default that differed made TorchRL warn.
        self.raw = TensorDictReplayBuffer(storage=buffer.storage)
        self.next_query = schedule.start_after
        self.last_accuracy = float("nan")
        self.on_round = [o for o in on_round if getattr(o, "active", True)]
        self.lam_schedule = lam_schedule

    @property
    def storage(self) -> Storage:
        return self.raw.storage

    def step(self, batch: TensorDictBase, frames: int) -> dict[str, float]:
        """Runs after ``batch`` went into the buffer, ``frames`` collected so far; returns metrics."""
        s, metrics = self.schedule, {}
        if self.lam_schedule is not None:  # the lambda the next SAC updates reshape with
            self.shaping.lam = float(self.lam_schedule(frames))
        self.sampler.extend(batch)
        wanted = self.model.transitions_per_observe if self.model is not None else 0
        if wanted and frames >= s.start_after:  # fresh transitions for every T^_A step
            metrics.update(self.model.observe(self.raw.sample(wanted), seed=frames))
        if frames < self.next_query:
            return metrics
        self.next_query += s.query_every
        if self.model is not None and self.asked < s.queries:
            metrics.update(self.query_and_fit(frames))
            self.shaping.refresh(self.storage)  # the stored u of every transition, from the refit u^_H
        self.shaping.refit(self.raw.sample(s.normalizer_samples))
        metrics["prefs/labelled"] = float(len(self.dataset))
        return metrics

    def query_and_fit(self, frames: int) -> dict[str, float]:
        """One round at ``frames`` collected (it seeds the fit): sample candidates, select, ask,
        refit the model on every answer so far."""
        s = self.schedule
        candidates = self.sampler.sample(s.candidates)
        m = min(s.pairs_per_query, s.queries - self.asked)
        if self.selector is not None and len(self.dataset) > 0:
            chosen = candidates[self.selector(candidates, m)]
        else:  # nothing learned yet: any pairs are as informative as others
            chosen = candidates[:m]
        new, first = self.labeler.answer(chosen), len(self.dataset)
        self.dataset.extend(new)
        self.asked += m
        before = self._predict(new) if self.model.fitted else None
        if len(self.dataset) == 0 or bool(self.dataset.skipped.all()):
            self._tell(QueryRound(frames, new, first, before, None))
            return {}  # no usable answer yet (people labelling asynchronously)
        pairs, labels = self.dataset.trainable()
        pairs = self.model.prepare(pairs)
        labels = labels.to(pairs.device)
        losses = self.fitter(self.model, pairs, labels, seed=frames)
        with torch.no_grad():
            self.last_accuracy = preference_accuracy(self.model.logits(pairs), labels)
        self._tell(QueryRound(frames, new, first, before, self._predict(new)))
        return {"prefs/reward_loss": losses[-1], "prefs/train_accuracy": self.last_accuracy}

    def held_out_accuracy(self, labeler: Any, pairs: int) -> dict[str, float | None]:
        """The model's accuracy on ``pairs`` fresh pairs of the whole buffer answered by
        ``labeler`` (a fresh copy of her; it needs ``label``), and her own scores' accuracy on
        them (the ceiling her noise sets); None before the model is fitted."""
        if self.model is None or not self.model.fitted:
            return {"preference_accuracy": None, "preference_accuracy_her_scores": None}
        held_out = self.sampler.sample_buffer(pairs)
        answers = labeler.label(held_out).to(held_out.device)  # she answers on the CPU
        keep = ~answers["skipped"]
        with torch.no_grad():
            accuracy = preference_accuracy(self.model.logits(held_out[keep]), answers["label"][keep])
        return {"preference_accuracy": accuracy,
                "preference_accuracy_her_scores": her_scores_accuracy(answers[keep])}

    def _predict(self, answers: PreferenceDataset) -> torch.Tensor | None:
        """The model's ``P(first preferred)`` of ``answers``' pairs, for the round's observers
        (none when there are no observers); drawn under a copy of the random state."""
        if not self.on_round or answers.pairs is None:
            return None
        with torch.no_grad(), untouched_rng():
            logits = self.model.logits(self.model.prepare(answers.pairs))
            return torch.sigmoid(logits.reshape(len(answers), -1).mean(1)).cpu()  # the ensemble's mean logit

    def _tell(self, round_: QueryRound) -> None:
        with untouched_rng():  # observers log; they never move what training draws from
            for observer in self.on_round:
                observer(round_)

    # ------------------------------------------------------------------ checkpoint support
    def state_dict(self) -> dict[str, Any]:
        data = self.dataset
        model = self.model.state_dict() if self.model is not None else {}
        return {
            "reward": None, "dynamics": None, "dyn_opt": None, **model,  # None: not learned by this model
            "next_query": self.next_query,
            "asked": self.asked,
            "recent": self.sampler.state_dict(),
            "normalizer": self.shaping.normalizer.state_dict(),
            "labeler": self.labeler.state_dict(),
            "selector": self.selector.state_dict() if hasattr(self.selector, "state_dict") else None,
            "lam_schedule": (self.lam_schedule.state_dict() if hasattr(self.lam_schedule, "state_dict")
                             else None),
            "dataset": None if data.pairs is None else {
                "pairs": data.pairs, "labels": data.labels, "skipped": data.skipped,
                "annotator_ids": data.annotator_ids, "times": data.times,
                "annotators": data.annotators},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.next_query = state["next_query"]
        if self.model is not None:
            self.model.load_state_dict(state)
        self.shaping.normalizer.load_state_dict(state["normalizer"])
        self.labeler.load_state_dict(state["labeler"])
        if state.get("selector") is not None:
            self.selector.load_state_dict(state["selector"])
        if state.get("lam_schedule") is not None:  # a dual lambda's value where it stopped
            self.lam_schedule.load_state_dict(state["lam_schedule"])
        if state["dataset"] is not None:
            for key, value in state["dataset"].items():
                setattr(self.dataset, key, list(value) if key == "annotators" else value)
        self.asked = state["asked"]
        self.sampler.load_state_dict(state["recent"])
        storage = self.storage
        if len(storage) and SURROGATE not in storage[:1].keys():  # a buffer saved before u was stored
            self.shaping.refresh(storage)
