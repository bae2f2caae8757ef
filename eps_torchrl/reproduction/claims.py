"""Per-seed verdicts on the reproduction's claims (the issue's "Show" list), for the table.

Mean ± std rows can hide a claim that holds at one seed and fails at the next; each verdict
here compares one EPS run with the reference run of the same domain and seed, so the table
says at how many seeds a claim holds and where it does not.
"""

from __future__ import annotations

import math
import statistics
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

from eps_torchrl.reproduction.grid import Run

# Pit clearance (cells) that tells D3/D4's two roads apart: SAC's ice road keeps 0.5-0.9 cells
# from the pit, her sand road (column 1, then row 1) 3.3-3.5 in every run made so far.
SAND_ROAD_CLEARANCE = 2.0
# The issue: with an unbiased human EPS keeps >= 95 % of SAC's return; its learning curve (judged
# by its time-averaged return, ``curve_return``) is "no worse", which we read with the same tolerance.
UNBIASED_SHARE = 0.95

Verdict = dict[str, Any]


def _verdict(claim: str, run: Run, value: float, holds: bool) -> Verdict:
    return {"claim": claim, "method": run.method, "domain": run.domain, "lam": run.lam, "seed": run.seed,
            "value": value, "holds": holds}


def _ref(results: dict[str, dict[str, Any]], method: str, run: Run, key: str) -> float | None:
    """``key`` of the ``method`` reference run (SAC, expected policy) of ``run``'s domain and seed."""
    value = results.get(Run(method, run.domain, run.seed).name, {}).get(key)
    return None if value is None else float(value)


def claims(runs: Sequence[Run], results: dict[str, dict[str, Any]],
           min_path_distance: float = 0.0) -> list[Verdict]:
    """One verdict per (claim, EPS run with its references at the same seed); missing measures skip.

    ``value`` is the margin the verdict rests on (EPS minus reference; for the unbiased human
    its share of SAC's; for the paths the nearer of the two distances; for D4's road the pit
    clearance). Paths "differ" when both distances exceed ``min_path_distance`` cells.
    """
    out: list[Verdict] = []
    for run in runs:
        mine = results.get(run.name)
        if mine is None:
            continue
        if run.method == "eps_unbiased":
            for key, claim in (("return_mean", "unbiased EPS keeps >= 95 % of SAC's return"),
                               ("curve_return", "unbiased EPS's learning curve keeps >= 95 % of SAC's")):
                sac, value = _ref(results, "sac", run, key), mine.get(key)
                if sac is not None and sac > 0 and value is not None:  # no share of a failed SAC run
                    out.append(_verdict(claim, run, value / sac, value / sac >= UNBIASED_SHARE))
        if run.method == "policy_shaping":  # the issue's claim is D3's; the table shows every domain
            eps = results.get(Run("eps", run.domain, run.seed, 1.0).name, {})
            if eps.get("success_rate") is not None:
                gap = mine["success_rate"] - eps["success_rate"]
                out.append(_verdict("policy shaping's success below EPS's (lambda 1)", run, gap, gap < 0))
        if run.method in ("eps", "eps_oracle") and run.lam:  # the oracle says if a miss is learning's
            out += _eps_verdicts(run, mine, results, min_path_distance)
    return out


def _eps_verdicts(run: Run, mine: dict[str, Any], results: dict[str, dict[str, Any]],
                  min_path_distance: float) -> list[Verdict]:
    """The verdicts on one EPS run (learned or oracle) at lambda > 0 against SAC and her expected policy."""
    out = []
    if run.domain in ("d1", "d2"):
        sac = _ref(results, "sac", run, "explicability")
        expected = _ref(results, "expected", run, "return_mean")
        if sac is not None and mine.get("explicability") is not None:
            gap = mine["explicability"] - sac
            out.append(_verdict("explicability above SAC's", run, gap, gap > 0))
        if expected is not None:
            gap = mine["return_mean"] - expected
            out.append(_verdict("return above the expected policy's", run, gap, gap > 0))
        distances = [mine.get(k) for k in ("path_distance_to_sac", "path_distance_to_expected")]
        if None not in distances:
            nearer = min(distances)
            out.append(_verdict("paths differ from SAC's and the expected policy's", run, nearer,
                                nearer > min_path_distance))
    clearance, sac_clearance = mine.get("pit_clearance"), _ref(results, "sac", run, "pit_clearance")
    if run.domain == "d3" and clearance is not None and sac_clearance is not None:
        gap = clearance - sac_clearance
        out.append(_verdict("on the ice, further from the pit than SAC", run, gap,
                            gap > 0 and clearance < SAND_ROAD_CLEARANCE))
    if run.domain == "d4" and clearance is not None:
        out.append(_verdict("takes her sand road", run, clearance, clearance >= SAND_ROAD_CLEARANCE))
    return out


def oracle_gaps(runs: Sequence[Run], results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Learned minus oracle EPS (return, explicability) per domain and lambda, over the seeds with both."""
    gaps: dict[tuple[str, float], list[tuple[float, float]]] = defaultdict(list)
    for run in runs:
        oracle = results.get(Run("eps_oracle", run.domain, run.seed, run.lam).name)
        if run.method == "eps" and run.name in results and oracle is not None:
            mine = results[run.name]
            gaps[(run.domain, run.lam)].append((mine["return_mean"] - oracle["return_mean"],
                                                mine["explicability"] - oracle["explicability"]))
    rows = []
    for (domain, lam), found in sorted(gaps.items()):
        ret, expl = zip(*found, strict=True)
        rows.append({"domain": domain, "lam": lam, "seeds": len(found),
                     "return": statistics.fmean(ret), "explicability": statistics.fmean(expl),
                     "return_per_seed": list(ret), "explicability_per_seed": list(expl)})
    return rows


def claims_markdown(verdicts: Sequence[Verdict], gaps: Sequence[dict[str, Any]] = ()) -> list[str]:
    """Lines for table.md: each claim per domain and lambda, at how many seeds it holds and where not."""
    if not verdicts and not gaps:
        return []
    lines = []
    if verdicts:
        grouped: dict[tuple, list[Verdict]] = defaultdict(list)
        for v in verdicts:
            lam = v["lam"] if v["lam"] is not None else -math.inf
            grouped[(v["domain"], v["claim"], v["method"], lam)].append(v)
        lines += ["", "Claims per seed (each EPS run, learned or oracle, against SAC and the expected policy "
                  "at its own seed; "
                  "value: the margin, the share of SAC's, the nearer path distance, or D4's pit clearance):",
                  "",
                  "| domain | claim | method | lambda | holds at | value per seed | not at |", "|---" * 7 + "|"]
        for (domain, claim, method, _), found in sorted(grouped.items()):
            found = sorted(found, key=lambda v: v["seed"])
            lam = "" if found[0]["lam"] is None else f"{found[0]['lam']:g}"
            held = sum(v["holds"] for v in found)
            values = ", ".join(f"{v['seed']}: {v['value']:.2f}" for v in found)
            missed = ", ".join(f"seed {v['seed']}" for v in found if not v["holds"]) or "—"
            lines.append(f"| {domain} | {claim} | {method} | {lam} | {held} / {len(found)} | {values} "
                         f"| {missed} |")
    if gaps:
        lines += ["", "Learned minus oracle EPS, mean over the seeds with both:", "",
                  "| domain | lambda | seeds | return | explicability |", "|---|---|---|---|---|"]
        for g in gaps:
            lines.append(f"| {g['domain']} | {g['lam']:g} | {g['seeds']} | {g['return']:+.2f} | "
                         f"{g['explicability']:+.2f} |")
    return lines
