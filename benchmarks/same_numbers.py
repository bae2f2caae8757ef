"""Do two checkouts give the same numbers? Trains one small run of every recipe path in each and
compares their eval.json key by key (time, memory and the paths of compared runs left out).

    git worktree add ../before <commit>
    python benchmarks/same_numbers.py ../before . --out benchmarks/results/same_numbers.json

A refactoring must leave every row identical; a change that is meant to alter results shows
where it does. Each checkout runs with its own package first on ``PYTHONPATH``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BASE = ["logger=none", "frames=4000", "eval.every=2000", "checkpoint_every=2000", "eval.episodes=20",
        "threads=1"]
PREFS = ["preferences.start_after=1000", "preferences.query_every=1000", "preferences.queries=300",
         "preferences.pairs_per_query=100", "preferences.candidates=300"]
HIGHWAY = ["domain=highway", "frames=300", "collect.frames_per_batch=100", "collect.num_envs=2",
           "collect.init_random_frames=100", "sac.hidden=[32,32]", "sac.batch_size=32", "sac.buffer_size=2000",
           "eval.episodes=2", "eval.every=300", "checkpoint_every=100", "logger=none", "threads=1"]
HIGHWAY_PREFS = ["preferences.start_after=100", "preferences.query_every=100", "preferences.queries=30",
                 "preferences.pairs_per_query=10", "preferences.candidates=20", "preferences.segment_length=5"]
SKIP = {"wall_seconds", "peak_rss_mb", "sac_run", "drlhp_run"}


def runs(out: Path) -> list[tuple[str, list[str], list[str]]]:
    """(name, command, run folders it writes) of each run, in order (later runs read earlier ones)."""
    o = str(out)
    return [
        ("sac_d1", ["sac.py", *BASE, "domain=d1", f"run_dir={o}/sac_d1"], ["sac_d1"]),
        ("expected_d3", ["sac.py", *BASE, "domain=d3", "world=human", "method=expected",
                         f"run_dir={o}/expected_d3"], ["expected_d3"]),
        ("eps_oracle_d2", ["eps_sac.py", *BASE, *PREFS, "domain=d2", "oracle=true", "lam=2",
                           f"run_dir={o}/eps_oracle_d2"], ["eps_oracle_d2"]),
        ("drlhp_d1", ["drlhp.py", *BASE, *PREFS, "domain=d1", f"run_dir={o}/drlhp_d1"], ["drlhp_d1"]),
        ("eps_unbiased_d1", ["eps_sac.py", *BASE, *PREFS, "domain=d1", "human=unbiased",
                             f"compare.sac_run={o}/sac_d1", f"run_dir={o}/eps_unbiased_d1"],
         ["eps_unbiased_d1"]),
        ("policy_shaping_d1", ["policy_shaping.py", "logger=none", "threads=1", "eval.episodes=20", "domain=d1",
                               f"sac_run={o}/sac_d1", f"drlhp_run={o}/drlhp_d1", f"run_dir={o}/ps_d1"],
         ["ps_d1"]),
        ("stacked_d4", ["stacked.py", "eps_sac", "--member", f"lam=0.5 run_dir={o}/st_a", "--member",
                        f"lam=2 seed=1 run_dir={o}/st_b", "--", *BASE, *PREFS, "domain=d4"], ["st_a", "st_b"]),
        ("eps_highway", ["eps_sac.py", *HIGHWAY, *HIGHWAY_PREFS, f"run_dir={o}/eps_highway"], ["eps_highway"]),
        ("expected_highway", ["sac.py", *HIGHWAY, "world=human", "method=expected", f"run_dir={o}/sac_highway"],
         ["sac_highway"]),
    ]


def train_all(checkout: Path, out: Path) -> dict[str, float]:
    """Trains every run in ``checkout``; returns each command's seconds."""
    env = {**os.environ, "PYTHONPATH": str(checkout.resolve())}
    seconds = {}
    for name, (script, *args), _ in runs(out):
        start = time.perf_counter()
        done = subprocess.run([sys.executable, str(checkout / "recipes" / script), *args], cwd=checkout,
                              env=env, capture_output=True, text=True)
        if done.returncode:
            raise SystemExit(f"{checkout}: {name} failed:\n{done.stderr[-2000:]}")
        seconds[name] = round(time.perf_counter() - start, 1)
        print(f"{checkout}: {name} {seconds[name]} s", flush=True)
    return seconds


def compare(a: Path, b: Path) -> list[dict]:
    rows = []
    for name, _, folders in runs(a):
        for folder in folders:
            x, y = (json.loads((root / folder / "eval.json").read_text()) for root in (a, b))
            for d in (x, y):
                d.get("stacked_group", {}).pop("checkpoint", None)
            keys = sorted((set(x) | set(y)) - SKIP)
            rows.append({"run": folder, "of": name, "keys": len(keys),
                         "differ": {k: [x.get(k), y.get(k)] for k in keys if x.get(k) != y.get(k)}})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before", type=Path, help="a checkout (e.g. a git worktree of the older commit)")
    ap.add_argument("after", type=Path, help="the checkout to compare with it")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/same_numbers.json"))
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="same_numbers_"))
    sides = (("before", args.before), ("after", args.after))
    seconds = {side: train_all(root, work / side) for side, root in sides}
    rows = compare(work / "before", work / "after")
    for r in rows:
        print(f"{r['run']}: {r['keys']} keys, " + ("identical" if not r["differ"] else f"differ {r['differ']}"))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"rows": rows, "seconds": seconds,
                                    "identical": all(not r["differ"] for r in rows)}, indent=1) + "\n")


if __name__ == "__main__":
    main()
