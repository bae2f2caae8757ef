"""A finished learned-EPS run's ``u_norm`` beside the oracle's ``u_H`` at chosen points, and
what its replay buffer holds: is the agent paid to stay away from a place, or never there?

Reads a navigation run's checkpoint (final ``u^_H``, replay buffer), fits its own normaliser
on 4,096 buffer transitions, and prints ``u_norm`` and the oracle's ``u_H`` for a full-speed
move up / east / west / down at each point (before any ``preferences.bound``) with the run's
critic value of that move (twin-Q minimum: what the actor maximises), plus the buffer's goal
and pit arrivals with their mean ``u_norm`` and ``r_A`` (labels saturate there).

    python benchmarks/surrogate_probe.py RUN --points 5.5,1.4 5.5,2.5 [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import torch
from learned_run import load_learned_run

from eps_torchrl.transforms import AffineRewardNormalizer

HEADINGS = {"up": math.pi / 2, "east": 0.0, "west": math.pi, "down": -math.pi / 2}


def point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"point {text!r} is not allowed; allowed: X,Y (e.g. 5.5,1.4)") from err
    return x, y


@torch.no_grad()
def probe(run: Path, points: list[tuple[float, float]], samples: int = 4096, seed: int = 0) -> dict:
    """``u_norm`` and oracle ``u_H`` per point and heading, and the buffer's arrivals."""
    learned = load_learned_run(run, samples, seed)
    cfg, human, data, sample, u = learned.config, learned.human, learned.data, learned.sample, learned.u
    p, domain = cfg["preferences"], cfg["domain"]["name"]
    norm = AffineRewardNormalizer(p["normalizer"], p["normalizer_steps"])
    norm.fit(u(sample["observation"], sample["action"]), sample["next", "reward"].squeeze(-1),
             sample["next", "terminated"])
    reward_a, ended = data["next", "reward"].squeeze(-1), data["next", "terminated"].squeeze(-1)
    goal, pit = ended & (reward_a > 50), ended & (reward_a < -50)
    out = {"run": str(run), "domain": domain, "lam": float(cfg["lam"]), "bound": learned.bound,
           "bound_steps": p.get("bound_steps", "all"),  # runs from before it capped every step
           "buffer_transitions": data.shape[0], "buffer_goal_arrivals": int(goal.sum()),
           "buffer_pit_entries": int(pit.sum()), "arrivals": {}, "points": []}
    for name, where in (("goal", goal), ("pit", pit)):  # what u_norm learned of the decisive events
        if where.any():
            u_norm = norm(u(data["observation"][where], data["action"][where]))
            out["arrivals"][name] = {"u_norm_mean": u_norm.mean().item(),
                                     "r_a_mean": reward_a[where].mean().item()}
    for x, y in points:
        obs = torch.tensor([[x, y]])
        row = {"x": x, "y": y}
        for name, heading in HEADINGS.items():
            act = torch.tensor([[1.0, heading / math.pi]])
            row[name] = {"u_norm": norm(u(obs, act)).item(),
                         "oracle_u": human.oracle_surrogate(obs, act, samples=64).item(),
                         "critic_q": learned.q(obs, act).item()}
        out["points"].append(row)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--points", nargs="+", type=point, required=True)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    r = probe(args.run, args.points)
    print(f"{args.run}: buffer {r['buffer_transitions']} transitions, {r['buffer_goal_arrivals']} goal "
          f"arrivals, {r['buffer_pit_entries']} pit entries")
    for name, a in r["arrivals"].items():
        print(f"  entering the {name}: mean u_norm {a['u_norm_mean']:+.2f}, mean r_A {a['r_a_mean']:+.2f}")
    for row in r["points"]:
        cells = "  ".join(f"{h} {row[h]['u_norm']:+6.2f} ({row[h]['oracle_u']:+6.2f}) "
                          f"[{row[h]['critic_q']:+7.1f}]" for h in HEADINGS)
        print(f"({row['x']}, {row['y']}): u_norm (oracle) [critic Q]  {cells}")
    if args.out:
        args.out.write_text(json.dumps(r, indent=1))


if __name__ == "__main__":
    main()
