"""The grid on a real Ray cluster (a head and two worker nodes on this machine), the worker
node training a run killed mid-run: the grid finishes, every run once, with the local grid's
results."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from helpers import REPO, TINY_GRID

ray = pytest.importorskip("ray", reason="the reproduce extra: pip install -e '.[reproduce]'")
from ray.cluster_utils import Cluster  # noqa: E402

VOLATILE = {"wall_seconds", "peak_rss_mb"}
DRIVER = ("import sys; from pathlib import Path\n"
          "from eps_torchrl.reproduction import plan\n"
          "from eps_torchrl.reproduction.grid import run_local, run_on_ray\n"
          "root, address = Path(sys.argv[1]), sys.argv[2]\n"
          "runs = plan(['sac', 'expected', 'eps'], ['d1'], [0.0, 1.0, 2.0], [0, 1], root=root,\n"
          "            extra=sys.argv[3:])\n"
          "(run_local(runs, root) if address == 'local' else run_on_ray(runs, root, address=address))\n"
          "print('grid finished', flush=True)\n")


def grid(root: Path, address: str) -> list[str]:
    return [sys.executable, "-c", DRIVER, str(root), address, *TINY_GRID, "frames=4000", "eval.every=1000",
            "checkpoint_every=100", "logger=none"]


def training_worker(run_dir: Path) -> int:
    """The pid of the Ray worker whose recipe process is training ``run_dir``."""
    for proc in Path("/proc").iterdir():
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if proc.name.isdigit() and f"run_dir={run_dir}".encode() in argv:
            return int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])  # its parent
    raise AssertionError(f"no process trains {run_dir}")


def outcome(run_dir: Path) -> tuple[dict, dict]:
    result = {k: v for k, v in json.loads((run_dir / "eval.json").read_text()).items() if k not in VOLATILE}
    return result, torch.load(run_dir / "checkpoints" / "last.pt", weights_only=False)["updater"]["loss"]


@pytest.mark.slow
def test_the_grid_survives_a_killed_worker_node_and_matches_the_local_grid(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    subprocess.run(grid(tmp_path / "local", "local"), env=env, check=True, capture_output=True, timeout=900)
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})  # tasks run on the workers
    try:
        doomed = cluster.add_node(num_cpus=1)  # at first the only node with a CPU: the first run is on it
        cluster.wait_for_nodes()
        root = tmp_path / "cluster"
        proc = subprocess.Popen(grid(root, cluster.address), env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        first = root / "sac_d1_seed0"
        deadline = time.time() + 600
        while not (first / "checkpoints" / "last.pt").is_file() and time.time() < deadline:
            time.sleep(0.05)
        assert not (first / "eval.json").is_file(), "the first run should still be training"
        worker = training_worker(first)
        cluster.remove_node(doomed, allow_graceful=False)  # its raylet dies
        os.kill(worker, signal.SIGKILL)  # and its worker, as a node failure kills them: the run dies too
        cluster.add_node(num_cpus=1)  # the task waits for it, then runs again there
        out, _ = proc.communicate(timeout=900)
        assert proc.returncode == 0 and "grid finished" in out, out[-3000:]
    finally:
        cluster.shutdown()
    local = sorted(p.name for p in (tmp_path / "local").iterdir() if (p / "eval.json").is_file())
    assert len(local) == 10 and sorted(p.name for p in root.iterdir() if p.is_dir()) == local
    for name in local:
        (got, actor), (want, want_actor) = outcome(root / name), outcome(tmp_path / "local" / name)
        assert got == want, name
        assert all(torch.equal(actor[k], want_actor[k]) for k in actor), name
    assert all(json.loads((root / n / "eval.json").read_text())["frames"] == 4000 for n in local)
    # the run on the removed node was started again (it resumed from its checkpoint)
    starts = {n: (root / f"{n}.log").read_text().count("\n--- ") + 1 for n in local}  # the grid's attempt lines
    resumed = [n for n in local if "resume=" in (root / f"{n}.log").read_text()]
    assert sum(starts.values()) == len(local) + 1 and resumed and resumed[0].startswith("sac_"), starts
