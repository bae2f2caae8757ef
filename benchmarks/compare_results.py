"""Two reproductions side by side: each claim's seeds that hold, and each row's means, A against B.

Reads two ``results.json`` written by ``benchmarks/reproduce.py`` or
``benchmarks/summarise_runs.py`` (e.g. the runs trained one by one and the same grid trained
as stacked groups) and writes a markdown table of what changed: per claim, method, domain and
lambda the seeds where it holds in each; per row the return and explicability means.

    python benchmarks/compare_results.py A/results.json B/results.json --names alone stacked --out cmp.md
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path
from typing import Any


def load_summary(path: Path) -> dict[str, Any]:
    """The ``summary`` of a results.json (rows and per-seed claims), with a clear error otherwise."""
    try:
        summary = json.loads(path.read_text())["summary"]
        summary["rows"], summary["claims"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise SystemExit(f"{path}: not a reproduction results.json ({err!r}); give one that "
                         "benchmarks/reproduce.py or benchmarks/summarise_runs.py wrote") from err
    return summary


def claim_counts(summary: dict[str, Any]) -> dict[tuple, tuple[int, int]]:
    """``(claim, method, domain, lam) -> (seeds where it holds, seeds judged)``."""
    counts: dict[tuple, list[int]] = defaultdict(lambda: [0, 0])
    for c in summary["claims"]:
        key = (c["claim"], c["method"], c["domain"], c.get("lam"))
        counts[key][0] += bool(c["holds"])
        counts[key][1] += 1
    return {k: (v[0], v[1]) for k, v in counts.items()}


def _lam(lam: float | None) -> str:
    return "" if lam is None else f"{lam:g}"


def _num(value: float | None) -> str:
    return "" if value is None else f"{value:.1f}"


def compare(a: dict[str, Any], b: dict[str, Any], names: tuple[str, str]) -> str:
    """The markdown comparison of summaries ``a`` and ``b``."""
    lines = [f"## Claims: seeds where each holds ({names[0]} / {names[1]})", "",
             "| domain | claim | method | lambda | " + " | ".join(names) + " | changed |",
             "|---|---|---|---|---|---|---|"]
    ca, cb = claim_counts(a), claim_counts(b)
    for key in sorted(set(ca) | set(cb), key=lambda k: (k[2], k[0], k[1], k[3] if k[3] is not None else -1)):
        claim, method, domain, lam = key
        cells = [f"{ca[key][0]} / {ca[key][1]}" if key in ca else "—",
                 f"{cb[key][0]} / {cb[key][1]}" if key in cb else "—"]
        changed = "yes" if key in ca and key in cb and ca[key][0] != cb[key][0] else ""
        lines.append(f"| {domain} | {claim} | {method} | {_lam(lam)} | {cells[0]} | {cells[1]} | {changed} |")
    lines += ["", f"## Rows: mean return and explicability ({names[0]} / {names[1]})", "",
              "| domain | method | lambda | seeds | return | explicability | success |",
              "|---|---|---|---|---|---|---|"]

    def index(summary):
        return {(r["domain"], r["method"], r.get("lam")): r for r in summary["rows"]}

    ra, rb = index(a), index(b)
    for key in sorted(set(ra) | set(rb), key=lambda k: (k[0], k[1], k[2] if k[2] is not None else -1)):
        x, y = ra.get(key, {}), rb.get(key, {})
        cells = [f"{x.get('seeds', '—')} / {y.get('seeds', '—')}"]
        for field in ("return_mean", "explicability", "success_rate"):
            cells.append(f"{_num(x.get(field))} / {_num(y.get(field))}")
        lines.append(f"| {key[0]} | {key[1]} | {_lam(key[2])} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--names", nargs=2, default=["A", "B"])
    ap.add_argument("--out", type=Path, help="write the markdown here as well as printing it")
    args = ap.parse_args()
    text = compare(load_summary(args.a), load_summary(args.b), tuple(args.names))
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
