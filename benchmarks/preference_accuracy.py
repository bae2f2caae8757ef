"""Held-out preference accuracy of the expectation (EPS) and Bradley-Terry models on a domain.

Segments are random-action slices from exploring-start rollouts, or with ``--buffer`` slices
of a recipe checkpoint's replay buffer (as Algorithm 1 queries them); the domain's default
synthetic human labels ``--queries`` training pairs and 1,000 held-out pairs; ``T^_A`` is
fitted first, then each reward model on its labels. Prints and writes JSON.

With ``--selector entropy`` (or ``disagreement``) the ``--queries`` labels are asked in
``--rounds`` equal rounds: the first uniformly from a pool of ``--pool`` unlabelled candidate
pairs, each later one by the selector over the pool's rest, scored by the model refitted on
the labels so far (each model picks its own queries; only the chosen pairs are labelled).

    python benchmarks/preference_accuracy.py [--domain d1] [--queries 500] [--epochs 100]
    python benchmarks/preference_accuracy.py --buffer runs/sac/d1/seed0/checkpoints/last.pt
    python benchmarks/preference_accuracy.py --buffer … --selector entropy --rounds 5
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from eps_torchrl.envs import make_navigation
from eps_torchrl.humans import make_human
from eps_torchrl.modules import GaussianDynamics, SurrogateReward
from eps_torchrl.preferences import make_selector, sample_pairs, segment_buffer
from eps_torchrl.preferences.models import expectation_logits, preference_accuracy
from eps_torchrl.training.checkpoint import load_checkpoint, restore_replay_buffer
from eps_torchrl.training.fit import (
    bradley_terry_pair_logits,
    expectation_pair_logits,
    fit_dynamics,
    fit_reward,
    with_log_t_hat,
)


def random_pairs(domain: str, n: int, k: int, seed: int):
    env = make_navigation(domain, batch_size=2 * n, seed=seed, exploring_starts=1.0)
    return env.rollout(k, break_when_any_done=False).reshape(n, 2, k)


def buffer_pairs(checkpoint: Path, k: int):
    """A pair sampler over the replay buffer saved in a recipe checkpoint."""
    segments = segment_buffer(restore_replay_buffer(load_checkpoint(checkpoint)), k)
    return lambda n: sample_pairs(segments, n)


def fit_model(name: str, pairs, labels, dynamics, size: float, args: argparse.Namespace):
    """A fresh reward model of ``name`` fitted on the labelled pairs; returns its logits function."""
    reward = SurrogateReward(2, 2, obs_range=(0.0, size), members=args.members)
    if name == "expectation":
        logits = lambda p, m=reward: expectation_pair_logits(m, dynamics, p)
    else:
        logits = lambda p, m=reward: bradley_terry_pair_logits(m, p)
    fit_reward(reward, logits, pairs, labels, epochs=args.epochs, lr=1e-3, seed=args.seed)
    return logits


def ask_and_fit(name: str, pool, human, dynamics, size: float, args: argparse.Namespace):
    """Labels ``args.queries`` pool pairs in ``args.rounds`` rounds, refitting ``name``'s model
    from scratch after each; returns the last model's logits function and its label count."""
    per_round = args.queries // args.rounds
    chosen = torch.randperm(pool.shape[0], generator=torch.Generator().manual_seed(args.seed))[:per_round]
    labels = human.label(pool[chosen])["label"]
    logits = fit_model(name, pool[chosen], labels, dynamics, size, args)
    for r in range(1, args.rounds):
        rest = torch.ones(pool.shape[0], dtype=torch.bool)
        rest[chosen] = False
        rest = rest.nonzero().squeeze(-1)
        picked = rest[make_selector(args.selector, logits, seed=args.seed + r - 1)(pool[rest], per_round)]
        chosen = torch.cat([chosen, picked])
        labels = torch.cat([labels, human.label(pool[picked])["label"]])
        logits = fit_model(name, pool[chosen], labels, dynamics, size, args)
    return logits, int(chosen.shape[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domain", default="d1")
    ap.add_argument("--queries", type=int, default=500)
    ap.add_argument("--segment", type=int, default=10)
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--buffer", type=Path, default=None, help="a recipe checkpoint to slice")
    ap.add_argument("--selector", default="uniform", choices=["uniform", "entropy", "disagreement"])
    ap.add_argument("--rounds", type=int, default=1, help="rounds the queries are asked in")
    ap.add_argument("--pool", type=int, default=5000, help="unlabelled candidate pairs (with --rounds > 1)")
    ap.add_argument("--members", type=int, default=1, help="reward ensemble size")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/preference_accuracy.json"))
    args = ap.parse_args()
    if args.rounds < 1 or args.queries % args.rounds:
        ap.error(f"--rounds={args.rounds} must be >= 1 and divide --queries={args.queries}")
    if args.rounds == 1:
        args.pool = args.queries  # one round of uniform queries: the pool is the training set
    elif args.selector == "uniform":
        ap.error("--rounds > 1 needs --selector entropy or disagreement")
    if args.selector == "disagreement" and args.members < 2:
        ap.error("--selector disagreement needs --members >= 2")
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    human = make_human(args.domain, seed=args.seed)
    size = float(human.layout.size)
    if args.buffer is None:
        pool = random_pairs(args.domain, args.pool, args.segment, args.seed)
        test = random_pairs(args.domain, 1000, args.segment, args.seed + 1)
    else:
        draw = buffer_pairs(args.buffer, args.segment)
        pool, test = draw(args.pool), draw(1000)
    y_test = human.label(test)["label"]
    p = human.preference_probability(test)
    dynamics = GaussianDynamics(2, 2, obs_range=(0.0, size), walls=human.layout.wall_mask())
    transitions = make_navigation(args.domain, batch_size=256, seed=args.seed + 2,
                                  exploring_starts=1.0).rollout(80, break_when_any_done=False)
    t0 = time.perf_counter()
    fit_dynamics(dynamics, transitions, steps=3000)
    pool, test = with_log_t_hat(dynamics, pool), with_log_t_hat(dynamics, test)
    oracle_u = human.oracle_surrogate(test["observation"], test["action"])
    true_log_t = human.world.motion.log_prob(test["observation"], test["action"],
                                             test["next", "observation"])
    ceiling = preference_accuracy(expectation_logits(oracle_u, torch.full_like(oracle_u, -20.0),
                                                     true_log_t), y_test)
    result = {"domain": args.domain, "queries": args.queries, "segment": args.segment,
              "segments_from": str(args.buffer) if args.buffer else "random actions",
              "selector": args.selector, "rounds": args.rounds, "pool": args.pool,
              "members": args.members, "seed": args.seed,
              "epochs": args.epochs, "dynamics_fit_s": round(time.perf_counter() - t0, 1),
              "human_self_consistency": round(torch.maximum(p, 1 - p).mean().item(), 4),
              "oracle_ceiling": round(ceiling, 4)}
    for name in ("expectation", "bradley_terry"):
        t0 = time.perf_counter()
        logits, labelled = ask_and_fit(name, pool, human, dynamics, size, args)
        with torch.no_grad():
            acc = preference_accuracy(logits(test), y_test)
        result[name] = {"heldout_accuracy": round(acc, 4), "labels": labelled,
                        "fit_s": round(time.perf_counter() - t0, 1)}
    print(json.dumps(result, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
