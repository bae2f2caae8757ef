"""Appendix A.2's Table 1 on the driving domain: held-out raters' marks, return and crash rate.

SAC, DRLHP and EPS (lambda 2, as in the appendix) learn on sleet, the agents' real road, from
the rated task reward and a training panel of 15 synthetic raters who believe the dry road;
15 held-out raters mark each method's test drives 1-10. Runs go through the reproduction
grid's machinery (one recipe call each, on Ray or one after another, finished runs skipped,
stopped ones resumed). Writes the table (mean +- std over seeds and raters), a JSON with
every number, and one GIF clip per method (seed 0's first test drive).

    python benchmarks/highway_table1.py                    # 3 seeds, both cores (Ray)
    python benchmarks/highway_table1.py --seeds 0 --frames 6000 --local
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from eps_torchrl.envs.highway.domain import DrivingDomain
from eps_torchrl.evaluation.driving import log_video, record_drive, save_gif, test_marks
from eps_torchrl.evaluation.rollouts import load_trajectories
from eps_torchrl.reproduction.grid import Run, run_local, run_on_ray
from eps_torchrl.training.trained import load_trained_actor
from eps_torchrl.utils.atomic import atomic_write

RESULTS = Path(__file__).resolve().parent / "results"
METHODS = ("eps", "sac", "drlhp")  # the appendix's column order
APPENDIX = {"eps": (7.6, 11.0), "sac": (5.0, 11.9), "drlhp": (5.9, 9.6)}  # (rating, return)


def plan(seeds: list[int], frames: int, lam: float, episodes: int, train_road: str = "sleet") -> list[Run]:
    """One run per method and seed, all on ``domain=highway`` (tested on sleet, trained on ``train_road``)."""
    runs = []
    for seed in seeds:
        base = ("domain=highway", f"domain.train_road={train_road}", f"seed={seed}", f"frames={frames}",
                "collect.num_envs=2", f"eval.episodes={episodes}", f"eval.every={max(frames // 3, 200)}")
        runs.append(Run("sac", "highway", seed, overrides=base))
        runs.append(Run("drlhp", "highway", seed, overrides=base))
        runs.append(Run("eps", "highway", seed, lam, overrides=(*base, f"lam={lam}")))
    return runs


def summarise(runs: list[Run], results: dict, root: Path, domain: DrivingDomain) -> dict:
    """Per method: marks (over seeds x raters), return and crash rate (over seeds)."""
    out: dict = {}
    for method in METHODS:
        mine = [r for r in runs if r.method == method]
        per_rater = []  # each (seed, rater): mean mark over that seed's test drives
        for r in mine:
            episodes = load_trajectories(root / r.name / "eval_trajectories.pt")
            per_rater.extend(test_marks(domain, episodes, seed=r.seed).mean(1).tolist())
        returns = [results[r.name]["return_mean"] for r in mine]
        crashes = [results[r.name]["failure_rate"] for r in mine]
        out[method] = {
            "rating_mean": float(np.mean(per_rater)), "rating_std": float(np.std(per_rater)),
            "return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)),
            "crash_rate_mean": float(np.mean(crashes)), "crash_rate_std": float(np.std(crashes)),
            # SAC's eval.json has no explicability (its recipe has no human): None, not NaN, in the JSON
            "explicability_mean": (float(np.mean([results[r.name]["explicability"] for r in mine]))
                                   if all("explicability" in results[r.name] for r in mine) else None),
            "seeds": [r.seed for r in mine], "returns": returns, "crash_rates": crashes,
            "wall_seconds": [results[r.name]["wall_seconds"] for r in mine],
        }
    return out


def orderings(summary: dict) -> dict[str, bool]:
    """The appendix's three claims, checked on the means."""
    keys = ("rating", "return", "crash_rate")
    rating, ret, crash = ({m: summary[m][f"{k}_mean"] for m in METHODS} for k in keys)
    return {
        "rating EPS > DRLHP > SAC": rating["eps"] > rating["drlhp"] > rating["sac"],
        "return SAC > EPS > DRLHP": ret["sac"] > ret["eps"] > ret["drlhp"],
        "DRLHP crashes most": crash["drlhp"] >= max(crash["eps"], crash["sac"]),
    }


def markdown(summary: dict, checks: dict[str, bool], meta: dict) -> str:
    names = {"eps": f"EPS (lam {meta['lam']:g})", "sac": "SAC", "drlhp": "DRLHP"}
    lines = ["# Driving domain: appendix Table 1", "",
             f"Trained on {meta['train_road']}, tested on sleet; {len(meta['seeds'])} seeds x "
             f"{meta['test_raters']} held-out raters; "
             f"{meta['frames']} frames a run; {meta['episodes']} test drives a run; "
             f"measured {meta['date']}: {meta['runs_made_now']} runs made now in "
             f"{meta['wall_minutes']:.1f} min wall, {meta['cores']} at a time; the runs' own wall times sum to "
             f"{sum(sum(summary[m]['wall_seconds']) for m in METHODS) / 60:.1f} min.", "",
             "| | " + " | ".join(names[m] for m in METHODS) + " |", "|---|" + "---|" * len(METHODS)]
    rows = (("Avg. rating (1-10)", "rating"), ("Avg. return", "return"), ("Crash rate", "crash_rate"))
    for label, key in rows:
        cells = [f"{summary[m][f'{key}_mean']:.2f} +- {summary[m][f'{key}_std']:.2f}" for m in METHODS]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines.append("| Appendix rating / return | " + " | ".join(f"{APPENDIX[m][0]} / {APPENDIX[m][1]}"
                                                          for m in METHODS) + " |")
    lines += ["", "Orderings of the appendix, on these means:", ""]
    lines += [f"- {claim}: {'yes' if ok else '**no**'}" for claim, ok in checks.items()]
    clips = ", ".join(f"`{meta['stem']}_videos/{m}.gif`" for m in METHODS)
    lines += ["", f"Clips (seed {meta['seeds'][0]}, one test drive each): {clips}"]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--frames", type=int, default=15000)
    ap.add_argument("--lam", type=float, default=2.0)
    ap.add_argument("--train-road", choices=("sleet", "dry"), default="sleet",
                    help="the road the agents learn on (tests are on sleet); dry: the appendix's literal "
                         "reading")
    ap.add_argument("--episodes", type=int, default=50, help="test drives per run")
    ap.add_argument("--runs", type=Path, help="run folders (default: runs/<stem>)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--num-cpus", type=int, default=2)
    ap.add_argument("--local", action="store_true", help="no Ray: run one after another here")
    ap.add_argument("--wandb", action="store_true", help="also log the clips to a W&B (offline) run")
    args = ap.parse_args()
    road = "" if args.train_road == "sleet" else f"_train_{args.train_road}"
    args.runs = args.runs or Path("runs") / f"highway_table1{road}"  # SAC and DRLHP shared across lambdas
    stem = f"highway_table1{road}" + ("" if args.lam == 2.0 else f"_lam{args.lam:g}")
    domain = DrivingDomain.from_dict({})
    runs = plan(args.seeds, args.frames, args.lam, args.episodes, args.train_road)
    args.runs.mkdir(parents=True, exist_ok=True)
    already = sum((args.runs / r.name / "eval.json").is_file() for r in runs)
    print(f"{len(runs)} runs, {already} already finished; logs in {args.runs}", flush=True)
    bar = tqdm(total=len(runs), unit="run")
    progress = lambda run, res: (bar.update(1), bar.set_postfix_str(f"{run.name}: {res['return_mean']:.1f}"))
    start = time.perf_counter()
    if args.local:
        results = run_local(runs, args.runs, progress)
    else:
        results = run_on_ray(runs, args.runs, num_cpus=args.num_cpus, progress=progress)
    bar.close()
    wall = (time.perf_counter() - start) / 60
    summary = summarise(runs, results, args.runs, domain)
    checks = orderings(summary)
    meta = {"train_road": args.train_road, "seeds": args.seeds, "frames": args.frames, "lam": args.lam,
            "episodes": args.episodes,
            "test_raters": domain.test_raters, "train_raters": domain.train_raters,
            "date": time.strftime("%Y-%m-%d"), "wall_minutes": wall, "runs_made_now": len(runs) - already,
            "cores": 1 if args.local else args.num_cpus}
    logger = None
    if args.wandb:
        from eps_torchrl.training.loggers import make_logger

        logger = make_logger("wandb", args.out / "highway_wandb", exp_name="highway-table1",
                             project="eps_torchrl", mode="offline", config=meta)
    for method in METHODS:
        run = next(r for r in runs if r.method == method and r.seed == args.seeds[0])
        actor = load_trained_actor(args.runs / run.name, domain)
        frames = record_drive(actor, domain, domain.eval_road, seed=12345)
        gif = save_gif(frames, args.out / f"{stem}_videos" / f"{method}.gif")
        if logger is not None:
            log_video(logger, f"test_drive/{method}", gif)
    text = json.dumps({"summary": summary, "orderings": checks, "meta": meta}, indent=2) + "\n"
    atomic_write(args.out / f"{stem}.json", lambda f: f.write(text.encode()))
    table = markdown(summary, checks, {**meta, "stem": stem})
    atomic_write(args.out / f"{stem}.md", lambda f: f.write(table.encode()))
    print(table)


if __name__ == "__main__":
    main()
