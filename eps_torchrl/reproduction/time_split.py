"""Where the grid's time went: its clock against the SAC-update floor measured inside its own runs.

Every stacked group records its wall split by phase (``stacked_group.phase_seconds`` in each
member's eval.json, :mod:`eps_torchrl.training.phase_clock`). Summed over the grid's groups,
the ``sac_step`` seconds are the grid's floor as this machine ran it, in this run: the SAC
updates alone, with nothing else done. The grid's clock over that floor on its cores is then
the product of two ratios that say where to look:

- ``schedule_over_walls``: the clock over the groups' walls spread over the cores (idle cores,
  a straggling last group, the plan's order);
- ``walls_over_sac_step``: the groups' walls over their SAC step (collection, preference rounds,
  sampling, evaluation, checkpoints), split by phase and by method.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping
from typing import Any

from eps_torchrl.training.phase_clock import PHASES

SPLIT = (*PHASES, "other")


def groups_of(results: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """The groups the finished runs trained in (one entry per group checkpoint) and their split."""
    groups: dict[str, dict[str, Any]] = {}
    for name, result in sorted(results.items()):
        group = result.get("stacked_group") or {}
        if "phase_seconds" not in group:
            continue
        entry = groups.setdefault(group["checkpoint"], {
            "method": result["method"], "runs": [], "members": group["members"],
            "wall_seconds": group["wall_seconds"], "phase_seconds": group["phase_seconds"],
            "phase_clock_from_frames": group.get("phase_clock_from_frames", 0)})
        entry["runs"].append(name)
    return groups


def time_split(results: Mapping[str, Mapping[str, Any]], grid_seconds: float | None,
               cores: int) -> dict[str, Any] | None:
    """The grid's time against its in-run SAC floor (None when no finished run has a split).

    ``grid_seconds``: the grid's clock over all its calls (None: not known); ``cores``: the
    tasks it ran at once. Runs trained alone (not in a group) have no split: their walls count
    in ``wall_core_seconds`` and are listed as ``runs_without_split``.
    """
    if cores < 1:
        raise ValueError(f"cores={cores} is not allowed; allowed: >= 1")
    groups = groups_of(results)
    if not groups:
        return None
    in_groups = {n for g in groups.values() for n in g["runs"]}
    alone = sorted(n for n in results if n not in in_groups and results[n].get("updates", 0) > 0)
    phases = {p: round(sum(g["phase_seconds"].get(p, 0.0) for g in groups.values()), 1) for p in SPLIT}
    by_method: dict[str, dict[str, float]] = defaultdict(lambda: dict.fromkeys(["wall_seconds", *SPLIT], 0.0))
    for g in groups.values():
        row = by_method[g["method"]]
        row["wall_seconds"] += g["wall_seconds"]
        for p in SPLIT:
            row[p] += g["phase_seconds"].get(p, 0.0)
    walls = sum(g["wall_seconds"] for g in groups.values()) + sum(results[n]["wall_seconds"] for n in alone)
    floor = phases["sac_step"] / cores
    out: dict[str, Any] = {
        "cores": cores, "grid_seconds": grid_seconds, "groups": len(groups),
        "runs_in_groups": len(in_groups), "runs_without_split": alone,
        "groups_with_partial_split": sorted(k for k, g in groups.items() if g["phase_clock_from_frames"] > 0),
        "wall_core_seconds": round(walls, 1), "sac_step_core_seconds": phases["sac_step"],
        "floor_seconds_on_these_cores": round(floor, 1), "phase_core_seconds": phases,
        "by_method": {m: {k: round(v, 1) for k, v in row.items()} for m, row in sorted(by_method.items())},
        "walls_over_sac_step": round(walls / phases["sac_step"], 3) if phases["sac_step"] else None,
    }
    if grid_seconds:
        out["schedule_over_walls"] = round(grid_seconds / (walls / cores), 3)
        out["grid_over_floor"] = round(grid_seconds / floor, 3) if floor else None
    return out


def time_markdown(split: Mapping[str, Any]) -> str:
    """The time split as a markdown section (ratios first, then seconds by method and phase)."""
    lines = ["## Where the grid's time went", ""]
    if split.get("grid_over_floor") is not None:
        s = split
        lines.append(f"- The grid's clock, {s['grid_seconds']:,.0f} s, is **{s['grid_over_floor']:.2f}×** its "
                     f"SAC-update floor as measured in these runs ({s['floor_seconds_on_these_cores']:,.0f} s: "
                     f"{s['sac_step_core_seconds']:,.0f} core-seconds of SAC steps on {s['cores']} cores).")
        lines.append(f"- Of that, the schedule (idle cores, last groups) is {s['schedule_over_walls']:.2f}× "
                     f"and the groups' walls over their SAC step {s['walls_over_sac_step']:.2f}×.")
    else:
        lines.append(f"- The groups' walls are {split['walls_over_sac_step']:.2f}× their SAC step "
                     "(no grid clock: the split of these runs only).")
    if split["runs_without_split"]:
        lines.append(f"- {len(split['runs_without_split'])} runs trained alone have no split; their walls are "
                     "counted, not split.")
    if split["groups_with_partial_split"]:
        lines.append(f"- {len(split['groups_with_partial_split'])} groups resumed from checkpoints without a "
                     "split: their split misses the frames before the resume (its time is in `other`).")
    lines += ["", "Core-seconds by method and phase (the groups' own clocks):", "",
              "| method | wall | " + " | ".join(SPLIT) + " | wall ÷ sac_step |",
              "|---|" + "---|" * (len(SPLIT) + 2)]
    for method, row in split["by_method"].items():
        ratio = row["wall_seconds"] / row["sac_step"] if row["sac_step"] else float("nan")
        lines.append(f"| {method} | {row['wall_seconds']:,.0f} | "
                     + " | ".join(f"{row[p]:,.0f}" for p in SPLIT) + f" | {ratio:.2f} |")
    return "\n".join(lines) + "\n"
