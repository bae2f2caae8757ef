"""The reproduction's outputs: mean ± std table, JSON, rank correlations and the figures.

Figures follow the appendix: each method's paths per domain (its Figures 1-2), EPS's
learning curve against SAC's (Figure 2 of A.1.1), and EPS's paths as lambda grows, drawn
light to dark green (Figure 3). Runs whose lambda moved during training (a warm-up, or lambda
held to a return budget) also get lambda, return and explicability over training.
"""

from __future__ import annotations

import json
import math
import statistics
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from eps_torchrl.envs.domains import load_layout  # noqa: E402
from eps_torchrl.evaluation.measures import curve_return, explicability, pit_clearance  # noqa: E402
from eps_torchrl.evaluation.plots import draw_domain, draw_paths, save_figure  # noqa: E402
from eps_torchrl.evaluation.rollouts import episode_paths, load_trajectories  # noqa: E402
from eps_torchrl.humans import make_human  # noqa: E402
from eps_torchrl.reproduction.claims import claims, claims_markdown, oracle_gaps  # noqa: E402
from eps_torchrl.reproduction.grid import Run  # noqa: E402

COLUMNS = ("return_mean", "success_rate", "failure_rate", "explicability", "win_rate_vs_sac",
           "pit_clearance", "path_distance_to_sac", "path_distance_to_expected", "preference_accuracy",
           "wall_seconds", "peak_rss_mb")  # peak_rss_mb: the (group) process's when eval.json was written
COLOURS = {"sac": "tab:blue", "expected": "tab:purple", "drlhp": "tab:orange", "eps": "tab:green",
           "eps_oracle": "darkgreen", "eps_unbiased": "tab:olive", "policy_shaping": "tab:red"}
CURVE_STYLES = {"sac": "-", "eps": "--", "eps_unbiased": ":"}  # curves that coincide stay visible


def _mean_std(values: list[float]) -> tuple[float, float]:
    return statistics.fmean(values), statistics.pstdev(values) if len(values) > 1 else 0.0


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Rank correlation with average ranks for ties (NaN when either side is constant)."""
    def ranks(v: Sequence[float]) -> list[float]:
        order = sorted(range(len(v)), key=lambda i: v[i])
        out = [0.0] * len(v)
        i = 0
        while i < len(order):
            j = i
            while j + 1 < len(order) and v[order[j + 1]] == v[order[i]]:
                j += 1
            for k in range(i, j + 1):
                out[order[k]] = (i + j) / 2
            i = j + 1
        return out
    rx, ry = ranks(x), ranks(y)
    mx, my = statistics.fmean(rx), statistics.fmean(ry)
    num = sum((a - mx) * (b - my) for a, b in zip(rx, ry, strict=True))
    den = math.sqrt(sum((a - mx) ** 2 for a in rx) * sum((b - my) ** 2 for b in ry))
    return num / den if den else float("nan")


REFERENCES = ("sac", "expected")  # runs trained without a human, scored by hers for comparison
NAVIGATION = ("d1", "d2", "d3", "d4")


def with_reference_explicability(runs: Sequence[Run], results: dict[str, dict[str, Any]],
                                 root: Path) -> dict[str, dict[str, Any]]:
    """``results`` with SAC's and the expected policy's explicability filled in where their
    eval.json predates it (the SAC recipe writes it now): her ``S_H`` of their evaluation
    episodes under the domain's default human, the measure the EPS, DRLHP and policy-shaping
    recipes write, so "explicability above SAC's" can be read off the table."""
    out = dict(results)
    for run in runs:
        found = out.get(run.name)
        if run.method in REFERENCES and run.domain in NAVIGATION and found is not None \
                and found.get("explicability") is None:
            episodes = load_trajectories(root / run.name / "eval_trajectories.pt")
            score = explicability(make_human(run.domain), episodes)["explicability"]
            out[run.name] = found | {"explicability": score}
    return out


def with_pit_clearance(runs: Sequence[Run], results: dict[str, dict[str, Any]],
                       root: Path) -> dict[str, dict[str, Any]]:
    """``results`` with ``pit_clearance`` computed from the saved evaluation episodes of the
    navigation runs whose eval.json predates that measure (the recipes write it now)."""
    out = dict(results)
    for run in runs:
        found = out.get(run.name)
        if run.domain in NAVIGATION and found is not None and found.get("pit_clearance") is None:
            pit = load_layout(run.domain).pit
            if pit is not None:
                paths = episode_paths(load_trajectories(root / run.name / "eval_trajectories.pt"))
                out[run.name] = found | {"pit_clearance": pit_clearance(paths, pit)}
    return out


def with_curve_return(runs: Sequence[Run], results: dict[str, dict[str, Any]],
                      folders: Mapping[str, Path]) -> dict[str, dict[str, Any]]:
    """``results`` with ``curve_return`` (the time-averaged return of the run's learning curve)
    for each run whose folder in ``folders`` holds a ``learning_curve.json``: the measure of
    "the unbiased human's learning curve is no worse than SAC's"."""
    out = dict(results)
    for run in runs:
        found, folder = out.get(run.name), folders.get(run.name)
        curve = None if folder is None else Path(folder) / "learning_curve.json"
        if found is not None and curve is not None and curve.is_file():
            out[run.name] = found | {"curve_return": curve_return(json.loads(curve.read_text()))}
    return out


def _within_seeds(sweeps: list[list[dict[str, Any]]], key: str) -> float:
    """Mean over seeds of each seed's own Spearman(lambda, key), NaN where no seed has a trend.

    Runs of one seed start from the same random seed, so a seed that runs higher at every
    lambda would, pooled with the others, read as a trend where there is none.
    """
    found = [spearman([r["lam"] for r in sw], [r[key] for r in sw]) for sw in sweeps]
    found = [f for f in found if not math.isnan(f)]
    return statistics.fmean(found) if found else math.nan


def _seed_trend(sweep: list[dict[str, Any]]) -> dict[str, Any]:
    """One seed's own sweep: its lambdas and Spearman(lambda, return / explicability); also over
    lambda > 0 alone where it has lambda 0, to compare with oracle sweeps that skip lambda 0."""
    def trend(found: list[dict[str, Any]], key: str) -> float:
        return spearman([r["lam"] for r in found], [r[key] for r in found])

    out: dict[str, Any] = {"seed": sweep[0]["seed"], "lams": sorted(r["lam"] for r in sweep),
                           "return": trend(sweep, "return_mean"),
                           "explicability": trend(sweep, "explicability")}
    positive = [r for r in sweep if r["lam"] > 0]
    if len(positive) >= 3 and len(positive) < len(sweep):
        out |= {"return_lam_positive": trend(positive, "return_mean"),
                "explicability_lam_positive": trend(positive, "explicability")}
    return out


def summarise(runs: Sequence[Run], results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per (method, domain, lambda): mean and std over seeds of every column; lambda trends per domain."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for run in runs:
        if run.name in results:
            groups[(run.method, run.domain, run.lam)].append(results[run.name])
    rows = []
    for (method, domain, lam), found in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][0],
                                                                               kv[0][2] or 0.0)):
        row: dict[str, Any] = {"method": method, "domain": domain, "lam": lam, "seeds": len(found)}
        for col in COLUMNS:
            values = [r[col] for r in found if r.get(col) is not None]
            if values:
                row[col], row[f"{col}_std"] = _mean_std(values)
        rows.append(row)
    trends: dict[str, dict[str, dict[str, float]]] = {}
    for domain in sorted({run.domain for run in runs}):
        for method in ("eps", "eps_oracle"):  # learned and exact u_H, each over its lambdas
            found = [results[r.name] | {"lam": r.lam, "seed": r.seed} for r in runs
                     if r.method == method and r.domain == domain and r.name in results]
            if len({r["lam"] for r in found}) > 1:
                lam = [r["lam"] for r in found]
                seeds = sorted({r["seed"] for r in found})
                sweeps = [[r for r in found if r["seed"] == seed] for seed in seeds]
                sweeps = [sw for sw in sweeps if len({r["lam"] for r in sw}) >= 3]
                trends.setdefault(domain, {})[method] = {
                    "spearman_lam_return": spearman(lam, [r["return_mean"] for r in found]),
                    "spearman_lam_explicability": spearman(lam, [r["explicability"] for r in found]),
                    "spearman_lam_return_within_seeds": _within_seeds(sweeps, "return_mean"),
                    "spearman_lam_explicability_within_seeds": _within_seeds(sweeps, "explicability"),
                    "runs": len(found), "seeds_swept": len(sweeps),
                    "per_seed": [_seed_trend(sw) for sw in sweeps]}
    return {"rows": rows, "lambda_trends": trends, "claims": claims(runs, results),
            "learned_minus_oracle": oracle_gaps(runs, results), "budgets": budget_rows(runs, results)}


def budget_rows(runs: Sequence[Run], results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Each run whose lambda was held to a return budget (``lam_schedule=auto``): its budget, the
    reference and target returns, its final return and whether it met the target, the dual
    variable after its last evaluation's step (``lam_final``), and its explicability and pit
    clearance."""
    rows = []
    for r in runs:
        found = results.get(r.name, {})
        if found.get("lam_budget") is None:
            continue
        rows.append({"domain": r.domain, "method": r.method, "seed": r.seed, "lam_start": r.lam,
                     "budget": found["lam_budget"], "reference_return": found["lam_reference_return"],
                     "target_return": found["lam_target_return"], "return_mean": found["return_mean"],
                     "met": found["return_mean"] >= found["lam_target_return"], "lam_final": found["lam_final"],
                     "explicability": found.get("explicability"), "pit_clearance": found.get("pit_clearance")})
    return rows


def markdown(summary: dict[str, Any]) -> str:
    """The table of :func:`summarise` as markdown (mean ± std over seeds)."""
    shown = ("return_mean", "success_rate", "explicability", "win_rate_vs_sac", "pit_clearance",
             "path_distance_to_sac", "path_distance_to_expected", "preference_accuracy")
    lines = ["| domain | method | lambda | seeds | " + " | ".join(shown) + " |",
             "|" + "---|" * (4 + len(shown))]
    for row in summary["rows"]:
        cells = []
        for col in shown:
            cells.append("" if col not in row else f"{row[col]:.2f} ± {row[col + '_std']:.2f}")
        lam = "" if row["lam"] is None else f"{row['lam']:g}"
        head = f"| {row['domain']} | {row['method']} | {lam} | {row['seeds']} | "
        lines.append(head + " | ".join(cells) + " |")
    unbiased = any(r["method"] == "eps_unbiased" for r in summary["rows"])
    lines += ["", "Explicability is her `S_H` summed over each evaluation episode under the domain's "
              "default human" + (" (eps_unbiased: under the unbiased human it learned from, another "
                                 "scale)" if unbiased else "")
              + "; SAC's and the expected policy's are scored by the same human."]
    if summary["lambda_trends"]:
        lines += ["", "Rank correlation of lambda with return (should be <= 0) and explicability "
                  "(should be >= 0), over every run, and within seeds (the mean of each seed's own "
                  "sweep, over the seeds with at least 3 lambdas):", "",
                  "| domain | method | runs | Spearman(lambda, return) | Spearman(lambda, explicability) "
                  "| seeds swept | within seeds: return | within seeds: explicability |",
                  "|---|---|---|---|---|---|---|---|"]
        per_seed = []  # each seed's own sweep, for the second table
        for domain, methods in summary["lambda_trends"].items():
            for method, t in methods.items():
                pooled, within = (f"{t['spearman_lam_return' + k]:.2f} | "
                                  f"{t['spearman_lam_explicability' + k]:.2f}" for k in ("", "_within_seeds"))
                lines.append(f"| {domain} | {method} | {t['runs']} | {pooled} | {t['seeds_swept']} | "
                             f"{within} |")
                for sw in t["per_seed"]:
                    lams = ", ".join(f"{lam:g}" for lam in sw["lams"])
                    positive = " | ".join(f"{sw[k]:.2f}" if k in sw else "" for k in
                                          ("return_lam_positive", "explicability_lam_positive"))
                    per_seed.append(f"| {domain} | {method} | {sw['seed']} | {lams} | {sw['return']:.2f} | "
                                    f"{sw['explicability']:.2f} | {positive} |")
        lines += ["", "Each seed's own sweep (lambda > 0: the same sweep without lambda 0, to compare with "
                  "oracle sweeps run from lambda 0.5):", "",
                  "| domain | method | seed | lambdas | Spearman(lambda, return) | "
                  "Spearman(lambda, explicability) | lambda > 0: return | lambda > 0: explicability |",
                  "|---|---|---|---|---|---|---|---|", *per_seed]
    if summary.get("budgets"):
        lines += ["", "Lambda held to a return budget (`lam_schedule=auto`): the target is (1 − budget) × the "
                  "return of its reference SAC run (`compare.sac_run`; in the grid, SAC at the same seed); "
                  "met: the final return is at or above it.", "",
                  "| domain | method | seed | budget | SAC's return | target | return | met | "
                  "lambda after the last step | explicability | pit clearance |", "|---" * 11 + "|"]
        for b in summary["budgets"]:
            expl, clear = (f"{b[k]:.2f}" if b[k] is not None else ""
                           for k in ("explicability", "pit_clearance"))
            lines.append(f"| {b['domain']} | {b['method']} | {b['seed']} | {b['budget']:g} | "
                         f"{b['reference_return']:.2f} | {b['target_return']:.2f} | {b['return_mean']:.2f} | "
                         f"{'yes' if b['met'] else 'no'} | {b['lam_final']:.2f} | {expl} | {clear} |")
    lines += claims_markdown(summary.get("claims", ()), summary.get("learned_minus_oracle", ()))
    return "\n".join(lines) + "\n"


def figures(runs: Sequence[Run], root: Path, out: Path, seed: int = 0,
            folders: Mapping[str, Path] | None = None) -> list[Path]:
    """Behaviours per domain, EPS vs SAC learning curves, and lambda sweeps (light to dark green).

    A run's files are read from ``folders[run.name]`` where given (runs made outside the grid),
    else from ``root / run.name``.
    """
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def at(r: Run) -> Path:
        return (folders or {}).get(r.name, root / r.name)

    domains = sorted({r.domain for r in runs})
    for domain in domains:
        layout = load_layout(domain)
        mine = [r for r in runs if r.domain == domain and r.seed == seed
                and (at(r) / "eval_trajectories.pt").is_file()]
        shown = [r for r in mine if r.lam in (None, 1.0)]  # the EPS variants at lambda 1
        if shown:  # appendix Figures 1-2: one panel per method
            fig, axes = plt.subplots(1, len(shown), figsize=(3.2 * len(shown), 3.4), squeeze=False)
            for ax, r in zip(axes[0], shown, strict=True):
                draw_domain(layout, ax)
                name = "expected_trajectories.pt" if r.method == "expected" else "eval_trajectories.pt"
                draw_paths(ax, episode_paths(load_trajectories(at(r) / name))[:20],
                           colour=COLOURS[r.method])
                ax.set_title(r.method + ("" if r.lam is None else f" λ={r.lam:g}"), fontsize=9)
            fig.tight_layout()
            written.append(out / f"behaviours_{domain}.png")
            save_figure(fig, written[-1])
        sweep = sorted((r for r in mine if r.method == "eps"), key=lambda r: r.lam)
        if len(sweep) > 1:  # appendix Figure 3
            fig, ax = plt.subplots(figsize=(4, 4))
            draw_domain(layout, ax)
            cmap = plt.get_cmap("Greens")
            for i, r in enumerate(sweep):
                paths = episode_paths(load_trajectories(at(r) / "eval_trajectories.pt"))[:10]
                draw_paths(ax, paths, colour=cmap(0.3 + 0.7 * i / (len(sweep) - 1)), alpha=0.8,
                           label=f"λ={r.lam:g}")
            ax.legend(fontsize=7, loc="lower right")
            ax.set_title(f"EPS on {domain.upper()} as λ grows")
            fig.tight_layout()
            written.append(out / f"lambda_sweep_{domain}.png")
            save_figure(fig, written[-1])
        curves = {m: [r for r in runs if r.domain == domain and r.method == m and r.lam in (None, 1.0)
                      and (at(r) / "learning_curve.json").is_file()] for m in ("sac", "eps", "eps_unbiased")}
        curves = {m: found for m, found in curves.items() if found}
        if "sac" in curves and len(curves) > 1:  # appendix A.1.1 Figure 2 (its human is unbiased)
            fig, ax = plt.subplots(figsize=(4.5, 3.2))
            for method, found in curves.items():
                for j, r in enumerate(found):
                    hist = json.loads((at(r) / "learning_curve.json").read_text())
                    ax.plot([h["frames"] for h in hist], [h["return_mean"] for h in hist],
                            color=COLOURS[method], linestyle=CURVE_STYLES[method], alpha=0.7,
                            label=method if j == 0 else None)
            ax.set_xlabel("frames")
            ax.set_ylabel("evaluation return")
            ax.set_title(f"{domain.upper()}: EPS (λ=1) vs SAC")
            ax.legend()
            fig.tight_layout()
            written.append(out / f"learning_curves_{domain}.png")
            save_figure(fig, written[-1])
    moving = lambda_curves(runs, at)
    if moving:
        written.append(save_lambda_over_training(moving, out / "lambda_over_training.png"))
    return written


def lambda_curves(runs: Sequence[Run], at: Callable[[Run], Path]) -> dict[str, dict[str, list[dict]]]:
    """Per domain, the learning curves (by run name) of the runs whose lambda moved in training."""
    found: dict[str, dict[str, list[dict]]] = defaultdict(dict)
    for r in runs:
        path = at(r) / "learning_curve.json"
        if r.lam is None or not path.is_file():
            continue
        hist = json.loads(path.read_text())
        if len({h["lam"] for h in hist if h.get("lam") is not None}) > 1:
            found[r.domain][r.name] = hist
    return dict(found)


def save_lambda_over_training(curves: Mapping[str, Mapping[str, list[dict]]], path: Path) -> Path:
    """One row per domain: lambda, the evaluation return (with a budget's target return, dashed)
    and explicability against frames, one line per run."""
    if not curves:
        raise ValueError("curves is empty; allowed: at least one domain with a run whose lambda moved")
    panels = (("lam", "lambda"), ("return_mean", "evaluation return"),
              ("explicability", "explicability (her S_H)"))
    fig, axes = plt.subplots(len(curves), len(panels), figsize=(11, 2.6 * len(curves)), squeeze=False)
    for row, (domain, runs) in zip(axes, sorted(curves.items()), strict=True):
        for i, (name, hist) in enumerate(sorted(runs.items())):
            colour = plt.get_cmap("tab10")(i % 10)
            frames = [h["frames"] for h in hist]
            for ax, (key, _) in zip(row, panels, strict=True):
                ax.plot(frames, [h.get(key) for h in hist], color=colour, lw=1.2, label=name)
            targets = {h["lam_target_return"] for h in hist if h.get("lam_target_return") is not None}
            for target in targets:
                row[1].axhline(target, color=colour, ls="--", lw=0.8)
        row[0].set_yscale("log")
        for ax, (key, label) in zip(row, panels, strict=True):
            ax.set_title(f"{domain.upper()}: {label}", fontsize=9)
            ax.set_xlabel("env frames", fontsize=8)
            ax.tick_params(labelsize=7)
            # the range of the last two thirds: the first evaluations (before the goal) would flatten the rest
            later = [h[key] for hist in runs.values() for h in hist[len(hist) // 3:] if h.get(key) is not None]
            if key == "return_mean":  # the budgets' targets stay in view
                later += [h["lam_target_return"] for hist in runs.values() for h in hist
                          if h.get("lam_target_return") is not None]
            if key != "lam" and later:
                low, high = min(later), max(later)
                ax.set_ylim(low - 0.1 * (high - low + 1), high + 0.1 * (high - low + 1))
        row[0].legend(fontsize=6, loc="best")
    fig.tight_layout()
    return save_figure(fig, path)
