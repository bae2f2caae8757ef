"""Cost of a replay batch from an EPS buffer with ``u`` stored on insert against ``u`` evaluated
on every sample (the transform before), for learned ``u^_H`` and the oracle.

Both arms sample the same storage in this process, on one thread, alternating rounds and
keeping the best of each: the stored arm is the recipe's buffer; the per-sample arm reads it
through a ``ReshapedReward`` that ignores the stored ``u`` and calls the surrogate, for the
oracle with the 16 draws it used per sample. Also times storing ``u`` for one collection's
transitions (the insert's extra cost) and a refresh of the whole buffer (after a ``u^_H`` fit).

    python benchmarks/stored_u_cost.py [--updates 140] [--rounds 5]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from presample_cost import filled_eps_parts
from torchrl.data import TensorDictReplayBuffer

from eps_torchrl.training.config import register_schema
from eps_torchrl.transforms import ReshapedReward


class PerSampleReward(ReshapedReward):
    """The transform before ``u`` was stored: the surrogate runs on every sampled batch."""

    def raw_u(self, td):
        return self.surrogate(td["observation"], td["action"]).reshape(td.shape)


def best_ms(fn, n: int, rounds: int) -> float:
    best = float("inf")
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e3


def measure(oracle: bool, updates: int, rounds: int) -> dict:
    cfg, parts, steps = filled_eps_parts([f"oracle={str(oracle).lower()}"])
    s = parts.shaping
    surrogate = s.surrogate
    if oracle:
        human = parts.human
        surrogate = lambda obs, act: human.oracle_surrogate(obs, act, samples=16)  # noqa: E731
    old = PerSampleReward(surrogate, lam=s.lam, normalizer=s.normalizer, bound=s.bound,
                          bound_steps=s.bound_steps)
    per_sample = TensorDictReplayBuffer(storage=parts.buffer.storage, batch_size=parts.buffer.batch_size,
                                        transform=old, prefetch=None)
    stored_ms = per_sample_ms = float("inf")
    for _ in range(rounds):  # alternate the arms
        stored_ms = min(stored_ms, best_ms(parts.buffer.sample, updates, 1))
        per_sample_ms = min(per_sample_ms, best_ms(per_sample.sample, updates, 1))
    batch = steps.reshape(-1)[: cfg.collect.frames_per_batch]  # one collection's transitions
    insert_ms = best_ms(lambda: s.inv(batch), 1, rounds)
    refresh_ms = best_ms(lambda: s.refresh(parts.buffer.storage), 1, rounds)
    return {"oracle": oracle, "buffer_steps": len(parts.buffer), "batch": parts.buffer.batch_size,
            "ms_per_batch": {"u_stored": round(stored_ms, 3), "u_per_sample": round(per_sample_ms, 3)},
            "ratio": round(per_sample_ms / stored_ms, 2),
            "ms_to_store_u_of_one_collection": round(insert_ms, 2),
            "collection_transitions": batch.numel(), "ms_to_refresh_the_buffer": round(refresh_ms, 2),
            "updates_per_collection": updates}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=140, help="updates after one collection (D1: 140)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/stored_u_cost.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    register_schema()
    results = [measure(oracle, args.updates, args.rounds) for oracle in (False, True)]
    print(json.dumps(results, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
