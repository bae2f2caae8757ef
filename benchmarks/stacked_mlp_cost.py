"""Forward + backward time of a 2x256 ReLU MLP at batch 256 for 1, 3, 5, 10 stacked copies.

The stacked copies are the ensemble layout the learners use (``EnsembleMLP``, one batched
matmul per layer); the time growing in proportion to the copies means the arithmetic, not
Python overhead, dominates, so stacking runs or members in one process saves little on a CPU.

    python benchmarks/stacked_mlp_cost.py [--threads 1] [--reps 200]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from eps_torchrl.modules.ensemble import EnsembleMLP


def ms_per_call(copies: int, reps: int, batch: int = 256) -> float:
    net = EnsembleMLP(4, 1, (256, 256), members=copies)
    x = torch.randn(batch, 4)

    def step() -> None:
        net.zero_grad(set_to_none=True)
        net(x).sum().backward()

    for _ in range(20):
        step()
    t0 = time.perf_counter()
    for _ in range(reps):
        step()
    return (time.perf_counter() - t0) / reps * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--reps", type=int, default=200)
    ap.add_argument("--copies", type=int, nargs="+", default=[1, 3, 5, 10])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/stacked_mlp_cost.json"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    ms = {c: round(ms_per_call(c, args.reps), 3) for c in args.copies}
    result = {"threads": args.threads, "batch": 256, "hidden": [256, 256], "ms_fwd_bwd": ms,
              "ratio_vs_one": {c: round(v / ms[args.copies[0]], 2) for c, v in ms.items()}}
    print(json.dumps(result, indent=2))
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
