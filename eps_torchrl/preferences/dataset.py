"""The preference dataset: segment pairs, labels and who answered when, saved safely.

The file is a versioned ``.npz`` read with ``allow_pickle=False`` (no pickle, so a dataset
from elsewhere cannot run code), written to a temporary file and renamed into place, so a
write killed half-way leaves the previous file whole.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from itertools import groupby
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from eps_torchrl.utils.atomic import atomic_write

FORMAT = "eps_torchrl.preferences"
FORMAT_VERSION = 1
PAIR_KEYS = ("observation", "action", ("next", "observation"), ("next", "reward"))


class PreferenceDataError(ValueError):
    """Bad pairs, labels or dataset file; the message names what and what is allowed."""


def key_name(key: str | tuple[str, ...]) -> str:
    """A (nested) tensordict key as one string: ``("next", "reward")`` -> ``"next.reward"``."""
    return ".".join(key) if isinstance(key, tuple) else key


def check_pairs(pairs: TensorDictBase, keys: Sequence = PAIR_KEYS) -> None:
    """Refuses anything but segment pairs ``[n, 2, k]`` carrying every key of ``keys``."""
    if pairs.ndim != 3 or pairs.shape[1] != 2:
        raise PreferenceDataError(f"pairs must be shaped [n, 2, k], got {list(pairs.shape)}")
    missing = [key_name(k) for k in keys if k not in pairs.keys(include_nested=True)]
    if missing:
        raise PreferenceDataError(f"pairs lack key(s) {missing}; needed: "
                                  f"{[key_name(k) for k in keys]}")


def _key(name: str) -> str | tuple[str, ...]:
    return tuple(name.split(".")) if "." in name else name


class PreferenceDataset:
    """Labelled segment pairs ``[N, 2, k]`` that grow by appends and round-trip exactly.

    Labels are ``mu(1)``, the weight on the first segment: 1, 0 or 0.5 (equally good), or
    NaN where the answer was "can't tell" (``skipped``); skipped answers are kept, so a
    labelling session's record is complete, and :meth:`trainable` leaves them out.
    """

    def __init__(self, segment_length: int | None = None, extra_keys: Sequence = ()) -> None:
        self.segment_length = segment_length
        # Keys kept beside PAIR_KEYS, e.g. the driving raters' speeds and features.
        self.extra_keys = tuple(k for k in (_key(key_name(k)) for k in extra_keys) if k not in PAIR_KEYS)
        self.pairs: TensorDict | None = None
        # A CPU store (it is saved as .npz): answers from pairs on any device are kept here.
        self.labels = torch.empty(0, device="cpu")
        self.skipped = torch.empty(0, dtype=torch.bool, device="cpu")
        self.annotator_ids = torch.empty(0, dtype=torch.int64, device="cpu")
        self.times = torch.empty(0, dtype=torch.float64, device="cpu")
        self.annotators: list[str] = []

    def __len__(self) -> int:
        return int(self.labels.numel())

    @property
    def keys(self) -> tuple:
        """Every key a stored pair carries."""
        return (*PAIR_KEYS, *self.extra_keys)

    # ------------------------------------------------------------------ growing
    def append(self, pairs: TensorDictBase, labels: torch.Tensor, annotator: str,
               skipped: torch.Tensor | None = None, when: float | torch.Tensor | None = None) -> None:
        """Adds answered pairs ``[n, 2, k]`` with labels ``[n]`` from one annotator.

        ``when`` is one time for all (default: now) or one per pair (seconds since the epoch).
        """
        check_pairs(pairs, self.keys)
        n, k = pairs.shape[0], pairs.shape[2]
        if self.segment_length is not None and k != self.segment_length:
            raise PreferenceDataError(
                f"segments of length {k} cannot join a dataset of length {self.segment_length}")
        labels = torch.as_tensor(labels, dtype=torch.float32, device="cpu").reshape(-1)
        if labels.numel() != n:
            raise PreferenceDataError(f"{labels.numel()} labels for {n} pairs")
        skipped = (torch.isnan(labels) if skipped is None
                   else torch.as_tensor(skipped, dtype=torch.bool, device="cpu").reshape(-1))
        answered = labels[~skipped]
        bad = answered[(answered < 0) | (answered > 1) | torch.isnan(answered)]
        if bad.numel():
            raise PreferenceDataError(
                f"label {bad[0].item()} is not allowed; allowed: values in [0, 1] (or NaN when skipped)")
        if not annotator or not isinstance(annotator, str):
            raise PreferenceDataError(f"annotator={annotator!r} must be a non-empty string")
        new = pairs.select(*self.keys).detach().cpu().to(torch.float32)
        if annotator not in self.annotators:
            self.annotators.append(annotator)
        self.pairs = new if self.pairs is None else torch.cat([self.pairs, new], 0)
        self.segment_length = k
        self.labels = torch.cat([self.labels, torch.where(skipped, torch.nan, labels)])
        self.skipped = torch.cat([self.skipped, skipped])
        self.annotator_ids = torch.cat([self.annotator_ids, torch.full(
            (n,), self.annotators.index(annotator), dtype=torch.int64, device="cpu")])
        if when is None:
            when = time.time()
        times = torch.as_tensor(when, dtype=torch.float64, device="cpu").reshape(-1)
        if times.numel() not in (1, n):
            raise PreferenceDataError(f"{times.numel()} answer times for {n} pairs; give 1 or {n}")
        self.times = torch.cat([self.times, times.expand(n).clone()])

    def extend(self, other: PreferenceDataset) -> None:
        """Appends every answer of ``other`` in order, keeping each one's annotator and time."""
        if other.pairs is None:
            return
        if self.pairs is None and not self.extra_keys:  # an empty dataset takes the other's keys
            self.extra_keys = other.extra_keys
        rows = groupby(range(len(other)), key=lambda row: int(other.annotator_ids[row]))
        for who, group in rows:  # one append per run of rows from the same annotator
            run = list(group)
            start, end = run[0], run[-1] + 1
            self.append(other.pairs[start:end], other.labels[start:end], other.annotators[who],
                        skipped=other.skipped[start:end], when=other.times[start:end])

    def trainable(self) -> tuple[TensorDict, torch.Tensor]:
        """The pairs and labels that were answered (skipped ones left out)."""
        if self.pairs is None:
            raise PreferenceDataError("the dataset is empty")
        keep = ~self.skipped
        return self.pairs[keep], self.labels[keep]

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> Path:
        """Writes the whole dataset atomically (temporary file, fsync, rename)."""
        if self.pairs is None:
            raise PreferenceDataError("refusing to save an empty dataset")
        meta = {"format": FORMAT, "format_version": FORMAT_VERSION,
                "segment_length": self.segment_length, "annotators": self.annotators,
                "keys": [key_name(k) for k in self.keys]}
        arrays = {f"pairs/{key_name(k)}": self.pairs.get(k).numpy() for k in self.keys}
        arrays.update(labels=self.labels.numpy(), skipped=self.skipped.numpy(),
                      annotator_ids=self.annotator_ids.numpy(), times=self.times.numpy(),
                      meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
        # np.savez looked up at call time (tests interrupt it to check atomicity).
        return atomic_write(path, lambda f: np.savez(f, **arrays))

    @classmethod
    def load(cls, path: str | Path) -> PreferenceDataset:
        """Reads a file written by :meth:`save`; refuses newer formats and corrupt files."""
        path = Path(path)
        if not path.is_file():
            raise PreferenceDataError(f"preference dataset {str(path)!r} does not exist")
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
            meta = json.loads(arrays.pop("meta").tobytes().decode())
        except Exception as err:  # noqa: BLE001 - any failure to parse means a bad file
            raise PreferenceDataError(
                f"preference dataset {str(path)!r} is corrupt or not a dataset ({err})") from err
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise PreferenceDataError(f"{str(path)!r} is not an eps_torchrl preference dataset")
        version = meta.get("format_version")
        if isinstance(version, int) and version > FORMAT_VERSION:
            raise PreferenceDataError(
                f"{str(path)!r} has format version {version}, newer than this "
                f"library's {FORMAT_VERSION}; upgrade eps_torchrl")
        problem = _layout_problem(meta, arrays)
        if problem:
            raise PreferenceDataError(f"preference dataset {str(path)!r} is not valid: {problem}")
        out = cls(meta["segment_length"], extra_keys=[_key(n) for n in meta["keys"]])
        n = arrays["labels"].shape[0]
        td = TensorDict({}, batch_size=[n, 2, meta["segment_length"]])
        for name in meta["keys"]:
            td.set(_key(name), torch.from_numpy(arrays[f"pairs/{name}"]))
        out.pairs = td
        out.labels = torch.from_numpy(arrays["labels"])
        out.skipped = torch.from_numpy(arrays["skipped"])
        out.annotator_ids = torch.from_numpy(arrays["annotator_ids"])
        out.times = torch.from_numpy(arrays["times"])
        out.annotators = list(meta["annotators"])
        return out

    def annotator_of(self, index: int) -> str:
        return self.annotators[int(self.annotator_ids[index])]

    def equals(self, other: PreferenceDataset) -> bool:
        """Exact equality of every stored value (NaN labels compare equal)."""
        if len(self) != len(other) or self.annotators != other.annotators or self.keys != other.keys:
            return False
        same_labels = torch.equal(torch.nan_to_num(self.labels, nan=math.pi),
                                  torch.nan_to_num(other.labels, nan=math.pi))
        return (same_labels and torch.equal(self.skipped, other.skipped)
                and torch.equal(self.annotator_ids, other.annotator_ids)
                and torch.equal(self.times, other.times)
                and all(torch.equal(self.pairs.get(k), other.pairs.get(k)) for k in self.keys))


def _layout_problem(meta: dict, arrays: dict[str, np.ndarray]) -> str | None:
    """What is wrong with a loaded file's metadata and arrays, in a few words; None if nothing."""
    k, keys, names = meta.get("segment_length"), meta.get("keys"), meta.get("annotators")
    if not isinstance(meta.get("format_version"), int) or isinstance(meta.get("format_version"), bool):
        return f"format_version={meta.get('format_version')!r} is not an integer"
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        return f"segment_length={k!r} is not a positive integer"
    if not isinstance(keys, list) or not keys or not all(isinstance(x, str) for x in keys):
        return f"keys={keys!r} is not a list of key names"
    if not isinstance(names, list) or not all(isinstance(x, str) for x in names):
        return f"annotators={names!r} is not a list of names"
    for name, kinds in (("labels", "f"), ("skipped", "b"), ("annotator_ids", "iu"), ("times", "f")):
        if name not in arrays:
            return f"the array {name!r} is missing"
        column = arrays[name]
        if column.ndim != 1 or column.dtype.kind not in kinds:
            return f"{name} has shape {list(column.shape)} and dtype {column.dtype}, not a 1-d column"
    n = arrays["labels"].shape[0]
    if any(arrays[name].shape[0] != n for name in ("skipped", "annotator_ids", "times")):
        return "labels, skipped, annotator_ids and times differ in length"
    for name in keys:
        pair = arrays.get(f"pairs/{name}")
        if pair is None:
            return f"the pairs' key {name!r} has no array"
        if pair.ndim < 3 or tuple(pair.shape[:3]) != (n, 2, k):
            return f"pairs/{name} has shape {list(pair.shape)}; needed [{n}, 2, {k}, ...]"
        if pair.dtype.kind not in "fiub":
            return f"pairs/{name} has dtype {pair.dtype}, not a number"
    ids = arrays["annotator_ids"]
    if n and (ids.min() < 0 or ids.max() >= len(names)):
        return f"annotator_ids run from {ids.min()} to {ids.max()} but there are {len(names)} annotators"
    labels, skipped = arrays["labels"], arrays["skipped"]
    answered = labels[~skipped]
    if not np.isin(answered, (0.0, 0.5, 1.0)).all():
        return "a label that is not 1, 0 or 0.5 (or skipped)"
    if not np.isfinite(arrays["times"]).all():
        return "a time that is not a finite number"
    return None


def stack_pairs(first: TensorDictBase, second: TensorDictBase, keys: Sequence = PAIR_KEYS) -> TensorDict:
    """Pairs ``[n, 2, k]`` from two segment batches ``[n, k]`` of equal length."""
    if first.shape != second.shape:
        raise PreferenceDataError(
            f"segments of a pair must have equal shapes, got {list(first.shape)} and {list(second.shape)}")
    return torch.stack([first.select(*keys), second.select(*keys)], 1)
