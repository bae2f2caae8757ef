"""Cost of drawing n update batches from an EPS replay buffer: n ``sample()`` calls against one call.

A stacked group (``RunGroup(presample=True)``) draws a member's batches for all the updates
after one collection in one call; the buffer's reward transform (``r_A + lambda u_norm``, with
``u^_H`` evaluated on every sampled state-action) then runs once. Both are timed in this
process on the same buffer (the EPS recipe's default config, filled with random D1 steps), on
one thread, alternating rounds and keeping the best of each.

    python benchmarks/presample_cost.py [--updates 140] [--rounds 3]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig
from tensordict import TensorDictBase

from eps_torchrl.training.config import register_schema
from eps_torchrl.training.group import sample_batches

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"


def eps_recipe():
    """``recipes/eps_sac.py`` as a module (recipes are scripts, not package modules)."""
    spec = importlib.util.spec_from_file_location("recipe_eps_sac", REPO / "recipes" / "eps_sac.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def filled_eps_parts(overrides: list[str]) -> tuple[DictConfig, object, TensorDictBase]:
    """The EPS recipe's config (its default plus ``overrides``) and built run, its replay buffer
    filled by 200 random steps of 10 D1 envs, and those steps ``[10, 200]``."""
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose("eps_sac", overrides=["logger=none", f"run_dir={tempfile.mkdtemp()}", *overrides])
    built = eps_recipe().build(cfg)
    steps = built.setup.domain.make_env(10, 0).rollout(200, break_when_any_done=False).transpose(0, 1)
    built.run.buffer.extend(steps)
    return cfg, built.run, steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=140, help="updates after one collection (D1: 140)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/presample_cost.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    register_schema()
    _, parts, _ = filled_eps_parts([])
    n = args.updates
    one_by_one = one_call = float("inf")
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        for _ in range(n):
            parts.buffer.sample()
        one_by_one = min(one_by_one, time.perf_counter() - t0)
        t0 = time.perf_counter()
        sample_batches(parts.buffer, n)
        one_call = min(one_call, time.perf_counter() - t0)
    result = {"updates": n, "batch": parts.buffer.batch_size, "buffer_steps": len(parts.buffer),
              "ms_per_batch": {"one_call_per_update": round(one_by_one / n * 1e3, 3),
                               "one_call_for_all": round(one_call / n * 1e3, 3)},
              "ratio": round(one_by_one / one_call, 2)}
    print(json.dumps(result, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
