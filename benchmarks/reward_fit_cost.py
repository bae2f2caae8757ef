"""Cost growth of reward-model fitting: seconds per epoch for 100 ... 10,000 pairs, 1 vs 3 members.

Expectation model, segments of 10 steps, minibatches of 64, 2x256 nets, one torch thread.
``T^_A`` is a fixed (untrained) net whose ``log T^_A`` is computed once per fit (as the
recipes do); only the reward fit is timed.

    python benchmarks/reward_fit_cost.py [--sizes 100 300 1000 3000 10000]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from eps_torchrl.envs import make_navigation
from eps_torchrl.modules import GaussianDynamics, SurrogateReward
from eps_torchrl.training.fit import expectation_pair_logits, fit_reward, with_log_t_hat


def seconds_per_epoch(pairs, labels, dynamics, members: int, epochs: int) -> float:
    reward = SurrogateReward(2, 2, members=members, obs_range=(0.0, 7.0))
    pairs = with_log_t_hat(dynamics, pairs.clone())
    logits = lambda p: expectation_pair_logits(reward, dynamics, p)
    fit_reward(reward, logits, pairs[:64], labels[:64], epochs=1)  # warm-up
    t0 = time.perf_counter()
    fit_reward(reward, logits, pairs, labels, epochs=epochs)
    return (time.perf_counter() - t0) / epochs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 1000, 3000, 10000])
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/reward_fit_cost.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    n_max = max(args.sizes)
    env = make_navigation("d1", batch_size=2 * n_max, seed=0, exploring_starts=1.0)
    all_pairs = env.rollout(10, break_when_any_done=False).reshape(n_max, 2, 10)
    all_labels = (torch.rand(n_max) < 0.5).float()
    dynamics = GaussianDynamics(2, 2, obs_range=(0.0, 7.0))
    rows = []
    for n in args.sizes:
        one = seconds_per_epoch(all_pairs[:n], all_labels[:n], dynamics, 1, args.epochs)
        three = seconds_per_epoch(all_pairs[:n], all_labels[:n], dynamics, 3, args.epochs)
        rows.append({"pairs": n, "s_per_epoch_1_member": round(one, 4),
                     "s_per_epoch_3_members": round(three, 4),
                     "ms_per_pair_1_member": round(1000 * one / n, 4),
                     "ensemble3_vs_1": round(three / one, 3)})
        print(rows[-1], flush=True)
    result = {"segment": 10, "batch": 64, "hidden": [256, 256], "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
