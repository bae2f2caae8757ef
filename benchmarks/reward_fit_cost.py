"""Cost growth of reward-model fitting: seconds per epoch for 100 ... 10,000 pairs, 1 vs 3 members.

Expectation model, segments of 10 steps, minibatches of 64, 2x256 nets, one torch thread.
``T^_A`` is a fixed (untrained) net whose ``log T^_A`` is computed once per fit (as the
recipes do); only the reward fit is timed.

    python benchmarks/reward_fit_cost.py [--sizes 100 300 1000 3000 10000]
    python benchmarks/reward_fit_cost.py --group 15 [--bf16 auto]

``--group K`` instead asks what a stacked group would gain by fitting its members' learners as
one: a ``u^_H`` step (64 pairs of 10-step segments) and a ``T^_A`` step (256 transitions) of K
separate members against one K-member ensemble of the same shapes, in alternating rounds (the
best of each kept). The ensemble shares its input across members, which costs the same
arithmetic as K members' own inputs would.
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
from eps_torchrl.utils.cpu import cpu_record, resolve_bf16


def seconds_per_epoch(pairs, labels, dynamics, members: int, epochs: int) -> float:
    reward = SurrogateReward(2, 2, members=members, obs_range=(0.0, 7.0))
    pairs = with_log_t_hat(dynamics, pairs.clone())
    logits = lambda p: expectation_pair_logits(reward, dynamics, p)
    fit_reward(reward, logits, pairs[:64], labels[:64], epochs=1)  # warm-up
    t0 = time.perf_counter()
    fit_reward(reward, logits, pairs, labels, epochs=epochs)
    return (time.perf_counter() - t0) / epochs


def step_ms(models: list, loss_of, bf16: bool, steps: int, opt_class) -> float:
    """ms per optimiser step of every model in ``models``, one after another."""
    opts = [opt_class(m.parameters(), lr=1e-3) for m in models]
    t0 = time.perf_counter()
    for _ in range(steps):
        for model, opt in zip(models, opts, strict=True):
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                loss = loss_of(model)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            loss.item()
    return 1e3 * (time.perf_counter() - t0) / steps


def group_stacking(k: int, bf16: bool, steps: int = 10, rounds: int = 3) -> dict:
    """K members' ``u^_H`` and ``T^_A`` steps, separate against one K-member ensemble."""
    env = make_navigation("d1", batch_size=128, seed=0, exploring_starts=1.0)
    walls = env.layout.wall_mask()
    pairs = env.rollout(10, break_when_any_done=False).reshape(64, 2, 10)
    labels = (torch.rand(64) < 0.5).float()
    moves = env.rollout(2, break_when_any_done=False).reshape(-1)[:256]
    fixed = GaussianDynamics(2, 2, obs_range=(0.0, 7.0))
    pairs = with_log_t_hat(fixed, pairs)

    def reward_loss(reward):
        logits = expectation_pair_logits(reward, fixed, pairs)
        return torch.nn.functional.binary_cross_entropy_with_logits(logits, labels[:, None].expand_as(logits))

    cases = {"u_H": (lambda e: SurrogateReward(2, 2, members=e, obs_range=(0.0, 7.0)), reward_loss,
                     torch.optim.AdamW),
             "T_A": (lambda e: GaussianDynamics(2, 2, members=e, obs_range=(0.0, 7.0), walls=walls),
                     lambda m: m.nll(moves), torch.optim.Adam)}
    best: dict[str, dict[str, float]] = {name: {} for name in cases}
    for _ in range(rounds):
        for name, (make, loss_of, opt_class) in cases.items():
            for arrangement, models in (("separate", [make(1) for _ in range(k)]), ("stacked", [make(k)])):
                ms = step_ms(models, loss_of, bf16, steps, opt_class)
                best[name][arrangement] = min(ms, best[name].get(arrangement, float("inf")))
    return {name: {"ms_per_step_of_all_members_separate": round(b["separate"], 2),
                   "ms_per_step_stacked": round(b["stacked"], 2),
                   "separate_over_stacked": round(b["separate"] / b["stacked"], 2)} for name, b in best.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 1000, 3000, 10000])
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--group", type=int, metavar="K", help="time K members' fits separate against stacked")
    ap.add_argument("--bf16", choices=["auto", "on", "off"], default="auto",
                    help="with --group: the fits' autocast")
    ap.add_argument("--out", type=Path, help="default: benchmarks/results/reward_fit_cost.json "
                                             "(--group: reward_fit_stacking.json)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    if args.group is not None:
        if args.group < 1:
            ap.error(f"--group {args.group} is not allowed; allowed: >= 1")
        bf16 = resolve_bf16(args.bf16)
        result = {"cpu": cpu_record(), "bf16": bf16, "members": args.group, "threads": 1,
                  "when": time.strftime("%Y-%m-%d %H:%M:%S"), **group_stacking(args.group, bf16)}
        print(json.dumps(result, indent=2))
        out = args.out or Path("benchmarks/results/reward_fit_stacking.json")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=2) + "\n")
        return
    args.out = args.out or Path("benchmarks/results/reward_fit_cost.json")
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
