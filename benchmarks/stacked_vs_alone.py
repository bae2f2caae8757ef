"""Stacked group against the same runs trained alone: wall time per run and the results, run by run.

The group's members and the lone runs are paired in the order given (same domain, seed and
lambda; a member's random stream differs from the lone run's, so results match in
distribution, not exactly). Wall times are as the runs recorded them; compare only runs made
under the same load (here: each beside one other training process on the 2 cores).

    python benchmarks/stacked_vs_alone.py --group runs/stacked/bf16/d1_lam*_seed1 \
        --alone runs/bound_nt/d1_lam*_seed1 --out benchmarks/results/stacked/bf16_d1_seed1.json
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

KEYS = ("lam", "seed", "return_mean", "success_rate", "explicability", "preference_accuracy", "updates")


def read(run: Path) -> dict:
    path = run / "eval.json"
    if not path.is_file():
        raise SystemExit(f"error: {path} does not exist; give finished run folders")
    return json.loads(path.read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--group", type=Path, nargs="+", required=True, help="the group's member runs")
    ap.add_argument("--alone", type=Path, nargs="+", required=True, help="the same runs trained alone")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    if len(args.group) != len(args.alone):
        raise SystemExit(f"error: {len(args.group)} group runs but {len(args.alone)} lone runs; pair them")
    group, alone = [read(r) for r in args.group], [read(r) for r in args.alone]
    if "stacked_group" not in group[0]:
        raise SystemExit(f"error: {args.group[0]} was not trained in a stacked group")
    pairs = []
    for g, a, path in zip(group, alone, args.group, strict=True):
        if (g["domain"], g["seed"], g.get("lam")) != (a["domain"], a["seed"], a.get("lam")):
            raise SystemExit(f"error: {path} is {g['domain']} seed {g['seed']} lam {g.get('lam')} but its lone "
                             f"run is {a['domain']} seed {a['seed']} lam {a.get('lam')}")
        pairs.append({"group": {k: g.get(k) for k in KEYS}, "alone": {k: a.get(k) for k in KEYS},
                      "alone_wall_seconds": a["wall_seconds"]})
    wall = group[0]["wall_seconds"]
    per_run = wall / len(group)
    alone_mean = statistics.mean(p["alone_wall_seconds"] for p in pairs)
    result = {"stacked_group": group[0]["stacked_group"], "group_wall_seconds": wall,
              "group_seconds_per_run": round(per_run, 1), "alone_mean_wall_seconds": round(alone_mean, 1),
              "throughput_vs_alone": round(alone_mean / per_run, 2),
              "arrived": {"group": sum(g["success_rate"] == 1.0 for g in group),
                          "alone": sum(a["success_rate"] == 1.0 for a in alone)},
              "pairs": pairs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"group {wall:.0f} s for {len(group)} runs ({per_run:.0f} s a run) against {alone_mean:.0f} s a run "
          f"alone: {alone_mean / per_run:.2f}x; arrived {result['arrived']}")
    for p in pairs:
        g, a = p["group"], p["alone"]
        print(f"  seed {g['seed']} lam {g['lam']}: return {g['return_mean']:.1f} "
              f"(alone {a['return_mean']:.1f}), explicability {_num(g['explicability'])} "
              f"(alone {_num(a['explicability'])})")


def _num(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f}"


if __name__ == "__main__":
    main()
