"""What a finished learned-EPS run pays for standing still, under each normaliser step set.

Reads a navigation run's checkpoint (its final ``u^_H`` and replay buffer) and its evaluation
episodes, fits the run's normaliser on 4,096 buffer transitions over all steps and over the
non-terminal ones, and prints the mean ``r~ = r_A + lambda u_norm`` of the evaluation steps on
which the agent stood still (a move into a wall) beside the oracle's ``u_H``. A positive
value means parking pays more than the goal in the long run (``r~ / (1 - gamma)`` vs +100).

    python benchmarks/parked_reward.py RUN [RUN ...] [--out benchmarks/results/parked_reward.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from learned_run import load_learned_run

from eps_torchrl.transforms import AffineRewardNormalizer


@torch.no_grad()
def parked_reward(run: Path, samples: int = 4096, seed: int = 0) -> dict:
    """Mean ``r~`` of the run's parked evaluation steps, per normaliser step set."""
    learned = load_learned_run(run, samples, seed)
    cfg, human, sample = learned.config, learned.human, learned.sample
    p, domain, lam = cfg["preferences"], cfg["domain"]["name"], float(cfg["lam"])
    episodes = torch.load(run / "eval_trajectories.pt", weights_only=False)
    steps = episodes[episodes["mask"]]
    parked = (steps["next", "observation"] - steps["observation"]).abs().sum(-1) < 1e-6
    u_sample, u_steps = (learned.u(td["observation"], td["action"]) for td in (sample, steps))
    oracle_on_sample = human.oracle_surrogate(sample["observation"], sample["action"])
    out = {"run": str(run), "domain": domain, "lam": lam,
           "parked_share_of_eval_steps": parked.float().mean().item(),
           "terminal_share_of_sample": sample["next", "terminated"].float().mean().item(),
           "u_hat_max_on_sample": u_sample.max().item(),  # the goal's +100, as learned
           "oracle_u_max_on_sample": oracle_on_sample.max().item()}
    task = steps["next", "reward"].squeeze(-1)[parked]
    for which in ("all", "nonterminal"):
        norm = AffineRewardNormalizer(p["normalizer"], which)
        norm.fit(u_sample, sample["next", "reward"].squeeze(-1), sample["next", "terminated"])
        out[f"parked_r_tilde_{which}"] = (task + lam * norm(u_steps)[parked]).mean().item()
    oracle = human.oracle_surrogate(steps["observation"][parked], steps["action"][parked])
    out["parked_oracle_u"] = oracle.mean().item()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "parked_reward.json")
    args = ap.parse_args()
    results = []
    for run in args.runs:
        r = parked_reward(run)
        results.append(r)
        print(f"{run.name}: parked {r['parked_share_of_eval_steps']:.0%} of eval steps; r~ a parked step "
              f"{r['parked_r_tilde_all']:+.2f} (all steps) / {r['parked_r_tilde_nonterminal']:+.2f} "
              f"(non-terminal); oracle u_H there {r['parked_oracle_u']:+.2f}; terminal steps "
              f"{r['terminal_share_of_sample']:.1%} of the sample; max u^_H {r['u_hat_max_on_sample']:+.1f} "
              f"(oracle {r['oracle_u_max_on_sample']:+.1f})", flush=True)
    args.out.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
