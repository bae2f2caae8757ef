"""SAC and human-expected comparisons for EPS runs made without ``compare.*`` (plain recipe calls).

Measures what the recipe would have written with ``compare.sac_run`` / ``compare.expected_run``
(win rate against SAC, path distances to SAC's and her expected paths) from the runs' saved
episodes, with the run's own human (her default labeler settings: her ``beta`` sets the win
rate, so a run labelled with another ``human.beta`` needs the recipe's own ``compare.*``), and
writes them to ``<run>/comparisons.json``, which
``summarise_runs.py`` adds to the run's eval.json. The recipe's eval.json is left as it was.
With ``--score-reference`` it scores SAC or expected-policy runs whose eval.json predates the
SAC recipe's explicability instead (her ``S_H`` under the domain's default human).

    python benchmarks/compare_runs.py runs/x/d1_lam1.0_seed0 --sac-run runs/x/sac_d1_seed0 \
        --expected-run runs/x/expected_d1_seed0
    python benchmarks/compare_runs.py runs/x/sac_d2_seed0 --score-reference
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from eps_torchrl.evaluation.measures import comparisons, explicability
from eps_torchrl.evaluation.rollouts import load_trajectories
from eps_torchrl.humans import make_human
from eps_torchrl.training.config import SYNTHETIC_HUMANS
from eps_torchrl.utils.atomic import atomic_write


def compare(run: Path, sac_run: Path | None, expected_run: Path | None) -> dict[str, float]:
    """The run's comparisons, measured as its recipe does (its domain, its human and seed)."""
    result = json.loads((run / "eval.json").read_text())
    kind = result.get("human", "default")
    if kind not in SYNTHETIC_HUMANS:
        raise ValueError(f"{run} was labelled by human={kind!r}; allowed: {list(SYNTHETIC_HUMANS)} (synthetic)")
    human = make_human(result["domain"], kind, seed=int(result["seed"]))
    return comparisons(human, load_trajectories(run / "eval_trajectories.pt"), sac_run, expected_run)


def score_reference(run: Path) -> dict[str, float]:
    """A SAC or expected-policy run's explicability under the domain's default human (as SAC's recipe)."""
    result = json.loads((run / "eval.json").read_text())
    if result["method"] not in ("sac", "expected"):
        raise ValueError(f"{run} is a {result['method']!r} run; --score-reference allows 'sac', 'expected'")
    return explicability(make_human(result["domain"]), load_trajectories(run / "eval_trajectories.pt"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--sac-run", type=Path)
    ap.add_argument("--expected-run", type=Path)
    ap.add_argument("--score-reference", action="store_true",
                    help="the runs are SAC / expected-policy runs: write their explicability instead")
    args = ap.parse_args()
    if args.score_reference == bool(args.sac_run or args.expected_run):
        ap.error("give --sac-run, --expected-run or both, or --score-reference alone")
    for run in args.runs:
        out = score_reference(run) if args.score_reference else compare(run, args.sac_run, args.expected_run)
        text = json.dumps(out, indent=1).encode()
        atomic_write(run / "comparisons.json", lambda f, text=text: f.write(text))
        print(run, " ".join(f"{k} {v:.3f}" for k, v in out.items()))


if __name__ == "__main__":
    main()
