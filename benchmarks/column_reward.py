"""``lambda * u_norm`` of one step along a column of a navigation domain, per EPS run.

For each run, its final ``u`` (the exact ``u_H`` or the learned ``u^_H``) and saved normaliser
(``objective_of_paths.run_objective``), at the points ``(x, y)`` for each ``--x`` and ``--y``,
with a full-speed step in ``--direction``. Before any bound (a learned run's
``bound=task_reward`` caps ``u_norm`` at the step's ``r_A``). For an oracle run it adds the
value over 4,096 draws (``exact``) and the spread of a 16-draw Monte-Carlo value over 256 draws
(``draw_std``): the grid's recipe drew 16 on every replay sample, which is noisy at steps that may
end in the pit or goal (it now draws ``ORACLE_DRAWS`` once per transition).
Shows what the surrogate charges the approach to a goal, e.g. D1's corridor beside the pit:

    R=runs/grid_full/runs
    python benchmarks/column_reward.py $R/eps_oracle_d1_lam3_seed0 $R/eps_d1_lam3_seed0 --x 5.5
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from objective_of_paths import run_objective

# A full-speed step: actions are squashed (speed, heading / pi) (eps_torchrl.envs.decode_action).
DIRECTIONS = {"up": (1.0, 0.5), "down": (1.0, -0.5), "east": (1.0, 0.0), "west": (1.0, 1.0)}


@torch.no_grad()
def column(run: Path, xs: list[float], ys: list[float], direction: str) -> dict:
    """``lambda * u_norm`` of a step in ``direction`` at each (x, y), per x."""
    parts, _, cfg, _ = run_objective(run)
    shaping = parts.shaping
    action = torch.tensor(DIRECTIONS[direction])
    out = {"run": run.name, "lam": cfg["lam"], "oracle": cfg["oracle"], "direction": direction, "y": ys,
           "x": {}}
    human = parts.human if cfg["oracle"] else None
    for x in xs:
        pos = torch.tensor([[x, y] for y in ys])
        u = shaping.normalizer(shaping.surrogate(pos, action.expand_as(pos)))
        out["x"][str(x)] = [round(v, 2) for v in (shaping.lam * u).tolist()]
        if human is not None:
            exact = shaping.normalizer(human.oracle_surrogate(pos, action.expand_as(pos), samples=4096))
            out.setdefault("exact", {})[str(x)] = [round(v, 2) for v in (shaping.lam * exact).tolist()]
            rows = pos.repeat_interleave(256, 0)  # each row its own 16 draws
            draws = human.oracle_surrogate(rows, action.expand_as(rows), samples=16).reshape(len(ys), 256)
            spread = shaping.lam * draws.std(-1)
            out.setdefault("draw_std", {})[str(x)] = [round(v, 2) for v in spread.tolist()]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--x", nargs="+", type=float, required=True)
    ap.add_argument("--y", nargs="+", type=float, default=[1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5])
    ap.add_argument("--direction", default="up", choices=list(DIRECTIONS))
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    found = [column(run, args.x, args.y, args.direction) for run in args.runs]
    for f in found:
        for x, values in f["x"].items():
            print(f"{f['run']} (lambda {f['lam']:g}) x={x}, y={args.y}: lambda*u_norm of a step "
                  f"{args.direction}: {values}")
            if "exact" in f:
                print(f"    over 4,096 draws {f['exact'][x]}; std of the 16-draw value {f['draw_std'][x]}")
    if args.out:
        args.out.write_text(json.dumps(found, indent=1) + "\n")


if __name__ == "__main__":
    main()
