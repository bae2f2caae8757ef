"""Compares the A/B's two output folders run by run: group walls, and which outputs differ.

    python benchmarks/results/stored_u_group_ab/compare.py ../ab/old/runs ../ab/new/runs > result.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

VOLATILE = {"wall_seconds", "peak_rss_mb", "stacked_group", "run_dir"}  # differ by construction (time, paths)


def compare(old: Path, new: Path) -> dict:
    out = {}
    for run in sorted(p.name for p in old.iterdir() if (p / "eval.json").is_file() and "eps" in p.name):
        a, b = (json.loads((root / run / "eval.json").read_text()) for root in (old, new))
        curve = [json.loads((root / run / "learning_curve.json").read_text()) for root in (old, new)]
        strip = [[{k: v for k, v in row.items() if "wall" not in k} for row in c] for c in curve]
        prefs = {}
        if (old / run / "preferences.npz").is_file():
            pa, pb = (np.load(root / run / "preferences.npz") for root in (old, new))
            differ = [k for k in pa.files if not np.array_equal(pa[k], pb[k])]
            prefs = {"preferences_arrays_that_differ": differ}
        out[run] = {"wall_old": a["wall_seconds"], "wall_new": b["wall_seconds"],
                    "eval_fields_that_differ": {k: [a[k], b.get(k)] for k in a
                                                if k not in VOLATILE and a[k] != b.get(k)},
                    "learning_curve_equal": strip[0] == strip[1], **prefs}
    return out


if __name__ == "__main__":
    print(json.dumps(compare(Path(sys.argv[1]), Path(sys.argv[2])), indent=1))
