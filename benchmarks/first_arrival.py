"""When each run first reached the goal: the first evaluation (of its learning curve) whose
success rate is at least ``--at``, per run and per (domain, method, lambda).

A run that arrives only late in its budget is marginal: another random stream can push its
arrival past the budget. This reads that from the runs' ``learning_curve.json`` files.

    python benchmarks/first_arrival.py runs/grid_full/runs/*_d1_*/ --out first_arrival_d1.json
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

from summarise_runs import grid_method


def first_arrival(curve: list[dict[str, Any]], at: float) -> int | None:
    """The frames of the first evaluation whose success rate is >= ``at`` (None: never)."""
    return next((int(h["frames"]) for h in curve if h.get("success_rate", 0.0) >= at), None)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="finished run folders (eval.json, learning_curve.json)")
    ap.add_argument("--at", type=float, default=0.5, help="the success rate that counts as arriving")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    if not 0.0 < args.at <= 1.0:
        ap.error(f"--at {args.at} is not allowed; allowed: a success rate in (0, 1]")
    per_run, groups = [], defaultdict(list)
    for run in args.runs:
        if not (run / "eval.json").is_file() or not (run / "learning_curve.json").is_file():
            continue  # unfinished, or a log
        result = json.loads((run / "eval.json").read_text())
        curve = json.loads((run / "learning_curve.json").read_text())
        method = grid_method(result)
        lam = result.get("lam") if method.startswith("eps") else None
        found = {"run": run.name, "domain": result["domain"], "method": method, "lam": lam,
                 "seed": result["seed"], "budget": int(curve[-1]["frames"]) if curve else None,
                 "first_arrival": first_arrival(curve, args.at), "final_success_rate": result["success_rate"]}
        per_run.append(found)
        groups[(found["domain"], method, -1.0 if lam is None else float(lam))].append(found)
    if not per_run:
        ap.error("no finished run among the inputs; allowed: run folders with eval.json and "
                 "learning_curve.json")
    print("| domain | method | lambda | runs | first arrival (frames) per seed | never |")
    print("|---|---|---|---|---|---|")
    for (domain, method, lam), found in sorted(groups.items()):
        found.sort(key=lambda f: f["seed"])
        cells = ", ".join(f"{f['seed']}: {f['first_arrival'] if f['first_arrival'] is not None else '—'}"
                          for f in found)
        never = sum(f["first_arrival"] is None for f in found)
        print(f"| {domain} | {method} | {'' if lam < 0 else f'{lam:g}'} | {len(found)} | {cells} | {never} |")
    if args.out:
        args.out.write_text(json.dumps({"at": args.at, "runs": per_run}, indent=1) + "\n")


if __name__ == "__main__":
    main()
