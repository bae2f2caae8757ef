"""Checkpoints written atomically and read back with a clear error when missing or corrupt."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from eps_torchrl.utils.atomic import atomic_write

FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, or from an incompatible run; the message says which."""


def save_checkpoint(state: dict[str, Any], path: str | Path) -> Path:
    """Writes ``state`` to ``path`` via a temporary file and an atomic rename.

    A crash mid-write leaves the previous checkpoint at ``path`` untouched.
    """
    return atomic_write(path, lambda f: torch.save({"format_version": FORMAT_VERSION, **state}, f))


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Reads a checkpoint written by :func:`save_checkpoint`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"resume={str(path)!r}: checkpoint file does not exist")
    try:
        # weights_only=False: the file holds optimiser and RNG state and TensorDicts, and is
        # one this library wrote itself (never load checkpoints from untrusted sources).
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - any unpickling failure means a corrupt file
        raise CheckpointError(
            f"resume={str(path)!r}: checkpoint is corrupt or not a checkpoint ({type(err).__name__}: {err})"
        ) from err
    if not isinstance(state, dict) or "format_version" not in state:
        raise CheckpointError(f"resume={str(path)!r}: not an eps_torchrl checkpoint")
    if state["format_version"] > FORMAT_VERSION:
        raise CheckpointError(
            f"resume={str(path)!r}: checkpoint format {state['format_version']} is newer than "
            f"this library's ({FORMAT_VERSION}); upgrade eps_torchrl"
        )
    state["path"] = str(path)
    return state


def restore_replay_buffer(state: dict[str, Any]) -> TensorDictReplayBuffer:
    """The replay buffer saved in a recipe checkpoint's ``state``, without its transform (an
    EPS/DRLHP buffer's reshaping needs the run's learners), for reading its transitions."""
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(state["config"]["sac"]["buffer_size"], ndim=2))
    saved = dict(state["buffer"])
    saved["_transforms"] = {}
    buffer.load_state_dict(saved)
    return buffer
