"""How much bf16 autocast moves a trained critic's Q-values, against SAC's own target noise.

The stacked update's ``--bf16`` runs the critics' matmuls in bfloat16, whose 8-bit mantissa
rounds a Q-value of 128-256 to whole units. For each finished navigation run (SAC, EPS or
DRLHP; its ``checkpoints/last.pt``), on transitions from its own replay buffer, this reports:

- the bf16 error of the TD target's ``min Q(s', a')`` (the same sampled ``a'`` in both),
- that Q's spread over the sampled next action ``a'`` (the noise SAC's target already has),
- the bf16 error of ``min Q(s, a)`` beside how far Q moves when ``a`` moves by 0.2.

    python benchmarks/bf16_critic_error.py RUN [RUN ...] [--samples 1024] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from eps_torchrl.envs import make_navigation
from eps_torchrl.training import SACUpdater, make_sac_loss
from eps_torchrl.training.checkpoint import load_checkpoint, restore_replay_buffer
from eps_torchrl.training.stacked_sac import QVALUE, TARGET, StackedSACUpdater, stack_batches


def critic_error(run: Path, samples: int, draws: int = 32) -> dict[str, float]:
    """The bf16 errors and SAC's own target spread for one run (module docstring)."""
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    cfg = state["config"]
    domain = cfg["domain"]["name"]
    spec = make_navigation(domain).action_spec_unbatched
    # obs_range: any; the checkpoint loaded below sets the run's own input scaling
    updater = SACUpdater(make_sac_loss(2, spec, hidden=tuple(cfg["sac"]["hidden"]), obs_range=(-1.0, 1.0)))
    updater.load_state_dict(state["updater"])  # the run's weights and its observation scaling
    stacked = StackedSACUpdater([updater])
    torch.manual_seed(0)
    batch = stack_batches([restore_replay_buffer(state).sample(samples)])
    obs, next_obs, action = batch["obs"], batch["next_obs"], batch["action"]

    def q(weights, prefix, o, a, bf16=False):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            return stacked._critics(weights, prefix, o, a).min(1).values

    with torch.no_grad():
        targets = []
        for k in range(draws):
            torch.manual_seed(100 + k)
            targets.append(q(stacked.targets, TARGET, next_obs, stacked._policy(next_obs)[0]))
        torch.manual_seed(100)
        next_action = stacked._policy(next_obs)[0]
        target_err = (q(stacked.targets, TARGET, next_obs, next_action, bf16=True) - targets[0]).abs()
        q32 = q(stacked.params, QVALUE, obs, action)
        q_err = (q(stacked.params, QVALUE, obs, action, bf16=True) - q32).abs()
        moved = (action + 0.2 * torch.randn_like(action)).clamp(-1, 1)
        sensitivity = (q(stacked.params, QVALUE, obs, moved) - q32).abs()
    spread = torch.stack(targets).std(0)
    return {"domain": domain, "mean_abs_q": round(q32.abs().mean().item(), 2),
            "target_bf16_error_mean": round(target_err.mean().item(), 3),
            "target_bf16_error_p99": round(target_err.quantile(0.99).item(), 3),
            "target_spread_over_next_action_mean": round(spread.mean().item(), 3),
            "q_bf16_error_mean": round(q_err.mean().item(), 3),
            "q_change_for_action_moved_0.2_mean": round(sensitivity.mean().item(), 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--samples", type=int, default=1024)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/bf16_critic_error.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    result = {str(run): critic_error(run, args.samples) for run in args.runs}
    print(json.dumps(result, indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
