"""Held-out preference accuracy of finished EPS runs on every listed run's buffer, beside hers.

A run's held-out accuracy depends on the pairs as much as on its ``u^_H``. For every listed run
(same domain and human) this rebuilds ``u^_H`` and ``T^_A`` from its checkpoint and scores them
on 1,000 fresh pairs from *every* listed run's replay buffer, each answered once by a fresh copy
of her; beside each it gives how often her own scores predict those answers (no model beats
that). A poor model scores low on every buffer; a buffer whose pairs it was never taught scores
low for every model. On the navigation domains it splits each accuracy by whether a segment of
the pair falls into the pit, and gives the model's mean step score (``u^_H + log T^_A``) at the
pit steps and elsewhere beside hers.

    python benchmarks/preference_accuracy_by_buffer.py runs/bound_nt/unbiased_d1_lam1.0_seed{1,2}
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import torch

from eps_torchrl.humans import make_human
from eps_torchrl.preferences import sample_pairs, segment_buffer
from eps_torchrl.preferences.models import her_scores_accuracy, preference_accuracy
from eps_torchrl.training.checkpoint import restore_replay_buffer
from eps_torchrl.training.preference_outputs import human_settings
from eps_torchrl.training.trained import checkpoint_of, load_trained_preferences


def pit_pairs(pairs: Any) -> torch.Tensor | None:
    """Which pairs have a segment that falls into a pit (navigation buffers), else ``None``."""
    if ("next", "pit") not in pairs.keys(include_nested=True):
        return None
    return pairs["next", "pit"].reshape(pairs.shape[0], -1).any(-1)


def step_scores_at_the_pit(hook: Any, her: Any, pairs: Any) -> dict[str, float]:
    """Mean step score at the steps that fall into the pit and at the others: the model's
    (``u^_H + log T^_A``, its ensemble mean) beside hers. Her answers between a pit segment and
    another are all but certain, so they teach the pit only as "bad enough"; this says how bad."""
    with torch.no_grad():
        u_mean, _ = hook.reward.predict(pairs["observation"], pairs["action"])
        model = u_mean.mean(-1) + hook.dynamics.log_prob(pairs).mean(-1)
    hers = her.step_scores(pairs)
    at_pit = pairs["next", "pit"].reshape(hers.shape)
    return {"model_step_score_pit": round(model[at_pit].mean().item(), 2),
            "model_step_score_other": round(model[~at_pit].mean().item(), 2),
            "her_step_score_pit": round(hers[at_pit].mean().item(), 2),
            "her_step_score_other": round(hers[~at_pit].mean().item(), 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="learned-EPS run folders (or checkpoints)")
    ap.add_argument("--pairs", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0, help="seeds the pairs and her answers")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/preference_accuracy_by_buffer.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    paths = [checkpoint_of(run).resolve() for run in args.runs]
    if len(set(paths)) != len(paths):
        raise SystemExit(f"runs {[str(r) for r in args.runs]} name one checkpoint twice; give each run once")
    loaded = {str(run): load_trained_preferences(run) for run in args.runs}
    drlhp = [name for name, run in loaded.items() if getattr(run.model, "dynamics", None) is None]
    if drlhp:
        raise SystemExit(f"{drlhp}: Bradley-Terry (DRLHP) runs have no T^_A; give learned-EPS runs")
    kinds = {(run.config.domain.name, run.config.human.kind) for run in loaded.values()}
    if len(kinds) != 1:
        raise SystemExit(f"runs mix domains or humans {sorted(kinds)}; give runs of one domain and human")
    buffers, rows = {}, []
    for name, run in loaded.items():
        cfg = run.config
        torch.manual_seed(args.seed)
        pairs = sample_pairs(segment_buffer(restore_replay_buffer(run.state), cfg.preferences.segment_length),
                             args.pairs)
        human = human_settings(cfg)
        her = make_human(run.domain.layout, human["measured_kind"], seed=args.seed + 10_000,
                         **human["settings"])
        answers = her.label(pairs)
        keep = ~answers["skipped"]
        buffers[name] = (pairs[keep], answers[keep], her, pit_pairs(pairs[keep]))
    for model_run, trained in loaded.items():
        hook = trained.model
        for pairs_run, (pairs, answers, her, pit) in buffers.items():
            with torch.no_grad():
                logits = hook.logits(pairs).mean(-1)  # the ensemble mean, as preference_accuracy takes it
            row = {"model": model_run, "pairs_from": pairs_run,
                   "accuracy": round(preference_accuracy(logits, answers["label"]), 4),
                   "her_scores_accuracy": round(her_scores_accuracy(answers), 4)}
            if pit is not None and pit.any():
                row |= {"pit_pairs": int(pit.sum()),
                        "accuracy_pit_pairs": round(preference_accuracy(logits[pit], answers["label"][pit]), 4),
                        "accuracy_other_pairs": round(preference_accuracy(logits[~pit], answers["label"][~pit]),
                                                      4),
                        **step_scores_at_the_pit(hook, her, pairs)}
            rows.append(row)
            print(f"u^_H of {model_run} on pairs of {pairs_run}: accuracy {row['accuracy']:.1%}, "
                  f"her scores {row['her_scores_accuracy']:.1%}"
                  + ("" if "pit_pairs" not in row else f"; the {row['pit_pairs']} pairs with a pit step: "
                     f"{row['accuracy_pit_pairs']:.1%}, the others {row['accuracy_other_pairs']:.1%}")
                  + ("" if "her_step_score_pit" not in row else
                     f"; step score at the pit {row['model_step_score_pit']:+.1f} (hers "
                     f"{row['her_step_score_pit']:+.1f}), elsewhere {row['model_step_score_other']:+.1f} "
                     f"(hers {row['her_step_score_other']:+.1f})"))
    domain, human = kinds.pop()
    result = {"domain": domain, "human": human, "pairs": args.pairs, "seed": args.seed, "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
