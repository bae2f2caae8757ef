"""Kill runs and the grid at random moments and inside every atomic write; rerun them as a user
(or the grid) would; nothing is lost and every result is what an uninterrupted run gives.

``tests/faults/sitecustomize.py`` kills a process at the n-th write of a named file, just
before or just after its rename; random kills are SIGKILLs at random times. After each kill
the run is rerun: resumed from ``checkpoints/last.pt`` if it has one, else started again
(the grid decides the same way). The counts are printed for the closing note.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from helpers import REPO, TINY_EPS, TINY_GRID, TINY_SAC

FAULTS = REPO / "tests" / "faults"
# eval.json fields that differ between two runs of the same numbers by construction
VOLATILE = {"wall_seconds", "peak_rss_mb"}
SAC_RUN = [*TINY_SAC[:-1], "frames=1200", "checkpoint_every=200", "logger=none", "threads=1"]
EPS_RUN = [*TINY_EPS, "frames=1200", "checkpoint_every=200", "threads=1"]
RECIPES = {"sac": (REPO / "recipes" / "sac.py", SAC_RUN), "eps": (REPO / "recipes" / "eps_sac.py", EPS_RUN)}
# (file, which write, before or after its rename): each checkpoint, and each output of the finish
WRITES = [("last.pt", 1, "before"), ("last.pt", 2, "after"), ("last.pt", 4, "before"),
          ("eval_trajectories.pt", 1, "before"), ("eval_trajectories.pt", 1, "after"),
          ("learning_curve.json", 1, "before"), ("learning_curves.png", 1, "after"), ("paths.png", 1, "after"),
          ("eval.json", 1, "before")]
EPS_WRITES = [("preferences.npz", 1, "before"), ("preferences.npz", 1, "after")]


def env(fault: str | None = None) -> dict[str, str]:
    paths = [str(FAULTS), str(REPO), os.environ.get("PYTHONPATH", "")]
    out = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in paths if p)}
    out.pop("EPS_FAULT", None)
    if fault:
        out["EPS_FAULT"] = fault
    return out


def command(recipe: str, run_dir: Path) -> list[str]:
    """The recipe call a user reruns: resume= when the folder holds a checkpoint."""
    script, overrides = RECIPES[recipe]
    cmd = [sys.executable, str(script), *overrides, f"run_dir={run_dir}"]
    last = run_dir / "checkpoints" / "last.pt"
    return [*cmd, f"resume={last}"] if last.is_file() and not (run_dir / "eval.json").is_file() else cmd


def finish(recipe: str, run_dir: Path) -> None:
    """Reruns until the run has finished (at most a few times)."""
    for _ in range(3):
        if (run_dir / "eval.json").is_file():
            return
        subprocess.run(command(recipe, run_dir), env=env(), capture_output=True, check=True, timeout=300)
    assert (run_dir / "eval.json").is_file()


def outcome(run_dir: Path) -> tuple[dict, dict[str, torch.Tensor]]:
    result = {k: v for k, v in json.loads((run_dir / "eval.json").read_text()).items() if k not in VOLATILE}
    actor = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=False)["updater"]["loss"]
    return result, actor


def assert_same(run_dir: Path, reference: Path) -> None:
    (result, actor), (want, want_actor) = outcome(run_dir), outcome(reference)
    assert result == want
    assert actor.keys() == want_actor.keys() and all(torch.equal(actor[k], want_actor[k]) for k in actor)
    assert not list(run_dir.rglob(".*.tmp")), "a temporary of a killed write was left behind"
    episodes = [torch.load(d / "eval_trajectories.pt", weights_only=False) for d in (run_dir, reference)]
    assert torch.equal(episodes[0]["next", "observation"], episodes[1]["next", "observation"])


@pytest.fixture(scope="module")
def references(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One uninterrupted run of each recipe."""
    root = tmp_path_factory.mktemp("reference")
    for recipe in RECIPES:
        finish(recipe, root / recipe)
    return {recipe: root / recipe for recipe in RECIPES}


@pytest.mark.slow
@pytest.mark.parametrize("recipe", sorted(RECIPES))
def test_a_kill_inside_each_atomic_write_loses_nothing(tmp_path: Path, references: dict[str, Path],
                                                       recipe: str) -> None:
    kills = 0
    for name, nth, when in WRITES + (EPS_WRITES if recipe == "eps" else []):
        run_dir = tmp_path / f"{name}_{nth}_{when}"
        killed = subprocess.run(command(recipe, run_dir), env=env(f"{name}:{nth}:{when}"),
                                capture_output=True, timeout=300)
        assert killed.returncode == -signal.SIGKILL, (name, nth, when, killed.stderr[-2000:])
        kills += 1
        finish(recipe, run_dir)
        assert_same(run_dir, references[recipe])
    print(f"\n{recipe}: {kills} kills inside atomic writes, every run identical to the uninterrupted one")


@pytest.mark.slow
@pytest.mark.parametrize("recipe, kills", [("sac", 10), ("eps", 14)])
def test_random_kills_lose_nothing(tmp_path: Path, references: dict[str, Path], recipe: str,
                                   kills: int) -> None:
    """SIGKILL at a random moment, rerun, again until ``kills`` kills landed, then let it finish."""
    rng = random.Random(kills)
    run_dir, done = tmp_path / "run", 0
    while done < kills:
        if (run_dir / "eval.json").is_file():  # finished before the kill: start a new one over it
            for path in sorted(run_dir.rglob("*"), reverse=True):
                path.unlink() if path.is_file() else path.rmdir()
        proc = subprocess.Popen(command(recipe, run_dir), env=env(), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(2.0, 9.0))
        if proc.poll() is None:
            proc.kill()
            done += 1
        proc.wait()
    finish(recipe, run_dir)
    assert_same(run_dir, references[recipe])
    print(f"\n{recipe}: {kills} random kills, the finished run identical to the uninterrupted one")


GRID = ("from pathlib import Path; import sys\n"
        "from eps_torchrl.reproduction import plan, run_local\n"
        "root = Path(sys.argv[1])\n"
        "runs = plan(['sac', 'expected', 'eps'], ['d1'], [0.0, 1.0], [0], root=root, extra=sys.argv[2:])\n"
        "run_local(runs, root)\n")


def grid(root: Path) -> list[str]:
    return [sys.executable, "-c", GRID, str(root), *TINY_GRID, "checkpoint_every=100", "logger=none"]


@pytest.mark.slow
def test_the_grid_killed_at_random_finishes_as_an_uninterrupted_grid(tmp_path: Path) -> None:
    """The whole grid process and its runs are killed at random times (and once inside a run's
    eval.json write); rerunning it finishes every run once, with the same results."""
    subprocess.run(grid(tmp_path / "whole"), env=env(), check=True, capture_output=True, timeout=600)
    runs = sorted(p.name for p in (tmp_path / "whole").iterdir() if (p / "eval.json").is_file())
    assert len(runs) == 4
    root, rng, kills = tmp_path / "killed", random.Random(0), 0
    first = subprocess.run(grid(root), env=env("eval.json:1:before"), capture_output=True, timeout=600)
    assert first.returncode != 0
    kills += 1
    while kills < 11:
        proc = subprocess.Popen(grid(root), env=env(), start_new_session=True, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(3.0, 12.0))
        if proc.poll() is not None:
            break  # the grid finished before this kill
        os.killpg(proc.pid, signal.SIGKILL)  # the grid and the run it is training
        proc.wait()
        kills += 1
    subprocess.run(grid(root), env=env(), check=True, capture_output=True, timeout=600)
    for name in runs:
        assert_same(root / name, tmp_path / "whole" / name)
    print(f"\ngrid: {kills} kills, every one of its {len(runs)} runs identical to the uninterrupted grid's")
