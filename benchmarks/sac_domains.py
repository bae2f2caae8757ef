"""SAC at its default budget on D1-D4: success, return and wall time, plus each domain's paths.

Runs ``recipes/sac.py`` once per domain (``--jobs`` at a time, one torch thread each), skips
runs that already wrote ``eval.json`` (so a stopped sweep resumes), then writes
``benchmarks/results/sac_domains.{json,md}`` and ``sac_<domain>_paths.png``.

    python benchmarks/sac_domains.py [--domains d1 d2 d3 d4] [--seed 0] [--jobs 2]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run_one(domain: str, seed: int, runs: Path, extra: list[str]) -> dict:
    run_dir = runs / f"sac_{domain}_seed{seed}"
    done = run_dir / "eval.json"
    if not done.is_file():
        cmd = [sys.executable, str(REPO / "recipes" / "sac.py"), f"domain={domain}",
               f"seed={seed}", "logger=csv", f"run_dir={run_dir}", *extra]
        last = run_dir / "checkpoints" / "last.pt"
        if last.is_file():
            cmd.append(f"resume={last}")
        log = runs / f"sac_{domain}_seed{seed}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        with log.open("w") as f:
            subprocess.run(cmd, check=True, stdout=f, stderr=subprocess.STDOUT, cwd=REPO)
    return json.loads(done.read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domains", nargs="+", default=["d1", "d2", "d3", "d4"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--runs", type=Path, default=REPO / "runs" / "bench")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    ap.add_argument("overrides", nargs="*", help="extra recipe overrides, e.g. frames=40000")
    args = ap.parse_args()
    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(lambda d: run_one(d, args.seed, args.runs, args.overrides),
                                args.domains))
    args.out.mkdir(parents=True, exist_ok=True)
    rows = ["| domain | success | pit | return | episode length | frames | wall s |",
            "|---|---|---|---|---|---|---|"]
    for r in results:
        shutil.copy(args.runs / f"sac_{r['domain']}_seed{args.seed}" / "paths.png",
                    args.out / f"sac_{r['domain']}_paths.png")
        rows.append(f"| {r['domain']} | {r['success_rate']:.0%} | {r['failure_rate']:.0%} | "
                    f"{r['return_mean']:.1f} ± {r['return_std']:.1f} | {r['episode_length']:.1f} | "
                    f"{r['frames']} | {r['wall_seconds']:.0f} |")
    (args.out / "sac_domains.json").write_text(json.dumps(results, indent=2) + "\n")
    note = (f"SAC, seed {args.seed}, default budget, {results[0]['episodes']} deterministic "
            f"evaluation episodes from the start cell; {args.jobs} runs at a time on 2 cores.\n\n")
    (args.out / "sac_domains.md").write_text(note + "\n".join(rows) + "\n")
    print(note + "\n".join(rows))


if __name__ == "__main__":
    main()
