"""Steps/s of the batched navigation env beside a plain per-step numpy version of the same dynamics.

All rates come from one process, with random actions and auto-reset, on one torch thread
unless ``--threads`` says otherwise:

* ``numpy_per_step``: the baseline, one agent stepped at a time in numpy (written below, the
  code a user would write first; it checks itself against the torch world before timing);
* ``gymnasium_per_step``: the registered gymnasium env (it wraps the torch world, so it is
  slower than the numpy baseline and not a fair one);
* ``batched_<n>``: :class:`~eps_torchrl.envs.NavigationEnv` through TorchRL's
  ``step_and_maybe_reset`` (what collectors and ``rollout`` call) at batch ``n`` (65536 shows
  what is left once the per-operator overhead is spread over more agents);
* ``batched_<n>_generic``: the same env through TorchRL's generic ``EnvBase`` path, which the
  env's own fused step replaces.

    python benchmarks/env_throughput.py [--domain d1] [--seconds 1] [--rounds 5]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from torchrl.envs import EnvBase

import eps_torchrl  # noqa: F401  (registers the gymnasium ids)
from eps_torchrl.envs import make_navigation
from eps_torchrl.envs.domains import load_layout
from eps_torchrl.envs.layout import GOAL, PIT, WALL, Layout
from eps_torchrl.utils.cpu import cpu_record


class NumpyNavigation:
    """One navigation agent in plain numpy: the same terrain motion, walls and rewards."""

    def __init__(self, layout: Layout, seed: int = 0) -> None:
        self.layout = layout
        self.cells = layout.cell_grid().numpy()
        speed, noise = layout.terrain_grids()
        self.speed, self.noise = speed.numpy(), noise.numpy()
        goal = layout.goal
        self.goal = np.array([(goal.x0 + goal.x1 + 1) / 2.0, (goal.y0 + goal.y1 + 1) / 2.0])
        self.start = np.array(layout.start_position(), dtype=np.float64)
        self.rng = np.random.default_rng(seed)
        self.reset()

    def reset(self) -> np.ndarray:
        self.pos = self.start + (2.0 * self.rng.random(2) - 1.0) * self.layout.start_noise
        self.t = 0
        return self.pos

    def kind(self, pos: np.ndarray) -> int:
        size = self.layout.size
        if pos[0] < 0 or pos[1] < 0 or pos[0] >= size or pos[1] >= size:
            return WALL
        return int(self.cells[int(pos[0]), int(pos[1])])

    def move(self, pos: np.ndarray, action: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, float, int]:
        """Next position, reward and cell kind for a given standard-normal ``noise``."""
        lay = self.layout
        cx, cy = int(pos[0]), int(pos[1])
        speed = (min(max(action[0], -1.0), 1.0) + 1.0) * 0.5 * lay.v_max * self.speed[cx, cy]
        heading = min(max(action[1], -1.0), 1.0) * math.pi
        proposal = pos + speed * np.array([math.cos(heading), math.sin(heading)]) + self.noise[cx, cy] * noise
        nxt = pos if self.kind(proposal) == WALL else proposal
        kind = self.kind(nxt)
        reward = lay.progress_scale * (np.linalg.norm(pos - self.goal) - np.linalg.norm(nxt - self.goal))
        reward += lay.living_reward + lay.goal_reward * (kind == GOAL) + lay.pit_reward * (kind == PIT)
        return nxt, reward, kind

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        self.pos, reward, kind = self.move(self.pos, action, self.rng.standard_normal(2))
        self.t += 1
        terminated = kind in (GOAL, PIT)
        return self.pos, reward, terminated, self.t >= self.layout.horizon and not terminated


def check_numpy_matches_torch(domain: str, n: int = 2000) -> None:
    """The baseline must run the dynamics it is compared with: same noise in, same step out.

    Agents start anywhere on the floor, so walls, goal and pit all occur. float64 here against
    float32 in torch may put a handful of proposals on the other side of a cell edge; more than
    0.5 % disagreeing means the two dynamics differ.
    """
    env = make_navigation(domain, batch_size=n, seed=0)
    gen = torch.Generator().manual_seed(1)
    pos = env.world.reset_positions(n, gen, exploring_starts=1.0)
    action = torch.rand(n, 2, generator=gen) * 2 - 1
    out = env.world.step(pos, action, torch.Generator().manual_seed(2))
    noise = torch.randn((n, 2), generator=torch.Generator().manual_seed(2))  # the noise step drew
    ref, wrong = NumpyNavigation(env.layout), 0
    for i in range(n):
        nxt, reward, kind = ref.move(*(x[i].double().numpy() for x in (pos, action, noise)))
        wrong += not (np.allclose(nxt, out.next_pos[i].numpy(), atol=1e-4)
                      and abs(reward - out.reward[i].item()) < 1e-3
                      and (kind == GOAL) == bool(out.at_goal[i]) and (kind == PIT) == bool(out.in_pit[i]))
    if wrong > n // 200:
        raise AssertionError(f"the numpy baseline disagrees with the torch world on {wrong} of {n} steps")


def rate(step: Callable[[], int], seconds: float) -> float:
    """Agent-steps/s of ``step`` (which returns how many agent-steps it took), run for ``seconds``."""
    step()  # warm-up
    steps, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds:
        steps += step()
    return steps / elapsed


def numpy_stepper(domain: str) -> Callable[[], int]:
    env, rng = NumpyNavigation(load_layout(domain)), np.random.default_rng(0)

    def run() -> int:
        for _ in range(500):
            _, _, terminated, truncated = env.step(rng.uniform(-1, 1, 2))
            if terminated or truncated:
                env.reset()
        return 500
    return run


def gym_stepper(domain: str) -> Callable[[], int]:
    env, rng = gym.make(f"eps_torchrl/Nav{domain.upper()}-v0"), np.random.default_rng(0)
    env.reset(seed=0)

    def run() -> int:
        for _ in range(200):
            _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            if terminated or truncated:
                env.reset()
        return 200
    return run


def batched_stepper(domain: str, batch: int, generic: bool = False) -> Callable[[], int]:
    env = make_navigation(domain, batch_size=batch, seed=0)
    step = (lambda td: EnvBase._step_and_maybe_reset(env, td)) if generic else env.step_and_maybe_reset
    state = {"td": env.reset()}
    actions = torch.Generator().manual_seed(0)

    def run() -> int:
        td = state["td"]
        for _ in range(50):
            td["action"] = torch.rand(batch, 2, generator=actions) * 2 - 1
            _, td = step(td)
        state["td"] = td
        return 50 * batch
    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domain", default="d1")
    ap.add_argument("--seconds", type=float, default=1.0, help="per candidate and round")
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds; best of each kept")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/env_throughput.json"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    check_numpy_matches_torch(args.domain)
    steppers = {"numpy_per_step": numpy_stepper(args.domain), "gymnasium_per_step": gym_stepper(args.domain)}
    for batch in (1, 64, 4096, 65536):
        steppers[f"batched_{batch}"] = batched_stepper(args.domain, batch)
    steppers["batched_4096_generic"] = batched_stepper(args.domain, 4096, generic=True)
    best = dict.fromkeys(steppers, 0.0)
    for _ in range(args.rounds):  # alternate so machine noise hits every candidate alike
        for name, run in steppers.items():
            best[name] = max(best[name], rate(run, args.seconds))
    rows = {name: round(v, 1) for name, v in best.items()}
    base = rows["numpy_per_step"]
    result = {
        "domain": args.domain, "threads": args.threads, "cpu": cpu_record(), "steps_per_s": rows,
        "speedup_vs_numpy": {k: round(v / base, 2) for k, v in rows.items() if k != "numpy_per_step"},
    }
    print(json.dumps(result, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
