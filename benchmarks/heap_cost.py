"""What keeping freed memory in the heap (``eps_torchrl.utils.heap``) saves per SAC update.

glibc's setting cannot be undone inside a process, so each arm runs in a fresh subprocess: the
grid's update (a stacked group of ``--members`` 2x256 runs, bf16, fused Adam) and the recipe's
own one-run update, each with and without ``keep_freed_memory()``. Rounds alternate the arms so
machine noise hits them alike; it reports each arm's per-round ms per update, the minor page
faults per update (``getrusage``), and the ratio of the medians.

    python benchmarks/heap_cost.py [--rounds 5] [--updates 100] [--members 5]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ARMS = ("stacked_default", "stacked_keep", "recipe_default", "recipe_keep")


def measure(arm: str, updates: int, members: int, warmup: int = 20) -> dict[str, float]:
    """Times ``updates`` updates of one arm in this (fresh) process."""
    import torch
    from sac_update import OBS, random_batches
    from stacked_sac_cost import stacked_batches, stacked_updater

    from eps_torchrl.envs import make_navigation
    from eps_torchrl.training import SACUpdater, make_sac_loss
    from eps_torchrl.utils.heap import keep_freed_memory

    applied = keep_freed_memory() if arm.endswith("_keep") else False
    torch.set_num_threads(1)
    torch.manual_seed(0)
    spec = make_navigation("d1").action_spec_unbatched
    if arm.startswith("stacked"):
        update = stacked_updater(members, 256, spec, bf16=True, fused=True)
        batches = stacked_batches(members, warmup + updates)
    else:
        update = SACUpdater(make_sac_loss(OBS, spec, hidden=(256, 256), obs_range=(-1.0, 1.0)))
        batches = random_batches(warmup + updates)
    for b in batches[:warmup]:
        update(b)
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    t0 = time.perf_counter()
    for b in batches[warmup:]:
        update(b)
    ms = (time.perf_counter() - t0) / updates * 1e3
    faults = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults) / updates
    return {"ms_per_update": ms, "minor_faults_per_update": faults, "applied": applied}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--updates", type=int, default=100)
    ap.add_argument("--members", type=int, default=5)
    ap.add_argument("--arm", choices=ARMS, help=argparse.SUPPRESS)  # one measurement (subprocess)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/heap_cost.json"))
    args = ap.parse_args()
    if args.arm:
        print(json.dumps(measure(args.arm, args.updates, args.members)))
        return
    here = Path(__file__).resolve().parent
    paths = [str(here), str(here.parent), os.environ.get("PYTHONPATH")]  # this checkout's package
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, paths))}
    rounds: dict[str, list[dict]] = {arm: [] for arm in ARMS}
    load_before = os.getloadavg()[0]
    for r in range(args.rounds):
        for arm in ARMS if r % 2 == 0 else ARMS[::-1]:
            out = subprocess.run([sys.executable, __file__, "--arm", arm, "--updates", str(args.updates),
                                  "--members", str(args.members)], env=env, check=True,
                                 capture_output=True, text=True).stdout
            rounds[arm].append(json.loads(out.strip().splitlines()[-1]))
            print(arm, rounds[arm][-1], flush=True)
    median = {arm: statistics.median(m["ms_per_update"] for m in ms) for arm, ms in rounds.items()}
    result = {
        "members": args.members, "updates": args.updates, "rounds": args.rounds, "threads": 1,
        "load_average_1min": {"before": round(load_before, 2), "after": round(os.getloadavg()[0], 2)},
        "ms_per_update": {arm: [round(m["ms_per_update"], 2) for m in ms] for arm, ms in rounds.items()},
        "minor_faults_per_update": {arm: statistics.median(m["minor_faults_per_update"] for m in ms)
                                    for arm, ms in rounds.items()},
        "applied": {arm: ms[0]["applied"] for arm, ms in rounds.items()},
        "median_ms_per_update": {arm: round(v, 2) for arm, v in median.items()},
        "speedup": {kind: round(median[f"{kind}_default"] / median[f"{kind}_keep"], 2)
                    for kind in ("stacked", "recipe")},
    }
    print(json.dumps(result, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
