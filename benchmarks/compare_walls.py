"""Two stacked grids' group walls side by side: which groups got faster, and by how much in all.

Reads every ``eval.json`` under two grids' ``runs/`` folders (``reproduce.py --stack --out DIR``
writes them to ``DIR/runs/<run>/eval.json``). A stacked member's ``wall_seconds`` is its whole
group's, so each group (its ``stacked_group.checkpoint`` file name) is counted once; a run
trained alone is its own group. Groups finished in both grids are set side by side with the
ratio A / B, and the sums over them. A grid still running is read as far as it got.

    python benchmarks/compare_walls.py runs/grid_full runs/grid_v2 --names first second --out walls.md
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def group_walls(grid: Path) -> dict[str, float]:
    """``group name -> wall seconds`` of every finished run under ``grid/runs``."""
    runs = grid / "runs"
    if not runs.is_dir():
        raise SystemExit(f"{grid}: no runs/ folder; give a folder that benchmarks/reproduce.py --out wrote")
    walls: dict[str, float] = {}
    for path in sorted(runs.glob("*/eval.json")):
        try:
            result = json.loads(path.read_text())
            wall = float(result["wall_seconds"])
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise SystemExit(f"{path}: not a run's eval.json ({err!r})") from err
        group = result.get("stacked_group") or {}
        name = Path(group["checkpoint"]).stem if group.get("checkpoint") else path.parent.name
        walls.setdefault(name, wall)
    return walls


def compare(a: dict[str, float], b: dict[str, float], names: tuple[str, str]) -> tuple[str, dict]:
    """The markdown table of the groups both finished, and its numbers."""
    common = sorted(set(a) & set(b))
    rows = [{"group": g, names[0]: round(a[g], 1), names[1]: round(b[g], 1),
             "ratio": round(a[g] / b[g], 3)} for g in common]
    total_a, total_b = sum(a[g] for g in common), sum(b[g] for g in common)
    summary = {"groups_in_both": len(common), f"only_{names[0]}": len(set(a) - set(b)),
               f"only_{names[1]}": len(set(b) - set(a)),
               f"{names[0]}_seconds": round(total_a, 1), f"{names[1]}_seconds": round(total_b, 1),
               "ratio": round(total_a / total_b, 3) if total_b else None, "groups": rows}
    lines = [f"Group walls, {names[0]} against {names[1]}: {len(common)} groups finished in both "
             f"({summary[f'only_{names[0]}']} only in {names[0]}, {summary[f'only_{names[1]}']} "
             f"only in {names[1]}).", "",
             f"| group | {names[0]} s | {names[1]} s | {names[0]} / {names[1]} |", "|---|---|---|---|"]
    lines += [f"| {r['group']} | {r[names[0]]:,.1f} | {r[names[1]]:,.1f} | {r['ratio']:.2f}× |" for r in rows]
    if common:
        lines.append(f"| **all {len(common)}** | {total_a:,.1f} | {total_b:,.1f} | {total_a / total_b:.2f}× |")
    return "\n".join(lines) + "\n", summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--names", nargs=2, default=("A", "B"))
    ap.add_argument("--out", type=Path, help="write the markdown here (and the numbers beside it as .json)")
    args = ap.parse_args()
    table, summary = compare(group_walls(args.a), group_walls(args.b), tuple(args.names))
    print(table)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(table)
        args.out.with_suffix(".json").write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
