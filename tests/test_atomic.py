"""atomic_write: the file's permissions are those a plain open() gives, and a replaced file keeps its own."""

from __future__ import annotations

import os
from pathlib import Path

from eps_torchrl.utils import atomic_write


def test_a_new_file_gets_the_umask_mode_not_owner_only(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        path = atomic_write(tmp_path / "eval.json", lambda f: f.write(b"{}"))
    finally:
        os.umask(old)
    assert path.read_bytes() == b"{}"
    assert path.stat().st_mode & 0o777 == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ["eval.json"]  # no temporary left behind


def test_a_replaced_file_keeps_its_mode(tmp_path: Path) -> None:
    path = tmp_path / "last.pt"
    path.write_bytes(b"old")
    path.chmod(0o640)
    atomic_write(path, lambda f: f.write(b"new"))
    assert path.read_bytes() == b"new" and path.stat().st_mode & 0o777 == 0o640
