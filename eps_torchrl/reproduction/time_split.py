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


def groups_of(results: Mapping[str, Mapping[str, Any]],
              methods: Mapping[str, str] | None = None) -> dict[str, dict[str, Any]]:
    """The groups the finished runs trained in (one entry per group checkpoint) and their split
    (``phase_seconds`` is None for a group that trained before groups kept one). ``methods``:
    each run's method as the grid names it (``eps_oracle`` where eval.json says ``eps``)."""
    methods = methods or {}
    groups: dict[str, dict[str, Any]] = {}
    for name, result in sorted(results.items()):
        group = result.get("stacked_group")
        if not group:
            continue
        entry = groups.setdefault(group["checkpoint"], {
            "method": methods.get(name, result["method"]), "runs": [], "members": group["members"],
            "wall_seconds": group.get("wall_seconds", result["wall_seconds"]),
            "phase_seconds": group.get("phase_seconds"),
            "phase_clock_from_frames": group.get("phase_clock_from_frames", 0)})
        entry["runs"].append(name)
    return groups


def time_split(results: Mapping[str, Mapping[str, Any]], grid_seconds: float | None,
               cores: int | None, methods: Mapping[str, str] | None = None) -> dict[str, Any] | None:
    """The grid's time against its in-run SAC floor (None when no finished group has a split).

    ``grid_seconds``: the grid's clock over all its calls (None: not known); ``cores``: the
    tasks it ran at once (None: not known, as on a Ray cluster); ``methods``: as in
    :func:`groups_of`. The groups' walls over their SAC step cover the groups with a split. The
    clock is set against the floor only when every run that trained has one: a run trained
    alone, or in a group from before groups kept a split, is listed in ``runs_without_split``
    (its time is in the clock, or not, if it was trained elsewhere and copied in).
    """
    if cores is not None and cores < 1:
        raise ValueError(f"cores={cores} is not allowed; allowed: >= 1, or None when not known")
    groups = groups_of(results, methods)
    split = {k: g for k, g in groups.items() if g["phase_seconds"] is not None}
    if not split:
        return None
    in_split = {n for g in split.values() for n in g["runs"]}
    without = sorted(n for n, r in results.items() if n not in in_split and r.get("updates", 0) > 0)
    phases = {p: round(sum(g["phase_seconds"].get(p, 0.0) for g in split.values()), 1) for p in SPLIT}
    by_method: dict[str, dict[str, float]] = defaultdict(lambda: dict.fromkeys(["wall_seconds", *SPLIT], 0.0))
    for g in split.values():
        row = by_method[g["method"]]
        row["wall_seconds"] += g["wall_seconds"]
        for p in SPLIT:
            row[p] += g["phase_seconds"].get(p, 0.0)
    walls = sum(g["wall_seconds"] for g in split.values())
    floor = phases["sac_step"] / cores if cores else None
    out: dict[str, Any] = {
        "cores": cores, "grid_seconds": grid_seconds, "groups": len(split),
        "runs_in_groups": len(in_split), "runs_without_split": without,
        "groups_with_partial_split": sorted(k for k, g in split.items() if g["phase_clock_from_frames"] > 0),
        "wall_core_seconds": round(walls, 1), "sac_step_core_seconds": phases["sac_step"],
        "floor_seconds_on_these_cores": None if floor is None else round(floor, 1),
        "phase_core_seconds": phases,
        "by_method": {m: {k: round(v, 1) for k, v in row.items()} for m, row in sorted(by_method.items())},
        "walls_over_sac_step": round(walls / phases["sac_step"], 3) if phases["sac_step"] else None,
    }
    if grid_seconds and not without and not out["groups_with_partial_split"] and floor:
        out["schedule_over_walls"] = round(grid_seconds / (walls / cores), 3)
        out["grid_over_floor"] = round(grid_seconds / floor, 3)
    return out


def time_markdown(split: Mapping[str, Any]) -> str:
    """The time split as a markdown section (ratios first, then seconds by method and phase)."""
    s = split
    lines = ["## Where the grid's time went", ""]
    if s.get("grid_over_floor") is not None:
        lines.append(f"- The grid's clock, {s['grid_seconds']:,.0f} s, is **{s['grid_over_floor']:.2f}×** its "
                     f"SAC-update floor as measured in these runs ({s['floor_seconds_on_these_cores']:,.0f} s: "
                     f"{s['sac_step_core_seconds']:,.0f} core-seconds of SAC steps over {s['cores']} at once).")
        lines.append(f"- Of that, the schedule (idle cores, last groups) is {s['schedule_over_walls']:.2f}× "
                     f"and the groups' walls over their SAC step {s['walls_over_sac_step']:.2f}×.")
    elif s["walls_over_sac_step"] is not None:
        lines.append(f"- The groups' walls are **{s['walls_over_sac_step']:.2f}×** their SAC step.")
    else:  # e.g. a budget that ends before init_random_frames
        lines.append("- The groups made no SAC update, so there is no floor to set their walls against.")
    if s["runs_without_split"]:
        lines.append(f"- {len(s['runs_without_split'])} runs that trained have no split (alone, or in a group "
                     "from before groups kept one), so the grid's clock is not set against the floor.")
    if s["groups_with_partial_split"]:
        lines.append(f"- {len(s['groups_with_partial_split'])} groups resumed from checkpoints without a "
                     "split: their split misses the frames before the resume (its time is in `other`), "
                     "so the grid's clock is not set against the floor.")
    if s["cores"] is None:
        lines.append("- The tasks the grid ran at once are not known (a Ray cluster, or calls with "
                     "different counts), so the grid's clock is not set against the floor.")
    lines += ["", "Core-seconds by method and phase (the groups' own clocks):", "",
              "| method | wall | " + " | ".join(SPLIT) + " | wall ÷ sac_step |",
              "|---|" + "---|" * (len(SPLIT) + 2)]
    for method, row in s["by_method"].items():
        ratio = row["wall_seconds"] / row["sac_step"] if row["sac_step"] else float("nan")
        lines.append(f"| {method} | {row['wall_seconds']:,.0f} | "
                     + " | ".join(f"{row[p]:,.0f}" for p in SPLIT) + f" | {ratio:.2f} |")
    return "\n".join(lines) + "\n"
