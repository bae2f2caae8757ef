"""A run's folder is claimed before anything is written: no finished run is replaced silently,
a refused command writes nothing, and what killed writes left behind is cleared."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from helpers import REPO, TINY_SAC, load_recipe, tiny_config

from eps_torchrl.training.config import ConfigError
from eps_torchrl.training.run_folder import RunFolderError, claim_run_dir, remove_stale_temporaries


def finished_run(folder: Path) -> Path:
    """A folder as a finished run leaves it (the files claim_run_dir looks at, and others)."""
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "checkpoints" / "last.pt").write_bytes(b"old")
    for name in ("eval.json", "eval_trajectories.pt", "paths.png", "learning_curve.json"):
        (folder / name).write_text("old")
    (folder / "my_notes.txt").write_text("mine")  # not a run output: never touched
    return folder


def listing(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in sorted(folder.rglob("*"))}


def test_a_folder_holding_a_run_is_refused_in_one_line(tmp_path: Path) -> None:
    run = finished_run(tmp_path / "run")
    before = listing(run)
    with pytest.raises(RunFolderError) as refused:
        claim_run_dir(run, resume=None, overwrite=False)
    message = str(refused.value)
    assert message.startswith(f"run_dir={run} already holds a run (eval.json, checkpoints/last.pt)")
    assert f"resume={run}/checkpoints/last.pt" in message and "overwrite=true" in message
    assert "\n" not in message and listing(run) == before


def test_a_stopped_run_is_refused_too_and_resuming_it_is_allowed(tmp_path: Path) -> None:
    run = finished_run(tmp_path / "run")
    (run / "eval.json").unlink()  # stopped before it finished: only its checkpoint
    with pytest.raises(RunFolderError, match=r"already holds a run \(checkpoints/last\.pt\)"):
        claim_run_dir(run, resume=None, overwrite=False)
    before = listing(run)
    own = run / "checkpoints" / "last.pt"
    assert claim_run_dir(run, resume=own, overwrite=False) == run and listing(run) == before
    other = finished_run(tmp_path / "other") / "checkpoints" / "last.pt"
    with pytest.raises(RunFolderError, match="already holds a run"):  # another run's checkpoint: a fork
        claim_run_dir(run, resume=other, overwrite=False)


def test_overwrite_removes_the_old_run_and_nothing_else(tmp_path: Path) -> None:
    run = finished_run(tmp_path / "run")
    claim_run_dir(run, resume=None, overwrite=True)
    assert sorted(p.name for p in run.iterdir()) == ["my_notes.txt"]


def test_overwrite_never_deletes_peoples_answers(tmp_path: Path) -> None:
    run = finished_run(tmp_path / "run")
    (run / "labels.sqlite").write_bytes(b"answers")
    with pytest.raises(RunFolderError, match=r"holds people's answers \(labels\.sqlite\)"):
        claim_run_dir(run, resume=None, overwrite=True)
    assert (run / "eval.json").is_file() and (run / "labels.sqlite").read_bytes() == b"answers"


@pytest.mark.parametrize("bad", ["", "  "])
def test_an_empty_run_dir_is_refused(bad: str) -> None:
    with pytest.raises(RunFolderError, match=r"run_dir='' is not allowed; allowed: a folder path"):
        claim_run_dir(bad, resume=None, overwrite=False)


def test_a_run_dir_that_cannot_be_written_is_refused_in_one_line(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    afile = tmp_path / "a_file"
    afile.write_text("")
    with pytest.raises(RunFolderError, match=r"is a file; allowed: a folder"):
        claim_run_dir(afile, resume=None, overwrite=False)
    with pytest.raises(RunFolderError, match=r"cannot be written \(Not a directory\); allowed: a folder you"):
        claim_run_dir(afile / "run", resume=None, overwrite=False)

    def read_only(*args, **kwargs):  # what a read-only folder gives (root may write anywhere)
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "TemporaryFile", read_only)
    with pytest.raises(RunFolderError, match=r"cannot be written \(Permission denied\)"):
        claim_run_dir(tmp_path / "ro", resume=None, overwrite=False)


def test_temporaries_of_killed_atomic_writes_are_removed_and_nothing_else(tmp_path: Path) -> None:
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    stale = [run / ".eval_trajectories.pt.k2j4.tmp", run / ".preferences.npz.x9.tmp",
             run / "checkpoints" / ".last.pt.abc123.tmp"]
    for path in stale:
        path.write_bytes(b"half")
    kept = [run / ".gitignore", run / "notes.tmp", run / "checkpoints" / "last.pt"]
    for path in kept:
        path.write_bytes(b"x")
    assert sorted(remove_stale_temporaries(run)) == sorted(stale)
    assert all(p.exists() for p in kept) and not any(p.exists() for p in stale)


def test_a_recipe_refuses_a_finished_runs_folder_and_overwrites_it_when_told(tmp_path: Path) -> None:
    sac = load_recipe("sac")
    first = sac.train_sac(tiny_config("sac", tmp_path, "logger=none"))
    assert first["seed"] == 0 and (tmp_path / "config.yaml").is_file()
    with pytest.raises(ConfigError, match="already holds a run"):
        sac.train_sac(tiny_config("sac", tmp_path, "logger=none", "seed=1"))
    assert '"seed": 0' in (tmp_path / "eval.json").read_text()
    again = sac.train_sac(tiny_config("sac", tmp_path, "logger=none", "seed=1", "overwrite=true"))
    assert again["seed"] == 1 and "seed: 1" in (tmp_path / "config.yaml").read_text()


def test_a_refused_command_writes_nothing_into_a_finished_run(tmp_path: Path) -> None:
    """hydra writes no .hydra/ or log of its own; the refusal is one line and the folder is as it was."""
    run = tmp_path / "run"
    base = [sys.executable, str(REPO / "recipes" / "sac.py"), *TINY_SAC, f"run_dir={run}", "logger=none"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    subprocess.run(base, cwd=tmp_path, env=env, check=True, capture_output=True)
    before, cwd_before = listing(run), sorted(p.name for p in tmp_path.iterdir())
    assert not (run / ".hydra").exists() and "config.yaml" in before
    for extra in ([], ["seed=-1"], ["frames=0"]):
        out = subprocess.run([*base, "seed=1", *extra], cwd=tmp_path, env=env, capture_output=True, text=True)
        assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert listing(run) == before and sorted(p.name for p in tmp_path.iterdir()) == cwd_before
    assert "seed=-1 is not allowed; allowed: an integer in [0, 2**32 - 1]" in subprocess.run(
        [*base, "seed=-1", "overwrite=true"], cwd=tmp_path, env=env, capture_output=True, text=True).stderr


@pytest.mark.parametrize("override, message", [
    ("lam=nan", "lam=nan is not allowed; allowed: a finite number"),
    ("sac.lr=inf", "sac.lr=inf is not allowed; allowed: a finite number"),
    ("preferences.reward_lr=-inf", "preferences.reward_lr=-inf is not allowed"),
    ("human.equal_margin=nan", "human.equal_margin=nan is not allowed"),
])
def test_nan_or_infinite_config_values_are_refused_before_anything_is_written(tmp_path: Path, override: str,
                                                                             message: str) -> None:
    eps = load_recipe("eps_sac")
    with pytest.raises(ConfigError, match=re.escape(message)):
        eps.train_eps(tiny_config("eps_sac", tmp_path / "run", override))
    assert not (tmp_path / "run").exists()


def test_a_broken_yaml_file_is_refused_in_one_line_before_hydra_composes(tmp_path: Path) -> None:
    """hydra reports a YAML error as ~90 lines of stack trace; the recipes and the group CLI refuse it
    in one line naming the file and where."""
    (tmp_path / "mine" / "domain").mkdir(parents=True)
    (tmp_path / "mine" / "domain" / "bad.yaml").write_text("name: bad\nsize: [7\n")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    search = "hydra.searchpath=[file://mine]"
    for command in ([str(REPO / "recipes" / "sac.py"), "domain=bad", search, "run_dir=run"],
                    [str(REPO / "recipes" / "stacked.py"), "sac", "--member", "seed=0 run_dir=run", "--",
                     "domain=bad", search]):
        out = subprocess.run([sys.executable, *command], cwd=tmp_path, env=env, capture_output=True, text=True)
        assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert out.stderr.startswith("error: mine/domain/bad.yaml is not valid YAML (line 3, column 1)")
        assert not (tmp_path / "run").exists()
