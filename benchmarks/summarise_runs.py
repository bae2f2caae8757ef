"""The reproduction's table and lambda trends for runs made outside the grid (plain recipe calls).

Each input is a run folder (its ``eval.json``) or an ``eval.json``-shaped file; the method
is read from it (``eps``, ``eps_oracle`` where ``oracle`` is true, ``eps_unbiased`` for the
unbiased human, else its ``method``); a folder's ``comparisons.json`` (from ``compare_runs.py``)
is added to its eval.json. Writes ``<out>/table.md`` and ``<out>/results.json``
with the grid's own :func:`~eps_torchrl.reproduction.summarise` and ``markdown``; with
``--figures``, also the grid's figures from the folders that still hold their saved episodes.

    B=benchmarks/results/bound_task_reward
    python benchmarks/summarise_runs.py $B/per_run/*/ $B/lam0_unbounded/*.json --out $B
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from eps_torchrl.reproduction import Run, figures, markdown, summarise, with_curve_return


def grid_method(result: dict[str, Any]) -> str:
    """The grid's method name of a recipe's eval.json."""
    if result["method"] != "eps":
        return result["method"]
    if result.get("oracle"):
        return "eps_oracle"
    return "eps_unbiased" if result.get("human") == "unbiased" else "eps"


def load(path: Path) -> dict[str, Any]:
    """A run's eval.json, with its ``comparisons.json`` (``compare_runs.py``) where it has one."""
    file = path / "eval.json" if path.is_dir() else path
    if not file.is_file() or file.suffix != ".json":
        raise FileNotFoundError(f"{path} has no eval.json (allowed: a finished run folder, an eval.json file)")
    result = json.loads(file.read_text())
    added = path / "comparisons.json"
    if path.is_dir() and added.is_file():
        result.update(json.loads(added.read_text()))
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("inputs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--figures", action="store_true",
                    help="also draw behaviours, lambda sweeps and learning curves into --out")
    ap.add_argument("--figure-seed", type=int, default=0, help="the seed whose paths the figures draw")
    args = ap.parse_args()
    runs, results, folders = [], {}, {}
    for path in args.inputs:
        if path.is_dir() and not (path / "eval.json").is_file():
            continue  # a folder of logs or an unfinished run
        result = load(path)
        method = grid_method(result)
        lam = result.get("lam") if method.startswith("eps") else None  # DRLHP's lam is a reward scale
        run = Run(method, result["domain"], int(result["seed"]), lam)
        if run.name in results:
            raise ValueError(f"two inputs are {run.name}: {path} and an earlier one; allowed: one run each")
        runs.append(run)
        results[run.name] = result
        if path.is_dir():
            folders[run.name] = path
    results = with_curve_return(runs, results, folders)
    summary = summarise(runs, results)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps({"summary": summary, "runs": results}, indent=1))
    (args.out / "table.md").write_text(markdown(summary))
    print((args.out / "table.md").read_text())
    if args.figures:
        for written in figures(runs, args.out, args.out, seed=args.figure_seed, folders=folders):
            print(f"wrote {written}")


if __name__ == "__main__":
    main()
