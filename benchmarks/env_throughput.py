"""Steps/s of the batched navigation env at batch 1, 64 and 4096 beside the per-step gymnasium env.

Both run the same dynamics (:class:`~eps_torchrl.envs.world.NavigationWorld`), in one process,
with random actions and auto-reset, on one torch thread unless ``--threads`` says otherwise.

    python benchmarks/env_throughput.py [--domain d1] [--seconds 3]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import eps_torchrl  # noqa: F401  (registers the gymnasium ids)
from eps_torchrl.envs import make_navigation


def batched_steps_per_s(domain: str, batch: int, seconds: float) -> float:
    """Agent-steps/s of ``step_and_maybe_reset`` with random actions (TorchRL's rollout step)."""
    env = make_navigation(domain, batch_size=batch, seed=0)
    td = env.reset()
    actions = torch.Generator().manual_seed(0)
    steps, t0 = 0, time.perf_counter()
    while True:
        for _ in range(50):
            td["action"] = torch.rand(batch, 2, generator=actions) * 2 - 1
            _, td = env.step_and_maybe_reset(td)
        steps += 50
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return steps * batch / elapsed


def gym_steps_per_s(domain: str, seconds: float) -> float:
    """Steps/s of the plain gymnasium env, one step at a time with resets."""
    env = gym.make(f"eps_torchrl/Nav{domain.upper()}-v0")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    steps, t0 = 0, time.perf_counter()
    while True:
        for _ in range(200):
            _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            if terminated or truncated:
                env.reset()
        steps += 200
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return steps / elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domain", default="d1")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/env_throughput.json"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    gym_rate = gym_steps_per_s(args.domain, args.seconds)
    rows = {"gymnasium_per_step": round(gym_rate, 1)}
    for batch in (1, 64, 4096):
        rows[f"batched_{batch}"] = round(batched_steps_per_s(args.domain, batch, args.seconds), 1)
    result = {
        "domain": args.domain, "threads": args.threads, "steps_per_s": rows,
        "speedup_vs_gym": {k: round(v / gym_rate, 2) for k, v in rows.items() if k != "gymnasium_per_step"},
    }
    print(json.dumps(result, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
