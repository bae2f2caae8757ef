"""Cost of one SAC update per run when K runs share one stacked update, at two net widths.

The question is whether training several seeds or lambdas in one process (stacked
parameters) would make the reproduction grid fast enough. Per width it times, in this
process and on the same kind of batches:

- the recipe's update (TorchRL ``SACLoss`` + Adam + Polyak, one run per call), and
- a hand-written SAC update over K stacked runs (``StackedLinear`` nets, one ``log_alpha``
  per run; the arithmetic of ``sac_update.PlainSAC``), for each K in ``--runs``.

It reports milliseconds per *run*-update (a stacked call's time / K). Timing only: the
stacked update averages the losses over runs, which scales each run's gradients by 1/K
(Adam removes most of that) and is not the recipe's update. With ``--bf16`` it also times
each stacked update under CPU autocast to bfloat16 (fp32 weights and Adam; the matmuls in
bf16, which CPUs with AMX or AVX512-BF16 run several times faster); timing only, its
learning is not checked.

    python benchmarks/stacked_sac_cost.py [--widths 64 256] [--runs 1 5 15] [--threads 1] [--bf16]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import torch
from sac_update import ACT, BATCH, OBS, PlainSAC, random_batches
from torch import nn

from eps_torchrl.envs import make_navigation
from eps_torchrl.modules.ensemble import StackedLinear
from eps_torchrl.training import SACUpdater, make_sac_loss


def stacked_mlp(runs: int, i: int, o: int, width: int) -> nn.Sequential:
    return nn.Sequential(StackedLinear(runs, i, width), nn.ReLU(), StackedLinear(runs, width, width),
                         nn.ReLU(), StackedLinear(runs, width, o))


class StackedPlainSAC(PlainSAC):
    """``PlainSAC`` on ``[runs, batch]`` inputs: every net and ``log_alpha`` has one copy per run."""

    def __init__(self, runs: int, width: int) -> None:
        super().__init__()
        self.actor = stacked_mlp(runs, OBS, 2 * ACT, width)
        self.q = nn.ModuleList([stacked_mlp(runs, OBS + ACT, 1, width) for _ in range(2)])
        self.q_target = nn.ModuleList([stacked_mlp(runs, OBS + ACT, 1, width) for _ in range(2)])
        self.q_target.load_state_dict(self.q.state_dict())
        self.log_alpha = nn.Parameter(torch.zeros(runs, 1))
        params = [*self.actor.parameters(), *self.q.parameters(), self.log_alpha]
        self.opt = torch.optim.Adam(params, lr=3e-4)


def stacked_batches(runs: int, n: int, seed: int = 0) -> list[dict[str, torch.Tensor]]:
    """``n`` batches of ``[runs, BATCH]`` transitions (one independent batch per run)."""
    per_run = [random_batches(n, seed + k) for k in range(runs)]
    out = []
    for i in range(n):
        tds = [per_run[k][i] for k in range(runs)]
        out.append({"obs": torch.stack([t["observation"] for t in tds]),
                    "action": torch.stack([t["action"] for t in tds]),
                    "next_obs": torch.stack([t["next", "observation"] for t in tds]),
                    "reward": torch.stack([t["next", "reward"][:, 0] for t in tds]),
                    "done": torch.stack([t["next", "done"][:, 0].float() for t in tds])})
    return out


def in_bf16(update):
    """``update`` under CPU autocast to bfloat16."""
    def run(batch):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            update(batch)
    return run


def ms_per_call(fn, batches: list, warmup: int) -> float:
    for b in batches[:warmup]:
        fn(b)
    t0 = time.perf_counter()
    for b in batches[warmup:]:
        fn(b)
    return (time.perf_counter() - t0) / (len(batches) - warmup) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--widths", type=int, nargs="+", default=[64, 256])
    ap.add_argument("--runs", type=int, nargs="+", default=[1, 5, 15])
    ap.add_argument("--updates", type=int, default=60)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds; best of each kept")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--bf16", action="store_true", help="also time the stacked updates in bf16 autocast")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/stacked_sac_cost.json"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    spec = make_navigation("d1").action_spec_unbatched
    n = args.updates + args.warmup
    recipe_batches = random_batches(n)
    candidates = {}  # name -> (update fn, batches, runs per call)
    for width in args.widths:
        updater = SACUpdater(make_sac_loss(OBS, spec, hidden=(width, width)))
        candidates[f"recipe_w{width}"] = (updater, recipe_batches, 1)
        for runs in args.runs:
            sac = StackedPlainSAC(runs, width)
            batches = stacked_batches(runs, n)
            candidates[f"stacked_w{width}_k{runs}"] = (sac.update, batches, runs)
            if args.bf16:
                candidates[f"stacked_w{width}_k{runs}_bf16"] = (in_bf16(StackedPlainSAC(runs, width).update),
                                                                batches, runs)
    load_before = os.getloadavg()[0]  # other work on the machine, recorded beside the timings
    best = {k: float("inf") for k in candidates}
    for _ in range(args.rounds):  # alternate so machine noise hits every candidate alike
        for name, (fn, data, runs) in candidates.items():
            best[name] = min(best[name], ms_per_call(fn, data, args.warmup) / runs)
    reference = f"recipe_w{max(args.widths)}"
    result = {
        "threads": args.threads, "batch": BATCH, "bf16": args.bf16,
        "load_average_1min": {"before": round(load_before, 2), "after": round(os.getloadavg()[0], 2)},
        "widths": args.widths, "runs": args.runs,
        "ms_per_run_update": {k: round(v, 3) for k, v in best.items()},
        f"speedup_vs_{reference}": {k: round(best[reference] / v, 2) for k, v in best.items()},
    }
    print(json.dumps(result, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
