"""Labelling service throughput: answers per second and latency over loopback HTTP.

Each answer is one SQLite transaction with ``synchronous=FULL`` committed before the reply,
so this measures the cost of "nothing acknowledged is ever lost".

    python benchmarks/labelling_service.py [--answers 600] [--people 1 4]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import torch

from eps_torchrl.envs import make_navigation
from eps_torchrl.labelling import LabellingServer, LabelStore, navigation_clips

RESULTS = Path(__file__).parent / "results"


def post(url: str, body: dict) -> None:
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST")
    with urllib.request.urlopen(req, timeout=30) as reply:
        reply.read()


def run(answers: int, people: int, folder: Path) -> dict[str, float]:
    env = make_navigation("d1", batch_size=2 * answers, seed=0)
    torch.manual_seed(0)
    pairs = env.rollout(10, break_when_any_done=False).reshape(answers, 2, 10)
    store = LabelStore(folder / f"labels_{people}.sqlite")
    store.add_pairs(pairs, navigation_clips(pairs, 7))
    server = LabellingServer(store, port=0, token="t").start()
    host, port = server.httpd.server_address[:2]
    url = f"http://{host}:{port}/api/answer?token=t"
    latencies: list[float] = []

    def person(i: int) -> None:
        for pair_id in range(1 + i, answers + 1, people):
            start = time.perf_counter()
            post(url, {"pair_id": pair_id, "who": f"p{i}", "choice": "left"})
            latencies.append(time.perf_counter() - start)

    threads = [threading.Thread(target=person, args=(i,)) for i in range(people)]
    start = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - start
    server.stop()
    assert len(store.answers()) == answers
    latencies.sort()
    return {"people": people, "answers": answers, "answers_per_s": answers / wall,
            "latency_ms_p50": 1e3 * statistics.median(latencies),
            "latency_ms_p99": 1e3 * latencies[int(0.99 * (len(latencies) - 1))]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--answers", type=int, default=600)
    parser.add_argument("--people", type=int, nargs="+", default=[1, 4])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        rows = [run(args.answers, p, Path(folder)) for p in args.people]
    for row in rows:
        print(f"{row['people']} people: {row['answers_per_s']:.0f} answers/s, latency p50 "
              f"{row['latency_ms_p50']:.1f} ms, p99 {row['latency_ms_p99']:.1f} ms")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "labelling_service.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
