"""The reproduction grid's floor on this machine: its SAC updates alone, at the stacked step's best cost.

The grid is several thousand SAC updates for each of its runs, and on a CPU they are most of
its time. This counts the grid's run-updates from the grid's own plan and grouping
(``eps_torchrl.reproduction.grid``: the runs, and the groups ``--stack --stack-seeds
--stack-sweep-seeds`` trains them in, with and without ``--stack-domains``), times the library's stacked step
(``StackedSACUpdater``, fused Adam, bf16 where the CPU has it, as ``--bf16`` trains) at each
group size with ``--cores`` copies running at once (one thread each, as the grid runs them),
and reports the hours those updates take on those cores with nothing else done: collection,
preference fits, evaluation and checkpoints all come on top. A floor above the grid's time
target says the target cannot be met at these settings on this machine by overhead cuts.

    python benchmarks/grid_floor.py [--cores 2] [--updates 60] [--out benchmarks/results/grid_floor.json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from collections import Counter
from importlib import resources
from pathlib import Path

import torch
from omegaconf import OmegaConf
from sac_update import BATCH
from stacked_sac_cost import ms_per_call, stacked_batches, stacked_updater

from eps_torchrl.envs import make_navigation
from eps_torchrl.reproduction.grid import METHODS, RECIPES, plan, tasks
from eps_torchrl.training.config import CollectConfig, SACConfig
from eps_torchrl.utils import keep_freed_memory
from eps_torchrl.utils.cpu import cpu_record, resolve_bf16

TRAINED = ("sac", "expected", "drlhp", "eps", "eps_oracle", "eps_unbiased")  # policy shaping trains nothing


def default_frames() -> int:
    """The trained recipes' default budget, read from their configs (one budget for all)."""
    budgets = {name: OmegaConf.load(Path(str(resources.files("eps_torchrl.configs"))) / f"{name}.yaml").frames
               for name in sorted({RECIPES[m] for m in TRAINED})}
    if len(set(budgets.values())) != 1:
        raise ValueError(f"the trained recipes' budgets differ ({budgets}); this floor assumes one")
    return next(iter(budgets.values()))


def updates_per_run(frames: int) -> int:
    """A run's SAC updates at the recipes' defaults: one per frame once ``init_random_frames`` are in."""
    collect, sac = CollectConfig(), SACConfig()
    batches = range(collect.frames_per_batch, frames + 1, collect.frames_per_batch)
    return sum(round(collect.frames_per_batch * sac.updates_per_frame)
               for f in batches if f >= collect.init_random_frames)


def group_sizes(domains: list[str], seeds: list[int], stack_domains: bool) -> Counter:
    """How many runs train in groups of each size, in the grid's stacked arrangement."""
    runs = [r for r in plan(METHODS, domains, seeds=seeds) if r.method in TRAINED]
    grouped = tasks(runs, stack=True, stack_seeds=True, sweep_seeds=True, stack_domains=stack_domains)
    return Counter(len(t.runs) for t in grouped for _ in t.runs)


def _time_step(args: tuple[int, int, int, bool, int]) -> float:
    """One process's ms per run-update of a K-member stacked step (one thread)."""
    runs, updates, warmup, bf16, seed = args
    keep_freed_memory()
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    spec = make_navigation("d1").action_spec_unbatched
    step = stacked_updater(runs, 256, spec, bf16, fused=True)
    return ms_per_call(step, stacked_batches(runs, updates + warmup, seed), warmup) / runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domains", nargs="+", default=["d1", "d2", "d3", "d4"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--cores", type=int, default=2, 
                    help="copies timed at once (the grid keeps every core busy)")
    ap.add_argument("--updates", type=int, default=60)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3, help="best of this many timings per group size")
    ap.add_argument("--bf16", choices=["auto", "on", "off"], default="auto")
    ap.add_argument("--target-hours", type=float, default=3.0)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/grid_floor.json"))
    args = ap.parse_args()
    bf16 = resolve_bf16(args.bf16)
    arrangements = {name: group_sizes(args.domains, args.seeds, stack_domains)
                    for name, stack_domains in (("per_domain", False), ("stack_domains", True))}
    per_run = updates_per_run(default_frames())
    ms: dict[int, list[float]] = {}
    with mp.get_context("spawn").Pool(args.cores) as pool:
        for _ in range(args.rounds):  # alternate the sizes so machine noise hits each alike
            for k in sorted(set().union(*arrangements.values())):
                t = pool.map(_time_step, [(k, args.updates, args.warmup, bf16, c) for c in range(args.cores)])
                if k not in ms or sum(t) < sum(ms[k]):
                    ms[k] = t
    result = {
        "cpu": cpu_record(), "bf16": bf16, "batch": BATCH, "width": 256, "cores": args.cores,
        "when": time.strftime("%Y-%m-%d %H:%M:%S"),
        "domains": args.domains, "seeds": args.seeds, "updates_per_run": per_run,
        "ms_per_run_update_each_process": {k: [round(x, 3) for x in v] for k, v in sorted(ms.items())},
        "target_hours": args.target_hours,
    }
    for name, sizes in arrangements.items():
        core_seconds = {k: n * per_run * (sum(ms[k]) / len(ms[k])) / 1e3 for k, n in sizes.items()}
        floor_hours = sum(core_seconds.values()) / args.cores / 3600
        result[name] = {
            "runs_by_group_size": dict(sorted(sizes.items())),
            "sac_core_seconds_by_group_size": {k: round(v) for k, v in sorted(core_seconds.items())},
            "floor_hours_on_these_cores": round(floor_hours, 2),
            "floor_share_of_target": round(floor_hours / args.target_hours, 2)}
    print(json.dumps(result, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
