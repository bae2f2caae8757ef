"""A run's folder: claimed before anything is written, so no run replaces another by accident.

A new run (no ``resume=``) into a folder that already holds a run's outputs is refused unless
``overwrite=true``; then the old outputs go, the finished marker ``eval.json`` first, so a run
killed while replacing another never leaves one run's marker beside another's checkpoint. A
folder holding people's answers (``labels.sqlite``) is never cleared. Temporary files that a
killed atomic write left behind are removed, and the folder is checked to be writable.
"""

from __future__ import annotations

import errno
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from eps_torchrl.training.config import ConfigError
from eps_torchrl.utils.atomic import atomic_write

# What a run writes into its folder; eval.json (the marker of a finished run) first.
RUN_OUTPUTS = ("eval.json", "checkpoints", "eval_trajectories.pt", "expected_trajectories.pt",
               "learning_curve.json", "learning_curves.png", "preferences.npz", "paths.png",
               "expected_paths.png", "drive.gif", "labelling.json", "config.yaml", "logs", "wandb")
HOLDS_A_RUN = ("eval.json", "checkpoints/last.pt")  # a finished run, or one that can be resumed
PEOPLE_DATA = ("labels.sqlite",)  # answers people gave: never removed by a run
TEMPORARY = ".*.tmp"  # atomic_write's temporaries: ".<name>.<random>.tmp"


class RunFolderError(ConfigError):
    """A run folder that cannot be used as asked (one line: what is there, and what is allowed)."""


def claim_run_dir(run_dir: str | Path, *, resume: str | Path | None, overwrite: bool,
                  logger_backend: str = "none") -> Path:
    """Makes ``run_dir`` this run's: refuses a folder holding a run unless ``resume`` is a
    checkpoint inside it or ``overwrite`` is set, or whose logger folder cannot be written;
    clears the old outputs on ``overwrite``, removes stale temporaries; returns the folder."""
    text = str(run_dir).strip()
    if not text:
        raise RunFolderError("run_dir='' is not allowed; allowed: a folder path (where the run writes)")
    folder = Path(text)
    if folder.exists() and not folder.is_dir():
        raise RunFolderError(f"run_dir={text} is a file; allowed: a folder (existing or new)")
    check_logger_folder(folder, logger_backend)  # before anything is removed or written
    held = [name for name in HOLDS_A_RUN if (folder / name).is_file()]
    # resuming this folder's own run continues it; a checkpoint from elsewhere would replace it
    its_own = resume is not None and Path(resume).resolve().is_relative_to(folder.resolve())
    if held and not its_own:
        if not overwrite:
            last = folder / "checkpoints" / "last.pt"
            raise RunFolderError(
                f"run_dir={text} already holds a run ({', '.join(held)}); allowed: resume={last} to continue "
                "it, overwrite=true to replace it, or another run_dir")
        people = [name for name in PEOPLE_DATA if (folder / name).exists()]
        if people:
            raise RunFolderError(f"overwrite=true: run_dir={text} holds people's answers "
                                 f"({', '.join(people)}), which a run never deletes; allowed: another "
                                 "run_dir, or move them away first")
        remove_outputs(folder)
    check_writable(folder)
    remove_stale_temporaries(folder)
    return folder


def remove_outputs(folder: Path) -> None:
    """Removes a previous run's outputs from ``folder``, its finished marker first."""
    for name in RUN_OUTPUTS:
        path = folder / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()


def check_writable(folder: Path, what: str | None = None, allowed: str = "a folder you can write to") -> None:
    """Creates ``folder`` if needed and writes a probe file into it: a RunFolderError if it
    cannot, starting with ``what`` (default ``run_dir=<folder>``)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        reason = err.strerror or type(err).__name__
        if err.errno == errno.ENOSPC:
            reason = "no space left on the device"
        what = what or f"run_dir={folder}"
        raise RunFolderError(f"{what} cannot be written ({reason}); allowed: {allowed}") from err


def check_logger_folder(run_dir: Path, backend: str) -> None:
    """The W&B logger writes (and stages its tables) in ``run_dir/wandb``: an existing one that
    cannot be written is refused in one line, creating nothing, rather than by W&B's stack trace
    after training started (a new one is made in a folder checked writable)."""
    folder = Path(run_dir) / "wandb"
    if backend != "wandb" or not (folder.exists() or folder.is_symlink()):
        return
    what, allowed = (f"logger=wandb writes to {folder}, which",
                     "a run_dir whose wandb/ folder you can write to, or logger=csv or logger=none")
    if not folder.is_dir():
        raise RunFolderError(f"{what} cannot be written (it is not a folder); allowed: {allowed}")
    check_writable(folder, what=what, allowed=allowed)


def remove_stale_temporaries(folder: Path, pattern: str = TEMPORARY) -> list[Path]:
    """Deletes the temporaries that atomic writes killed part-way left in ``folder`` and
    ``folder/checkpoints``. A folder is one run's at a time, so at its start none is in use."""
    removed = []
    for place in (folder, folder / "checkpoints"):
        if not place.is_dir():
            continue
        for path in place.glob(pattern):
            if path.is_file():
                path.unlink(missing_ok=True)
                removed.append(path)
    return removed


def write_config(folder: Path, config: Mapping[str, Any]) -> Path:
    """Writes the run's resolved config to ``config.yaml`` (atomically), after it was checked."""
    text = yaml.safe_dump(dict(config), sort_keys=False).encode()
    return atomic_write(folder / "config.yaml", lambda f: f.write(text))


__all__ = ["HOLDS_A_RUN", "PEOPLE_DATA", "RUN_OUTPUTS", "RunFolderError", "check_writable", "claim_run_dir",
           "remove_outputs", "remove_stale_temporaries", "write_config"]
