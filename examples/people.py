"""The EPS of ``compose_eps.py`` with people answering in a browser instead of a synthetic human.

Only the labeler changes: a local labelling service shows each pair of segments as two paths on
the ford layout, and whoever opens the printed URL answers which one the robot should have
taken. Every round waits for its answers (``--timeout`` seconds at most; late answers join the
next round). The label database keeps every answer, so a stopped run loses none.

    python examples/people.py --frames 4000 --db ford_labels.sqlite
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))  # compose_eps.py beside this file
from compose_eps import FORD, train  # noqa: E402

from eps_torchrl.labelling import domain_png, navigation_clips, start_web_labeler  # noqa: E402


def train_with_people(frames: int = 4000, db: str | Path = "ford_labels.sqlite", port: int = 8765,
                      timeout_s: float = 600.0, info_path: str | Path | None = None) -> dict[str, float]:
    """Starts the labelling service, trains with its answers, stops it; returns ``train``'s metrics."""
    people = start_web_labeler(db, domain_png(FORD), lambda pairs: navigation_clips(pairs, FORD.size),
                               wait=True, timeout_s=timeout_s, port=port, info_path=info_path)
    try:
        return train(frames, labeler=people)
    finally:
        people.close()


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=4000)
    ap.add_argument("--db", type=Path, default=Path("ford_labels.sqlite"))
    ap.add_argument("--port", type=int, default=8765, help="0: any free port")
    ap.add_argument("--timeout", type=float, default=600.0, help="the longest wait for one round")
    args = ap.parse_args()
    torch.set_num_threads(1)
    result = train_with_people(args.frames, args.db, args.port, args.timeout)
    print(", ".join(f"{k} {v:.2f}" for k, v in result.items()
                    if k in ("success_rate", "return_mean", "explicability", "bridge_rate", "answers")))
