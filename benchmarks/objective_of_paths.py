"""What a finished EPS run's own reshaped reward pays for other runs' paths.

Rebuilds RUN's final ``r~ = r_A + lambda u_norm`` (its oracle ``u_H`` or learned ``u^_H``, its
saved normaliser, its bound) and scores the evaluation episodes of each PATHS run with it:
the discounted ``r~`` (SAC's gamma) beside the discounted ``r_A``. Where a path RUN never took
scores higher than RUN's own, RUN failed to find it (exploration); where RUN's own scores
highest, its objective prefers where it went. Also counts RUN's goal arrivals and pit falls
in its replay buffer (every transition it trained on).

    python benchmarks/objective_of_paths.py runs/grid_full/runs/eps_oracle_d1_lam3_seed0 \
        runs/grid_full/runs/eps_oracle_d1_lam3_seed0 runs/grid_full/runs/sac_d1_seed0
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import tempfile
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from eps_torchrl.evaluation.rollouts import load_trajectories
from eps_torchrl.training.checkpoint import load_checkpoint, restore_replay_buffer
from eps_torchrl.training.config import register_schema
from eps_torchrl.training.trained import preference_state
from eps_torchrl.transforms import ReshapedReward

REPO = Path(__file__).resolve().parents[1]


def eps_recipe():
    """``recipes/eps_sac.py`` as a module (recipes are scripts, not package modules)."""
    spec = importlib.util.spec_from_file_location("recipe_eps_sac", REPO / "recipes" / "eps_sac.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_objective(run: Path) -> tuple[ReshapedReward, float, dict[str, Any], dict[str, int]]:
    """RUN's reshaped reward as its recipe builds it, with its final ``u^_H`` and normaliser loaded
    (the ``r~`` its replay buffer computed), SAC's gamma, its config and the goal arrivals and pit
    falls among its buffer's transitions."""
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    cfg = OmegaConf.create(state["config"])
    if cfg.method != "eps" or cfg.domain.name not in ("d1", "d2", "d3", "d4"):
        raise ValueError(f"{run} is a {cfg.method} run on {cfg.domain.name}; allowed: an EPS run on d1-d4")
    register_schema()
    fresh = {"run_dir": tempfile.mkdtemp(), "logger": {"backend": "none"}, "resume": None}
    rebuilt = OmegaConf.merge(cfg, fresh)
    built = eps_recipe().build(rebuilt)
    learner, saved = built.run.preferences, preference_state(state)
    if learner.model is not None:
        learner.model.load_state_dict(saved)
    learner.shaping.normalizer.load_state_dict(saved["normalizer"])
    storage = restore_replay_buffer(state).storage
    data = storage[: storage.shape[0]].reshape(-1)
    events = {"buffer_transitions": int(data.shape[0]),
              "buffer_goal_arrivals": int(data["next", "success"].sum()),
              "buffer_pit_falls": int(data["next", "pit"].sum())}
    return learner.shaping, float(cfg.sac.gamma), OmegaConf.to_container(cfg), events


@torch.no_grad()
def score_paths(shaping: ReshapedReward, gamma: float, paths_run: Path, episodes: int = 20) -> dict[str, Any]:
    """Mean discounted ``r~`` and ``r_A`` of the first ``episodes`` evaluation episodes of ``paths_run``."""
    ep = load_trajectories(paths_run / "eval_trajectories.pt")[:episodes]
    mask = ep["mask"]
    flat = ep.reshape(-1)
    shaped = shaping.shaped_reward(flat).reshape(mask.shape)
    task = ep["next", "reward"].reshape(mask.shape)
    discount = gamma ** torch.arange(mask.shape[-1], dtype=shaped.dtype)
    return {"paths_of": paths_run.name, "episodes": int(mask.shape[0]),
            "discounted_r_tilde": ((shaped * mask) * discount).sum(-1).mean().item(),
            "discounted_task_reward": ((task * mask) * discount).sum(-1).mean().item(),
            "length": mask.sum(-1).float().mean().item()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="the EPS run whose r~ scores the paths")
    ap.add_argument("paths", nargs="+", type=Path, help="runs whose evaluation episodes are scored")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    torch.manual_seed(0)
    shaping, gamma, cfg, events = run_objective(args.run)
    print(f"{args.run.name}: lambda {cfg['lam']:g}, oracle {cfg['oracle']}, bound {shaping.bound}, "
          f"gamma {gamma}; its buffer: {events['buffer_goal_arrivals']} goal arrivals, "
          f"{events['buffer_pit_falls']} pit falls in {events['buffer_transitions']} transitions")
    rows = [score_paths(shaping, gamma, run) for run in args.paths]
    for r in rows:
        print(f"  paths of {r['paths_of']}: discounted r~ {r['discounted_r_tilde']:+.1f}, discounted r_A "
              f"{r['discounted_task_reward']:+.1f}, length {r['length']:.1f}")
    if args.out:
        found = {"run": str(args.run), "lam": cfg["lam"], "oracle": cfg["oracle"], "bound": shaping.bound,
                 "gamma": gamma, **events, "paths": rows}
        args.out.write_text(json.dumps(found, indent=1) + "\n")


if __name__ == "__main__":
    main()
