"""Would a shorter budget give the same grid? Each run's evaluations before its last, against its last.

The grid's time is its frames: every run trains ``frames`` (30,000) steps. A run's
``learning_curve.json`` holds the deterministic evaluation made every ``eval.every`` frames, so
a grid already trained says what it would have reported at a smaller budget, had it stopped
there (nothing before that frame depends on the budget, which training uses only to stop the
collector). Per method and earlier frame count it counts the runs whose arrival (success >=
50 %) is the same as at their last evaluation, those that arrive only later (a shorter budget
loses them), those that arrived earlier and lost it, and the runs whose return is within
``--tolerance`` of their last.

    python benchmarks/budget_sensitivity.py runs/grid_full --out benchmarks/results/budget_sensitivity.md
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

from eps_torchrl.reproduction import METHODS
from eps_torchrl.utils import atomic_write


def curves(grid: Path) -> dict[str, list[dict]]:
    """``run name -> learning curve`` of every run under ``grid/runs`` that has one."""
    runs = grid / "runs"
    if not runs.is_dir():
        raise SystemExit(f"{grid}: no runs/ folder; give a folder that benchmarks/reproduce.py --out wrote")
    found = {}
    for path in sorted(runs.glob("*/learning_curve.json")):
        try:
            curve = json.loads(path.read_text())
            if not curve:
                raise ValueError("no evaluations")
            for point in curve:
                missing = {"frames", "success_rate", "return_mean"} - point.keys()
                if missing:
                    raise KeyError(f"an evaluation lacks {sorted(missing)}")
            found[path.parent.name] = sorted(curve, key=lambda r: r["frames"])
        except (ValueError, KeyError, TypeError) as err:
            raise SystemExit(f"{path}: not a learning curve ({err!r})") from err
    if not found:
        raise SystemExit(f"{grid / 'runs'}: no */learning_curve.json; train the grid first")
    return found


def method_of(run: str) -> str:
    """``eps_oracle_d1_lam3_seed0 -> eps_oracle``: the longest grid method the name starts with
    (``Run.name`` is ``method_domain...``; ``eps`` is also a prefix of ``eps_oracle``)."""
    found = [m for m in METHODS if run.startswith(m + "_")]
    if not found:
        raise SystemExit(f"{run}: not a grid run's name; allowed: one that starts with one of {list(METHODS)}")
    return max(found, key=len)


def sensitivity(found: dict[str, list[dict]], tolerance: float) -> list[dict]:
    """One row per (method, earlier frames): counts over the runs evaluated there and at the end."""
    rows: dict[tuple[str, int], dict] = defaultdict(lambda: defaultdict(int))
    for run, curve in found.items():
        last = curve[-1]
        arrives = last["success_rate"] >= 0.5
        for point in curve[:-1]:
            row = rows[(method_of(run), point["frames"])]
            early = point["success_rate"] >= 0.5
            row["runs"] += 1
            row["same_arrival"] += early == arrives
            row["arrive_only_later"] += arrives and not early
            row["lose_arrival_later"] += early and not arrives
            row["return_within_tolerance"] += abs(point["return_mean"] - last["return_mean"]) <= tolerance
            row["last_frames"] = last["frames"]
    return [{"method": m, "frames": f, **dict(r)} for (m, f), r in sorted(rows.items())]


def markdown(rows: list[dict], grid: Path, tolerance: float) -> str:
    lines = [f"Runs of `{grid}` evaluated at a smaller budget against their last evaluation "
             f"(arrival: success >= 50 %; return within {tolerance:g}).", "",
             "| method | frames | last | runs | same arrival | arrive only later | lose it later "
             "| return within tolerance |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['method']} | {r['frames']:,} | {r['last_frames']:,} | {r['runs']} | "
                     f"{r['same_arrival']} | {r['arrive_only_later']} | {r['lose_arrival_later']} | "
                     f"{r['return_within_tolerance']} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("grid", type=Path, help="a folder benchmarks/reproduce.py --out wrote")
    ap.add_argument("--tolerance", type=float, default=2.0, help="return difference counted as the same")
    ap.add_argument("--out", type=Path, help="markdown file (and .json beside it)")
    args = ap.parse_args()
    if args.tolerance < 0:
        raise SystemExit(f"--tolerance {args.tolerance}: must be >= 0")
    rows = sensitivity(curves(args.grid), args.tolerance)
    text = markdown(rows, args.grid, args.tolerance)
    print(text)
    if args.out:
        atomic_write(args.out, lambda f: f.write(text.encode()))
        data = (json.dumps({"grid": str(args.grid), "tolerance": args.tolerance, "rows": rows}, indent=1)
                + "\n").encode()
        atomic_write(args.out.with_suffix(".json"), lambda f: f.write(data))


if __name__ == "__main__":
    main()
