"""What a finished EPS run's reshaped reward pays for each of several routes, and the lambda at
which it would prefer one route to another.

Rebuilds RUN's final ``u^_H`` and normaliser (learned EPS) exactly as its recipe does, and scores
the evaluation episodes of each PATHS run: the discounted task return ``A = sum gamma^t r_A``
and the discounted human term ``H = sum gamma^t u_norm`` (with RUN's bound, if any), so that
``r~`` of a route is ``A + lambda H`` at any lambda. For two routes P and Q with
``H_P > H_Q``, ``r~`` prefers P once ``lambda > (A_Q - A_P) / (H_P - H_Q)``: the route's
*crossover lambda* (if ``H_P < H_Q``, P wins only below it). ``--oracle`` does the same with her
exact ``u_H`` (no bound) in place of ``u^_H``, its normaliser fit on RUN's own replay buffer, so
the two read the same transitions, and also gives
the learned ``u_norm``'s least-squares slope and correlation on the exact one over that buffer's
steps that go on (1 and 1 for a ``u^_H`` that equals ``u_H`` up to a constant). ``--no-bound``
scores the learned ``u^_H`` without the bound, to show what the bound takes away.
``--fresh-fits SEED ...`` fits a new ``u^_H`` from scratch on RUN's first ``--answers`` answers
(all by default; skipped answers are not counted) for each seed, with RUN's final ``T^_A``,
``--members`` and ``--pessimism``, to show how much of the answer is the fit's seed and how much
the answers themselves. ``--episodes`` (default 20) evaluation episodes score each route.

    python benchmarks/route_values.py runs/eps_d4_lam2_seed0 runs/sac_d4_seed0 runs/eps_oracle_d4_lam2_seed0 \
        --oracle --out route_values_d4_seed0.json

The first PATHS run is the reference route the others are compared with. Hand-written: no library
scores a fixed set of paths under a run's own shaped reward.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import tempfile
from pathlib import Path
from types import ModuleType
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase

from eps_torchrl.evaluation.rollouts import load_trajectories
from eps_torchrl.preferences import PreferenceDataset
from eps_torchrl.preferences.models import preference_accuracy
from eps_torchrl.preferences.preference_model import RewardFitter
from eps_torchrl.training.checkpoint import restore_replay_buffer
from eps_torchrl.training.config import SYNTHETIC_HUMANS, register_schema
from eps_torchrl.training.trained import load_run_checkpoint, preference_state
from eps_torchrl.transforms import ReshapedReward
from eps_torchrl.transforms.reshaped_reward import SURROGATE

REPO = Path(__file__).resolve().parents[1]


# The rebuilt runs' folders (the recipe writes its config there), removed when the script ends.
SCRATCH = tempfile.TemporaryDirectory(prefix="route_values_")


@functools.cache
def run_state(run: Path) -> dict[str, Any]:
    """RUN's checkpoint, read once however many rewards are rebuilt from it (read-only here)."""
    return load_run_checkpoint(run, key="run")


def eps_recipe() -> ModuleType:
    """``recipes/eps_sac.py`` as a module (recipes are scripts, not package modules)."""
    spec = importlib.util.spec_from_file_location("recipe_eps_sac", REPO / "recipes" / "eps_sac.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build_learner(cfg: DictConfig, oracle: bool, **overrides: Any) -> Any:
    """The preference learner RUN's recipe builds from its config ``cfg`` (untrained), with
    ``overrides`` on top."""
    register_schema()
    # A constant lambda: the rebuilt reward is scored per unit of lambda, and a budget's dual
    # variable would need the SAC run it was held to. No comparison runs: their episodes are not
    # needed here, and a moved grid's relative paths would not be found.
    fresh = {"run_dir": tempfile.mkdtemp(dir=SCRATCH.name), "logger": {"backend": "none"}, "resume": None,
             "lam_schedule": "constant", "lam_warmup": 0, "lam_budget": 0, "oracle": oracle,
             "compare": {"sac_run": None, "expected_run": None}, **overrides}
    return eps_recipe().build(OmegaConf.merge(cfg, fresh)).run.preferences


def rebuilt_learner(run: Path, oracle: bool = False) -> tuple[Any, float, dict[str, Any], TensorDictBase]:
    """RUN's preference learner as its recipe builds it (its ``shaping`` is the reshaped reward),
    SAC's gamma, RUN's config and RUN's replay buffer (flat, without stored ``u``). Learned: its
    final ``u^_H`` and normaliser loaded. ``oracle``: her exact ``u_H``, normalised over that
    buffer (the transitions RUN trained on)."""
    state = run_state(run)
    cfg = OmegaConf.create(state["config"])
    if cfg.method != "eps" or cfg.oracle or cfg.domain.name not in ("d1", "d2", "d3", "d4"):
        raise ValueError(f"{run} is a {cfg.method} run (oracle={cfg.oracle}) on {cfg.domain.name}; "
                         "allowed: a learned EPS run on d1-d4")
    if cfg.human.kind not in SYNTHETIC_HUMANS:  # rebuilding would start her labelling service
        raise ValueError(f"{run} was labelled by human.kind={cfg.human.kind!r}; allowed: a synthetic human "
                         f"{sorted(SYNTHETIC_HUMANS)}")
    learner = build_learner(cfg, oracle)
    storage = restore_replay_buffer(state).storage
    data = storage[: storage.shape[0]].reshape(-1).exclude(SURROGATE)
    if oracle:  # her exact u_H over the same transitions the learned u^_H was normalised on
        learner.shaping.refit(data)
    else:
        saved = preference_state(state)
        learner.model.load_state_dict(saved)
        learner.shaping.normalizer.load_state_dict(saved["normalizer"])
    return learner, float(cfg.sac.gamma), OmegaConf.to_container(cfg), data


@torch.no_grad()
def route_terms(shaping: ReshapedReward, gamma: float, paths_run: Path, episodes: int = 20) -> dict[str, Any]:
    """Mean discounted ``r_A`` (A) and ``u_norm`` (H, with ``shaping``'s bound: the learned
    reward's, none for the exact ``u_H``) over the first ``episodes`` evaluation episodes of
    ``paths_run``."""
    ep = load_trajectories(paths_run / "eval_trajectories.pt")[:episodes]
    mask = ep["mask"]
    flat = ep.reshape(-1).exclude(SURROGATE)
    lam, weight = shaping.lam, shaping.task_weight
    shaping.lam, shaping.task_weight = 1.0, 0.0  # shaped_reward is then the human term alone
    try:
        human = shaping.shaped_reward(flat).reshape(mask.shape)
    finally:
        shaping.lam, shaping.task_weight = lam, weight
    task = ep["next", "reward"].reshape(mask.shape)
    discount = gamma ** torch.arange(mask.shape[-1], dtype=human.dtype)
    return {"paths_of": paths_run.name, "path": str(paths_run), "episodes": int(mask.shape[0]),
            "A": ((task * mask) * discount).sum(-1).mean().item(),
            "H": ((human * mask) * discount).sum(-1).mean().item(),
            "length": mask.sum(-1).float().mean().item()}


def crossover(ref: dict[str, Any], other: dict[str, Any]) -> tuple[float | None, str]:
    """Where ``r~ = A + lambda H`` (lambda >= 0) prefers ``other``'s route to ``ref``'s: the lambda
    at which the two are equal, and on which side ``other`` wins ("above" or "below" it), or
    (None, "always" / "never" / "tie") where no lambda >= 0 changes the order."""
    gain_h, loss_a = other["H"] - ref["H"], ref["A"] - other["A"]
    if gain_h == 0:
        return None, "always" if loss_a < 0 else ("never" if loss_a > 0 else "tie")
    lam = loss_a / gain_h
    if lam <= 0:  # the order at lambda 0 holds at every lambda
        return None, "always" if gain_h > 0 else "never"
    return lam, "above" if gain_h > 0 else "below"


def routes(shaping: ReshapedReward, gamma: float, paths: list[Path], episodes: int) -> list[dict[str, Any]]:
    """Every route's A and H under ``shaping``, and each route's crossover lambda against the first
    (``crossover_lam``, and ``other_preferred``: on which side of it)."""
    rows = [route_terms(shaping, gamma, p, episodes) for p in paths]
    for r in rows[1:]:
        r["crossover_lam"], r["other_preferred"] = crossover(rows[0], r)
    return rows


@torch.no_grad()
def calibration(learned: ReshapedReward, exact: ReshapedReward, data: TensorDictBase,
                n: int = 8192) -> dict[str, float]:
    """The learned ``u_norm``'s least-squares slope and correlation on the exact ``u_norm`` (both
    before any bound), over
    ``n`` of ``data``'s steps that do not end an episode (where both are compared without the
    saturated goal and pit steps)."""
    order = torch.randperm(data.shape[0], generator=torch.Generator().manual_seed(0))  # one sample for all
    sample = data[order[:n]]
    going_on = ~sample["next", "terminated"].reshape(-1).bool()
    a = learned.normalizer(learned.surrogate_u(sample)).reshape(-1)[going_on]
    b = exact.normalizer(exact.surrogate_u(sample)).reshape(-1)[going_on]
    a, b = a - a.mean(), b - b.mean()
    return {"slope_on_exact": float((a * b).sum() / (b * b).sum()),
            "correlation_with_exact": float(torch.corrcoef(torch.stack([a, b]))[0, 1]),
            "std_learned": float(a.std()), "std_exact": float(b.std()), "steps": int(going_on.sum())}


def answers(learner: Any, run: Path) -> tuple[TensorDictBase, torch.Tensor]:
    """RUN's answered pairs (prepared for its model) and their labels."""
    pairs, labels = PreferenceDataset.load(run / "preferences.npz").trainable()
    return learner.model.prepare(pairs), labels


@torch.no_grad()
def answers_accuracy(learner: Any, pairs: TensorDictBase, labels: torch.Tensor) -> float:
    """The model's accuracy on RUN's own answers (the fit's training set)."""
    return preference_accuracy(learner.model.logits(pairs), labels)


def fresh_fit(run: Path, data: TensorDictBase, seed: int, answered: int | None, members: int,
              pessimism: float, epochs: int) -> tuple[Any, float, int]:
    """A new ``u^_H`` (``members`` networks, initialised from ``seed``) fitted for ``epochs`` on RUN's
    first ``answered`` answers, beside RUN's final ``T^_A``; its normaliser refit on RUN's buffer.
    Returns the learner, its accuracy on those answers and how many it fitted."""
    state = run_state(run)
    cfg = OmegaConf.create(state["config"])
    learner = build_learner(cfg, oracle=False, seed=seed,
                            preferences={"members": members, "pessimism": pessimism})
    learner.model.dynamics.load_state_dict(preference_state(state)["dynamics"])
    pairs, labels = answers(learner, run)
    pairs, labels = pairs[:answered], labels[:answered]
    RewardFitter(epochs=epochs, lr=cfg.preferences.reward_lr)(learner.model, pairs, labels, seed=seed)
    learner.shaping.refit(data[torch.randperm(data.shape[0])[:learner.schedule.normalizer_samples]])
    return learner, answers_accuracy(learner, pairs, labels), len(labels)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="the learned EPS run whose u^_H and buffer are read")
    ap.add_argument("paths", nargs="+", type=Path,
                    help="runs whose evaluation episodes are the routes; the first is the reference")
    ap.add_argument("--oracle", action="store_true", help="also score with her exact u_H")
    ap.add_argument("--no-bound", action="store_true", help="also score the learned u^_H without the bound")
    ap.add_argument("--fresh-fits", type=int, nargs="*", default=[], metavar="SEED",
                    help="also fit a new u^_H from scratch on RUN's answers, once per seed")
    ap.add_argument("--answers", type=int, help="with --fresh-fits: the first this many answers (default all)")
    ap.add_argument("--members", type=int, default=1, help="with --fresh-fits: ensemble members (default 1)")
    ap.add_argument("--pessimism", type=float, default=0.0, help="with --fresh-fits: u = mean - this * std")
    ap.add_argument("--epochs", type=int, default=100, help="with --fresh-fits: the fit's epochs (default 100)")
    ap.add_argument("--episodes", type=int, default=20, help="evaluation episodes per route (default 20)")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    for name in ("answers", "members", "epochs", "episodes"):
        if getattr(args, name) is not None and getattr(args, name) <= 0:
            ap.error(f"--{name} {getattr(args, name)}: allowed: a positive number")
    learner, gamma, cfg, data = rebuilt_learner(args.run)
    exact = rebuilt_learner(args.run, oracle=True)[0].shaping if args.oracle else None

    def scored(name: str, shaping: ReshapedReward, **extra: Any) -> dict[str, Any]:
        row = {"surrogate": name, "bound": shaping.bound, **extra,
               "routes": routes(shaping, gamma, args.paths, args.episodes)}
        if exact is not None and shaping is not exact:
            row["calibration"] = calibration(shaping, exact, data)
        return row

    pairs, labels = answers(learner, args.run)
    final = json.loads((args.run / "eval.json").read_text()) if (args.run / "eval.json").is_file() else {}
    found = {"run": args.run.name, "run_path": str(args.run), "run_lam_start": cfg["lam"],
             "run_lam_final": final.get("lam_final", cfg["lam"]),  # a budget's dual ends elsewhere
             "run_lam_schedule": cfg.get("lam_schedule", "constant"), "gamma": gamma,
             "scores": [scored("learned u^_H", learner.shaping,
                               answers_accuracy=answers_accuracy(learner, pairs, labels))]}
    if args.no_bound:
        bound, learner.shaping.bound = learner.shaping.bound, "none"
        found["scores"].append(scored("learned u^_H, no bound", learner.shaping))
        learner.shaping.bound = bound
    if exact is not None:
        found["scores"].append(scored("exact u_H", exact))
    for seed in args.fresh_fits:
        fitted, accuracy, used = fresh_fit(args.run, data, seed, args.answers, args.members, args.pessimism,
                                           args.epochs)
        found["scores"].append(scored(f"a fresh u^_H, seed {seed}", fitted.shaping, answers_accuracy=accuracy,
                                      fit={"seed": seed, "answers": used,
                                           "members": args.members, "pessimism": args.pessimism,
                                           "epochs": args.epochs}))
    for s in found["scores"]:
        cal = s.get("calibration")
        head = f"{args.run.name}, {s['surrogate']} (bound {s['bound']})"
        if cal:
            head += (f": slope on exact {cal['slope_on_exact']:.3f}, "
                     f"correlation {cal['correlation_with_exact']:.3f}")
        if "answers_accuracy" in s:
            head += f", accuracy on its answers {s['answers_accuracy']:.3f}"
        print(head)
        for r in s["routes"]:
            if "other_preferred" not in r:
                cross = "the reference"
            elif r["crossover_lam"] is None:
                cross = f"preferred to the reference: {r['other_preferred']}"
            else:
                cross = f"preferred {r['other_preferred']} lambda {r['crossover_lam']:.2f}"
            print(f"  route of {r['paths_of']}: A {r['A']:+.2f}, H {r['H']:+.2f}, "
                  f"length {r['length']:.1f}, {cross}")
    if args.out:
        args.out.write_text(json.dumps(found, indent=1) + "\n")


if __name__ == "__main__":
    main()
