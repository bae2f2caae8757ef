"""PreferenceDataset: exact round trips, appends, atomic writes, and refusals of bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import rollout_pairs

from eps_torchrl.envs import make_navigation
from eps_torchrl.preferences import PreferenceDataError, PreferenceDataset, stack_pairs


def some_pairs(n: int = 6, k: int = 5, seed: int = 0):
    return rollout_pairs(n, k, seed, domain="d2")


def filled() -> PreferenceDataset:
    data = PreferenceDataset()
    data.append(some_pairs(), torch.tensor([1.0, 0.0, 0.5, float("nan"), 1.0, 0.0]), "alice",
                when=100.0)
    data.append(some_pairs(seed=1), torch.ones(6), "bob", when=200.0)
    return data


def test_save_load_is_identical_and_keeps_ties_skips_and_who(tmp_path: Path) -> None:
    data = filled()
    data.save(tmp_path / "prefs.npz")
    back = PreferenceDataset.load(tmp_path / "prefs.npz")
    assert back.equals(data) and len(back) == 12
    assert back.annotator_of(0) == "alice" and back.annotator_of(11) == "bob"
    assert back.skipped.tolist()[:6] == [False, False, False, True, False, False]
    assert back.labels[2].item() == 0.5
    pairs, labels = back.trainable()
    assert pairs.shape[0] == 11 and not torch.isnan(labels).any()


def test_appends_grow_the_file(tmp_path: Path) -> None:
    path = tmp_path / "prefs.npz"
    data = filled()
    data.save(path)
    grown = PreferenceDataset.load(path)
    grown.append(some_pairs(seed=2), torch.zeros(6), "carol", when=300.0)
    grown.save(path)
    back = PreferenceDataset.load(path)
    assert len(back) == 18 and back.annotators == ["alice", "bob", "carol"]
    assert torch.equal(back.pairs[:12]["observation"], data.pairs["observation"])


def test_a_write_killed_half_way_leaves_the_previous_file_whole(tmp_path, monkeypatch) -> None:
    path = tmp_path / "prefs.npz"
    data = filled()
    data.save(path)
    before = path.read_bytes()

    def dies_half_way(f, **arrays):
        f.write(b"PK\x03\x04 partial zip")
        raise KeyboardInterrupt("killed")

    monkeypatch.setattr(np, "savez", dies_half_way)
    data.append(some_pairs(seed=3), torch.ones(6), "dave")
    with pytest.raises(KeyboardInterrupt):
        data.save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["prefs.npz"]  # no temporary left behind


@pytest.mark.parametrize(
    "labels, message",
    [(torch.tensor([1.0, 2.0, 0, 0, 0, 0]), "label 2.0 is not allowed; allowed: values in [0, 1]"),
     (torch.tensor([-0.5, 1, 0, 0, 0, 0]), "label -0.5 is not allowed"),
     (torch.ones(5), "5 labels for 6 pairs")],
)
def test_bad_labels_are_refused_and_nothing_changes(labels, message: str) -> None:
    data = filled()
    with pytest.raises(PreferenceDataError) as err:
        data.append(some_pairs(), labels, "eve")
    assert message in str(err.value) and len(data) == 12


def test_unequal_lengths_and_missing_keys_are_refused() -> None:
    data = filled()
    with pytest.raises(PreferenceDataError, match="segments of length 7 cannot join a dataset of length 5"):
        data.append(some_pairs(k=7), torch.ones(6), "eve")
    with pytest.raises(PreferenceDataError, match=r"pairs lack key\(s\) \['action'\]"):
        data.append(some_pairs().exclude("action"), torch.ones(6), "eve")
    env = make_navigation("d1", batch_size=4)
    a, b = env.rollout(5, break_when_any_done=False), env.rollout(6, break_when_any_done=False)
    with pytest.raises(PreferenceDataError, match="equal shapes"):
        stack_pairs(a, b)
    assert stack_pairs(a, env.rollout(5, break_when_any_done=False)).shape == torch.Size([4, 2, 5])


def test_newer_format_corrupt_and_missing_files_are_refused_untouched(tmp_path: Path) -> None:
    path = tmp_path / "prefs.npz"
    filled().save(path)
    with np.load(path, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(arrays["meta"].tobytes().decode())
    meta["format_version"] = 99
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    newer = tmp_path / "newer.npz"
    np.savez(newer, **arrays)
    before = newer.read_bytes()
    with pytest.raises(PreferenceDataError, match="format version 99, newer than"):
        PreferenceDataset.load(newer)
    assert newer.read_bytes() == before
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"garbage")
    with pytest.raises(PreferenceDataError, match="corrupt"):
        PreferenceDataset.load(junk)
    with pytest.raises(PreferenceDataError, match="does not exist"):
        PreferenceDataset.load(tmp_path / "none.npz")
