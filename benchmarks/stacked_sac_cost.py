"""Cost of one SAC update per run when K runs share one stacked update, at two net widths.

The question is whether training several seeds or lambdas in one process (stacked
parameters) would make the reproduction grid fast enough. Per width it times, in this
process and on the same kind of batches:

- the recipe's update (TorchRL ``SACLoss`` + Adam + Polyak, one run per call), and
- ``eps_torchrl.training.stacked_sac.StackedSACUpdater`` over K recipe updaters (the update
  ``recipes/stacked.py`` and ``reproduce.py --stack`` train with; at K=1 it is bit for bit
  the recipe's update), for each K in ``--runs``.

It reports milliseconds per *run*-update (a stacked call's time / K), with the CPU it ran on
(``eps_torchrl.utils.cpu.cpu_record``) and a bare batched matmul's GFLOP/s in fp32 and bf16
(bf16 pays only on CPUs with bf16 instructions). With ``--bf16`` it also
times each stacked update under CPU autocast to bfloat16 (fp32 weights and Adam; the matmuls
in bf16, which CPUs with AMX or AVX512-BF16 run several times faster). With ``--fused`` it
also times each stacked update with PyTorch's fused Adam (what ``RunGroup`` trains with).

With ``--matmuls`` it records every matrix product one stacked update runs (forward and
backward, at their shapes, strides and dtypes, bf16 under autocast), replays them alone, and
reports the update's time over theirs (``step_over_matmuls``), with the largest K's update
split by operator into matmuls, Adam, other kernels and the Python between them.

With ``--keep-freed-memory`` it first calls ``eps_torchrl.utils.keep_freed_memory()``, as every
recipe does (without it glibc's page faults weigh on the larger K; ``heap_cost.py``).

    python benchmarks/stacked_sac_cost.py [--widths 64 256] [--runs 1 5 15] [--threads 1] [--bf16] [--fused]
        [--keep-freed-memory] [--matmuls]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import torch
from sac_update import BATCH, OBS, random_batches
from torch.profiler import ProfilerActivity, profile
from torch.utils._python_dispatch import TorchDispatchMode

from eps_torchrl.envs import make_navigation
from eps_torchrl.training import SACUpdater, make_sac_loss
from eps_torchrl.training.stacked_sac import StackedSACUpdater
from eps_torchrl.utils import keep_freed_memory
from eps_torchrl.utils.cpu import cpu_record


def stacked_updater(runs: int, width: int, spec, bf16: bool, fused: bool = False) -> StackedSACUpdater:
    """The library's stacked update over ``runs`` fresh recipe updaters."""
    members = [SACUpdater(make_sac_loss(OBS, spec, hidden=(width, width), obs_range=(-1.0, 1.0)))
               for _ in range(runs)]
    return StackedSACUpdater(members, bf16=bf16, fused_adam=fused)


def stacked_batches(runs: int, n: int, seed: int = 0) -> list[list]:
    """``n`` steps of ``runs`` independent batches (one per member)."""
    per_run = [random_batches(n, seed + k) for k in range(runs)]
    return [[per_run[k][i] for k in range(runs)] for i in range(n)]


def ms_per_call(fn, batches: list, warmup: int) -> float:
    for b in batches[:warmup]:
        fn(b)
    t0 = time.perf_counter()
    for b in batches[warmup:]:
        fn(b)
    return (time.perf_counter() - t0) / (len(batches) - warmup) * 1e3


def bmm_gflops(dtype: torch.dtype, repeats: int = 100) -> float:
    """GFLOP/s of a bare ``[10, 256, 256]`` batched matmul: what this CPU's kernels give the update."""
    a, b = torch.randn(10, 256, 256, dtype=dtype), torch.randn(10, 256, 256, dtype=dtype)
    for _ in range(10):
        torch.bmm(a, b)
    t0 = time.perf_counter()
    for _ in range(repeats):
        torch.bmm(a, b)
    return round(10 * 2 * 256 ** 3 * repeats / (time.perf_counter() - t0) / 1e9, 1)


MATMULS = {torch.ops.aten.mm.default, torch.ops.aten.addmm.default, torch.ops.aten.bmm.default,
           torch.ops.aten.baddbmm.default}


class RecordMatmuls(TorchDispatchMode):
    """Notes each matrix product below autograd and autocast (so backward's and bf16's too)."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func in MATMULS:
            shape = [(tuple(a.shape), a.stride(), a.dtype) if isinstance(a, torch.Tensor) else a for a in args]
            self.calls.append((func, shape, dict(kwargs or {})))
        return func(*args, **(kwargs or {}))


def replay_matmuls_ms(calls: list[tuple], repeats: int = 20) -> float:
    """Milliseconds the recorded products take alone, on random operands of the same layout."""
    def operand(desc):
        if not isinstance(desc, tuple):
            return desc
        size, stride, dtype = desc
        storage = 1 + sum((n - 1) * st for n, st in zip(size, stride, strict=True))
        return torch.randn(storage).to(dtype).as_strided(size, stride)
    ready = [(func, [operand(d) for d in shape], kwargs) for func, shape, kwargs in calls]
    for func, args, kwargs in ready:  # warm-up
        func(*args, **kwargs)
    t0 = time.perf_counter()
    for _ in range(repeats):
        for func, args, kwargs in ready:
            func(*args, **kwargs)
    return (time.perf_counter() - t0) / repeats * 1e3


def record_matmuls(fn, batches: list) -> list[tuple]:
    fn(batches[0])
    with RecordMatmuls() as rec:
        fn(batches[1])
    return rec.calls


def split_by_operator(fn, batches: list) -> dict[str, object]:
    """Per-update milliseconds in matmuls, Adam and the other kernels (profiler self time), the
    wall left over (Python, autograd bookkeeping and dispatch between kernels), and the other
    kernels that cost most."""
    for b in batches[:3]:
        fn(b)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        t0 = time.perf_counter()
        for b in batches[3:]:
            fn(b)
        wall = time.perf_counter() - t0
    n = len(batches) - 3
    parts = {"matmuls": 0.0, "adam": 0.0, "other_kernels": 0.0}
    others: dict[str, float] = {}
    matmul_names = {f"aten::{op.__name__.split('.')[0]}" for op in MATMULS}
    for event in prof.key_averages():
        ms = event.self_cpu_time_total / 1e3 / n
        if event.key in matmul_names:
            parts["matmuls"] += ms
        elif "adam" in event.key.lower():
            parts["adam"] += ms
        elif event.key.startswith("aten::"):
            parts["other_kernels"] += ms
            others[event.key] = ms
    parts["wall"] = wall / n * 1e3
    parts["python_and_dispatch"] = parts["wall"] - sum(v for k, v in parts.items() if k != "wall")
    top = dict(sorted(others.items(), key=lambda kv: -kv[1])[:6])
    return {**{k: round(v, 3) for k, v in parts.items()},
            "costliest_other_kernels": {k: round(v, 3) for k, v in top.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--widths", type=int, nargs="+", default=[64, 256])
    ap.add_argument("--runs", type=int, nargs="+", default=[1, 5, 15])
    ap.add_argument("--updates", type=int, default=60)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds; best of each kept")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--bf16", action="store_true", help="also time the stacked updates in bf16 autocast")
    ap.add_argument("--fused", action="store_true", help="also time the stacked updates with fused Adam")
    ap.add_argument("--matmuls", action="store_true",
                    help="also time each stacked update's matrix products alone (step_over_matmuls)")
    ap.add_argument("--keep-freed-memory", action="store_true",
                    help="keep freed memory in the heap, as the recipes do")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/stacked_sac_cost.json"))
    args = ap.parse_args()
    kept = keep_freed_memory() if args.keep_freed_memory else False
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    spec = make_navigation("d1").action_spec_unbatched
    n = args.updates + args.warmup
    recipe_batches = random_batches(n)
    candidates = {}  # name -> (update fn, batches, runs per call)
    for width in args.widths:
        updater = SACUpdater(make_sac_loss(OBS, spec, hidden=(width, width), obs_range=(-1.0, 1.0)))
        candidates[f"recipe_w{width}"] = (updater, recipe_batches, 1)
        for runs in args.runs:
            batches = stacked_batches(runs, n)
            for bf16 in (False, True) if args.bf16 else (False,):
                for fused in (False, True) if args.fused else (False,):
                    name = f"stacked_w{width}_k{runs}" + "_bf16" * bf16 + "_fused" * fused
                    candidates[name] = (stacked_updater(runs, width, spec, bf16, fused), batches, runs)
    load_before = os.getloadavg()[0]  # other work on the machine, recorded beside the timings
    products = {name: record_matmuls(fn, data) for name, (fn, data, _) in candidates.items()
                if args.matmuls and name.startswith("stacked")}
    best = {k: float("inf") for k in candidates}
    alone = {k: float("inf") for k in products}
    ratios: dict[str, list[float]] = {k: [] for k in products}
    for _ in range(args.rounds):  # alternate so machine noise hits every candidate alike
        for name, (fn, data, runs) in candidates.items():
            step = ms_per_call(fn, data, args.warmup) / runs
            best[name] = min(best[name], step)
            if name in products:  # the products alone right after the step, so both see one machine
                ms = replay_matmuls_ms(products[name]) / runs
                alone[name] = min(alone[name], ms)
                ratios[name].append(step / ms)
    matmuls: dict[str, dict] = {}
    if args.matmuls:
        for name in products:
            matmuls[name] = {"ms_matmuls_per_run_update": round(alone[name], 3),
                             "step_over_matmuls": round(best[name] / alone[name], 2),
                             "step_over_matmuls_per_round": [round(r, 2) for r in ratios[name]]}
        k_max = max(runs for name, (_, _, runs) in candidates.items() if name.startswith("stacked"))
        for name, (fn, data, runs) in candidates.items():  # the largest K, fp32 and bf16
            if runs == k_max and (args.fused == name.endswith("_fused")):
                matmuls["split_of_" + name + "_ms_per_call"] = split_by_operator(fn, data[:20])
    reference = f"recipe_w{max(args.widths)}"
    result = {
        "cpu": cpu_record(), "threads": args.threads, "batch": BATCH, "bf16": args.bf16, "fused": args.fused,
        "keep_freed_memory": kept,
        "load_average_1min": {"before": round(load_before, 2), "after": round(os.getloadavg()[0], 2)},
        "widths": args.widths, "runs": args.runs,
        "bmm_gflops": {"fp32": bmm_gflops(torch.float32), "bf16": bmm_gflops(torch.bfloat16)},
        "ms_per_run_update": {k: round(v, 3) for k, v in best.items()},
        f"speedup_vs_{reference}": {k: round(best[reference] / v, 2) for k, v in best.items()},
    }
    if matmuls:
        result["matmuls_alone"] = matmuls
    print(json.dumps(result, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
