"""What bf16 autocast does to the preference fits (``u^_H`` and ``T^_A``), against a new seed's effect.

``preferences.bf16`` runs the fits' hidden layers in bfloat16 (the output layer, losses, weights
and optimisers stay fp32; ``eps_torchrl.training.fit``). For each finished EPS run (its
``preferences.npz``, 1,500 answered pairs, and the ``T^_A`` its checkpoint holds), on the first
80 % of its pairs and each fit started from the same weights, this reports:

- ``u^_H`` fitted as a round does (``reward_epochs`` epochs of minibatches of 64) in fp32, in
  bf16, and in fp32 from another seed's weights: seconds, the held-out pairs' accuracy, and how
  far bf16's and the other seed's ``u`` means lie from fp32's on the held-out states;
- ``T^_A`` fitted from scratch on the pairs' transitions: seconds and held-out NLL, fp32 and bf16.

A bf16 gap well inside the other seed's is rounding a run does not notice; the seconds are the gain.

    python benchmarks/bf16_fit_error.py RUN [RUN ...] [--epochs 20] [--dynamics-steps 400] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from eps_torchrl.envs.layout import Layout
from eps_torchrl.modules import GaussianDynamics, SurrogateReward
from eps_torchrl.preferences.dataset import PreferenceDataset
from eps_torchrl.preferences.models import preference_accuracy
from eps_torchrl.training.checkpoint import load_checkpoint
from eps_torchrl.training.fit import expectation_pair_logits, fit_dynamics, fit_reward, with_log_t_hat
from eps_torchrl.training.trained import preference_state
from eps_torchrl.utils.cpu import cpu_record


def _reward(seed: int, size: int) -> SurrogateReward:
    torch.manual_seed(seed)
    return SurrogateReward(2, 2, obs_range=(0.0, float(size)))


def reward_fits(pairs: TensorDict, labels: torch.Tensor, dynamics: GaussianDynamics, size: int,
                epochs: int, lr: float) -> dict[str, float]:
    """fp32, bf16 and another seed's fp32 fit of ``u^_H`` on 80 % of the pairs (module docstring)."""
    n = int(0.8 * labels.shape[0])
    pairs = with_log_t_hat(dynamics, pairs)
    out, means = {}, {}
    for name, seed, bf16 in (("fp32", 0, False), ("bf16", 0, True), ("fp32_other_seed", 1, False)):
        reward = _reward(seed, size)
        logits = lambda p, r=reward: expectation_pair_logits(r, dynamics, p)  # noqa: E731
        t0 = time.perf_counter()
        fit_reward(reward, logits, pairs[:n], labels[:n], epochs=epochs, lr=lr, bf16=bf16)
        out[f"{name}_seconds"] = round(time.perf_counter() - t0, 2)
        with torch.no_grad():
            out[f"{name}_held_out_accuracy"] = round(preference_accuracy(logits(pairs[n:]), labels[n:]), 4)
            means[name] = reward.predict(pairs[n:]["observation"], pairs[n:]["action"])[0].flatten()
    spread = means["fp32"].std().item()
    for name in ("bf16", "fp32_other_seed"):
        gap = (means[name] - means["fp32"]).abs()
        out[f"{name}_u_gap_mean"] = round(gap.mean().item(), 4)
        out[f"{name}_u_gap_share_of_u_std"] = round(gap.mean().item() / spread, 4)
    out["fp32_u_std"] = round(spread, 4)
    return out


def dynamics_fits(pairs: TensorDict, walls: torch.Tensor, size: int, steps: int) -> dict[str, float]:
    """``T^_A`` from scratch in fp32 and in bf16 on the pairs' transitions (80 % / 20 %)."""
    flat = pairs.reshape(-1)
    n = int(0.8 * flat.shape[0])
    out = {}
    for name, bf16 in (("fp32", False), ("bf16", True)):
        torch.manual_seed(0)
        model = GaussianDynamics(2, 2, obs_range=(0.0, float(size)), walls=walls)
        t0 = time.perf_counter()
        fit_dynamics(model, flat[:n], steps=steps, seed=0, bf16=bf16)
        out[f"{name}_seconds"] = round(time.perf_counter() - t0, 2)
        with torch.no_grad():
            out[f"{name}_held_out_nll"] = round(model.nll(flat[n:]).item(), 4)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--epochs", type=int, default=20, help="preferences.reward_epochs")
    ap.add_argument("--lr", type=float, default=1e-3, help="preferences.reward_lr")
    ap.add_argument("--dynamics-steps", type=int, default=400)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/bf16_fit_error.json"))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = []
    for run in args.runs:
        state = load_checkpoint(run / "checkpoints" / "last.pt")
        layout = Layout.from_dict(state["config"]["domain"])
        hook = preference_state(state)
        dynamics = GaussianDynamics(2, 2, obs_range=(0.0, float(layout.size)), walls=layout.wall_mask())
        dynamics.load_state_dict(hook["dynamics"])
        pairs, labels = PreferenceDataset.load(run / "preferences.npz").trainable()
        g = torch.Generator().manual_seed(0)
        order = torch.randperm(labels.shape[0], generator=g)
        pairs, labels = pairs[order], labels[order]
        rows.append({"run": str(run), "pairs": int(labels.shape[0]),
                     "reward": reward_fits(pairs, labels, dynamics, layout.size, args.epochs, args.lr),
                     "dynamics": dynamics_fits(pairs, layout.wall_mask(), layout.size, args.dynamics_steps)})
        print(json.dumps(rows[-1]), flush=True)
    summary = {}
    for part in ("reward", "dynamics"):
        keys = rows[0][part]
        summary[part] = {k: round(sum(r[part][k] for r in rows) / len(rows), 4) for k in keys}
    result = {"cpu": cpu_record(), "threads": args.threads, "epochs": args.epochs, "lr": args.lr,
              "dynamics_steps": args.dynamics_steps, "mean_over_runs": summary, "runs": rows}
    print(json.dumps(summary, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
