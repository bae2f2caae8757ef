"""atomic_write: the file's permissions are those a plain open() gives, a replaced file keeps its own,
and a full disk is one clear error with the old file kept."""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import pytest
import torch

from eps_torchrl.utils import atomic_write
from eps_torchrl.utils.atomic import AtomicWriteError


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


def test_a_full_disk_is_one_clear_error_and_the_old_file_stays(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """torch.save on a full disk says "unexpected pos"; the error names the disk and the file."""
    from collections import namedtuple

    target = tmp_path / "last.pt"
    target.write_bytes(b"previous")

    def torch_like(f) -> None:
        f.write(b"partial")
        raise RuntimeError("[enforce fail at inline_container.cc:642] . unexpected pos 4096 vs 4000")

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda _: usage(10**9, 10**9, 0))
    with pytest.raises(AtomicWriteError, match=r"could not write .*last\.pt: no space left on the device; "
                                               r"the previous last\.pt is unchanged") as err:
        atomic_write(target, torch_like)
    assert "\n" not in str(err.value)
    assert target.read_bytes() == b"previous" and [p.name for p in tmp_path.iterdir()] == ["last.pt"]
    # With space left, a failing write is the write's own error, not a disk one.
    monkeypatch.setattr(shutil, "disk_usage", lambda _: usage(10**9, 0, 10**9))
    with pytest.raises(RuntimeError, match="unexpected pos"):
        atomic_write(target, torch_like)

    def enospc(f) -> None:
        raise OSError(28, "No space left on device")

    with pytest.raises(AtomicWriteError):
        atomic_write(target, enospc)


@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("mount"), reason="mounts a tiny tmpfs: needs root")
def test_a_run_on_a_full_disk_stops_in_one_line_and_resumes_from_its_last_checkpoint(tmp_path: Path) -> None:
    import subprocess
    import sys

    from helpers import REPO, TINY_SAC

    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(disk)]).returncode != 0:
        pytest.skip("this machine does not let tests mount a tmpfs")
    try:
        run = disk / "run"
        out = subprocess.run([sys.executable, str(REPO / "recipes" / "sac.py"), *TINY_SAC, f"run_dir={run}",
                              "logger=none"], capture_output=True, text=True, cwd=tmp_path)
        errors = re.findall(r"error: [^\r\n]*", out.stderr)  # after the progress bar, on its line
        assert out.returncode == 1 and "Traceback" not in out.stderr, out.stderr[-2000:]
        assert len(errors) == 1 and "no space left on the device" in errors[0]
        assert not [p for p in run.rglob(".*.tmp")]  # no temporary left on the full disk
        saved = torch.load(run / "checkpoints" / "last.pt", weights_only=False)  # the last whole one
        assert saved["frames"] in (200, 400)
    finally:
        subprocess.run(["umount", str(disk)])
