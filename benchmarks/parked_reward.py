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

from eps_torchrl.humans import make_human
from eps_torchrl.modules import SurrogateReward
from eps_torchrl.training.checkpoint import load_checkpoint, restore_replay_buffer
from eps_torchrl.transforms import AffineRewardNormalizer


@torch.no_grad()
def parked_reward(run: Path, samples: int = 4096, seed: int = 0) -> dict:
    """Mean ``r~`` of the run's parked evaluation steps, per normaliser step set."""
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    cfg = state["config"]
    p, domain, lam = cfg["preferences"], cfg["domain"]["name"], float(cfg["lam"])
    if cfg.get("oracle") or p["model"] != "expectation" or domain not in ("d1", "d2", "d3", "d4"):
        raise ValueError(f"{run} is not a learned-EPS run on a navigation domain (domain={domain!r}, "
                         f"oracle={cfg.get('oracle')}, model={p['model']!r}); allowed: d1-d4, "
                         "oracle=false, model='expectation'")
    human = make_human(domain, seed=0)
    reward = SurrogateReward(2, 2, members=p["members"], obs_range=(0.0, float(human.layout.size)))
    reward.load_state_dict(state["hooks"]["0"]["reward"])
    storage = restore_replay_buffer(state).storage
    data = storage[: storage.shape[0]].reshape(-1)  # the written transitions, flat
    sample = data[torch.randperm(data.shape[0], generator=torch.Generator().manual_seed(seed))[:samples]]
    episodes = torch.load(run / "eval_trajectories.pt", weights_only=False)
    steps = episodes[episodes["mask"]]
    parked = (steps["next", "observation"] - steps["observation"]).abs().sum(-1) < 1e-6
    u_sample, u_steps = (reward.predict(td["observation"], td["action"])[0].mean(-1) for td in (sample, steps))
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
