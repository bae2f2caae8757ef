"""Learned ``u^_H`` against the exact oracle ``u_H`` on a grid over the free floor, per domain.

For each domain: fit ``T^_A`` on exploring-start transitions, label ``--queries`` random
segment pairs with the domain's default human, fit ``u^_H`` with the expectation model, then
compare ``u^_H`` and the oracle on grid positions (0.25 apart, every free cell) x 8 headings
x 3 speeds by Spearman rank correlation. Prints and writes JSON.

    python benchmarks/surrogate_vs_oracle.py [--domains d1 d2 d3 d4] [--queries 500]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import torch

from eps_torchrl.envs import make_navigation
from eps_torchrl.envs.layout import FLOOR
from eps_torchrl.humans import make_human
from eps_torchrl.modules import GaussianDynamics, SurrogateReward
from eps_torchrl.training.fit import expectation_pair_logits, fit_dynamics, fit_reward


def spearman(a: torch.Tensor, b: torch.Tensor) -> float:
    """Rank correlation (continuous values, so ties are negligible)."""
    ra = a.argsort().argsort().double()
    rb = b.argsort().argsort().double()
    return torch.corrcoef(torch.stack([ra, rb]))[0, 1].item()


def floor_grid(world) -> tuple[torch.Tensor, torch.Tensor]:
    """Grid state-actions over the free floor: positions x 8 headings x 3 speeds."""
    offsets = torch.tensor([0.125, 0.375, 0.625, 0.875])
    cells = (world.cells == FLOOR).nonzero().float()
    inside = torch.stack(torch.meshgrid(offsets, offsets, indexing="ij"), -1).reshape(-1, 2)
    pos = (cells[:, None, :] + inside[None]).reshape(-1, 2)
    headings = torch.linspace(-1, 1, 9)[:-1]
    speeds = torch.tensor([-0.5, 0.25, 1.0])
    acts = torch.cartesian_prod(speeds, headings)
    return pos.repeat_interleave(len(acts), 0), acts.repeat(len(pos), 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domains", nargs="+", default=["d1", "d2", "d3", "d4"])
    ap.add_argument("--queries", type=int, default=500)
    ap.add_argument("--segment", type=int, default=10)
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/surrogate_vs_oracle.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = []
    for domain in args.domains:
        torch.manual_seed(args.seed)
        t0 = time.perf_counter()
        human = make_human(domain, seed=args.seed)
        size = float(human.layout.size)
        dynamics = GaussianDynamics(2, 2, obs_range=(0.0, size), walls=human.layout.wall_mask())
        fit_dynamics(dynamics, make_navigation(domain, batch_size=256, seed=args.seed + 2,
                                               exploring_starts=1.0).rollout(80, break_when_any_done=False),
                     steps=3000)
        env = make_navigation(domain, batch_size=2 * args.queries, seed=args.seed,
                              exploring_starts=1.0)
        pairs = env.rollout(args.segment, break_when_any_done=False).reshape(
            args.queries, 2, args.segment)
        labels = human.label(pairs)["label"]
        reward = SurrogateReward(2, 2, obs_range=(0.0, size))
        fit_reward(reward, lambda p, r=reward, d=dynamics: expectation_pair_logits(r, d, p), pairs, labels,
                   epochs=args.epochs, lr=1e-3, seed=args.seed)
        pos, act = floor_grid(human.world)
        with torch.no_grad():
            learned = reward.predict(pos, act)[0].mean(-1)
        oracle = human.oracle_surrogate(pos, act, samples=64)
        rho = spearman(learned, oracle)
        rows.append({"domain": domain, "spearman": round(rho, 4), "grid_points": len(pos),
                     "seconds": round(time.perf_counter() - t0, 1)})
        print(rows[-1], flush=True)
        assert not math.isnan(rho)
    result = {"queries": args.queries, "segment": args.segment, "epochs": args.epochs, "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
