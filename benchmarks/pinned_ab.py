"""Two commands side by side, each pinned to its own core, then swapped: wall time and page faults.

The way to measure a whole-run speed claim on a shared 2-core machine: A runs on core 0 while B
runs on core 1, then A on core 1 while B on core 0, so both see the same neighbour and the same
core. Each command gets one torch/BLAS thread. Per run it records the wall time and the minor
page faults (``os.wait4``'s rusage: a change that frees large temporaries can cost faults in
the process beside it), and it reports B's speed-up over A per pair and overall.

    python benchmarks/pinned_ab.py --a "python recipes/sac.py domain=d1 frames=4000 run_dir=runs/ab/a" \\
        --b "python recipes/sac.py domain=d1 frames=4000 run_dir=runs/ab/b" [--cwd-a DIR] [--cwd-b DIR]

``--cwd-a`` / ``--cwd-b`` run the commands in two checkouts (old code against new). The commands
are run by the shell, so a command should write to its own run folder, distinct for A and B.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def start(command: str, cwd: Path, core: int, log: Path) -> subprocess.Popen:
    """Starts ``command`` in ``cwd`` on one core with one thread, its output to ``log``."""
    if core not in os.sched_getaffinity(0):
        raise SystemExit(f"core {core} is not available to this process (available: "
                         f"{sorted(os.sched_getaffinity(0))}); pinned pairs need two cores")
    log.parent.mkdir(parents=True, exist_ok=True)
    out = log.open("w")
    return subprocess.Popen(command, shell=True, cwd=cwd, stdout=out, stderr=subprocess.STDOUT,
                            env={**os.environ, **ONE_THREAD},
                            preexec_fn=lambda: os.sched_setaffinity(0, {core}))


def wait_all(procs: dict[str, subprocess.Popen], started: float) -> dict[str, dict]:
    """Waits for every process as it ends: its wall seconds, minor faults (children included), exit code."""
    by_pid = {p.pid: arm for arm, p in procs.items()}
    found = {}
    while by_pid:
        pid, status, usage = os.wait4(-1, 0)  # whichever ends first, so each wall is its own
        if pid not in by_pid:
            continue
        arm = by_pid.pop(pid)
        procs[arm].returncode = os.waitstatus_to_exitcode(status)
        found[arm] = {"wall_s": round(time.perf_counter() - started, 2), "minor_faults": usage.ru_minflt,
                      "returncode": procs[arm].returncode}
    return found


def pair(commands: dict[str, str], cwds: dict[str, Path], cores: dict[str, int], logs: Path) -> dict:
    """Runs A and B at once on their cores; each one's measurements."""
    t0 = time.perf_counter()
    procs = {arm: start(commands[arm], cwds[arm], cores[arm], logs / f"{arm}_core{cores[arm]}.log")
             for arm in ("a", "b")}
    found = {arm: {**f, "core": cores[arm]} for arm, f in sorted(wait_all(procs, t0).items())}
    for arm, f in found.items():
        if f["returncode"] != 0:
            raise SystemExit(f"command {arm.upper()} exited with {f['returncode']} on core {f['core']}; "
                             f"its output: {logs / f'{arm}_core{cores[arm]}.log'}")
    return found


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", required=True, help="the baseline command (a shell command line)")
    ap.add_argument("--b", required=True, help="the command compared with it")
    ap.add_argument("--cwd-a", type=Path, default=Path.cwd(), help="folder A runs in (default: here)")
    ap.add_argument("--cwd-b", type=Path, default=Path.cwd(), help="folder B runs in (default: here)")
    ap.add_argument("--cores", type=int, nargs=2, default=(0, 1), help="the two cores to pin to")
    ap.add_argument("--before-each", default="",
                    help="a shell command run before each pair, e.g. to remove the run folders")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/pinned_ab.json"))
    args = ap.parse_args()
    for name, cwd in (("--cwd-a", args.cwd_a), ("--cwd-b", args.cwd_b)):
        if not cwd.is_dir():
            raise SystemExit(f"{name}={cwd} is not a folder; allowed: an existing folder to run the command in")
    logs = args.out.with_suffix("")  # each run's output, beside the results file
    commands, cwds = {"a": args.a, "b": args.b}, {"a": args.cwd_a.resolve(), "b": args.cwd_b.resolve()}
    pairs = []
    for swap in (False, True):
        if args.before_each:
            subprocess.run(args.before_each, shell=True, check=True)
        c0, c1 = args.cores[::-1] if swap else args.cores
        found = pair(commands, cwds, {"a": c0, "b": c1}, logs / ("swapped" if swap else "first"))
        found["b_speedup_over_a"] = round(found["a"]["wall_s"] / found["b"]["wall_s"], 3)
        pairs.append(found)
        print(json.dumps(found), flush=True)
    total = {arm: sum(p[arm]["wall_s"] for p in pairs) for arm in ("a", "b")}
    result = {"a": args.a, "b": args.b, "cwd_a_is_cwd_b": args.cwd_a.resolve() == args.cwd_b.resolve(),
              "threads_per_command": 1, "pairs": pairs,
              "b_speedup_over_a": round(total["a"] / total["b"], 3),
              "command": " ".join(shlex.quote(a) for a in sys.argv)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({"b_speedup_over_a": result["b_speedup_over_a"]}))


if __name__ == "__main__":
    main()
