"""Where a training process spends its time: a py-spy raw profile as inclusive shares per frame.

    py-spy record -p PID -d 60 -r 50 -f raw -o group.txt     # a running group, from outside
    python benchmarks/profile_summary.py group.txt --match ReshapedReward.forward StackedSACUpdater.__call__

py-spy samples a live process without touching it, so a grid's own groups can be profiled while
they train. Each line of its raw output is a ``;``-joined stack and a sample count; a frame's
inclusive share is the fraction of the main thread's samples whose stack holds it (counted
once per stack; other threads, such as tqdm's idle monitor, are left out).
Hand-written because py-spy's own outputs are flame graphs and speedscope files, not a table.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections import Counter
from pathlib import Path

THREAD = "Thread._bootstrap "  # the root frame of every thread but the main one (tqdm's monitor...)
SITE = re.compile(r" \(\S*?/(site-packages|eps_torchrl|recipes)/")


def frame_name(frame: str) -> str:
    """``func (path/to/file.py:line)`` with the install prefix dropped."""
    return SITE.sub(lambda m: " (" + ("" if m.group(1) == "site-packages" else m.group(1) + "/"), frame)


def read_stacks(path: Path) -> tuple[list[tuple[set[str], int]], int]:
    """Each sampled stack of a py-spy raw profile as (its frame names, its sample count), and the
    number of lines that are not a stack (py-spy writes a frame name holding a newline as two
    lines; those samples are left out and counted)."""
    stacks, unparsed = [], 0
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack.strip() or not count.isdigit():
            unparsed += 1
            continue
        stacks.append(({frame_name(f) for f in stack.split(";")}, int(count)))
    if not stacks:
        raise ValueError(f"{path} holds no py-spy raw lines (';'-joined stack, then a count)")
    return stacks, unparsed


def summary(path: Path, match: list[str], top: int) -> dict:
    """The ``top`` frames by inclusive share of the main thread's samples, and for each ``match``
    substring the share of those samples whose stack holds a frame that contains it."""
    every, unparsed = read_stacks(path)
    stacks = [(names, n) for names, n in every if not any(f.startswith(THREAD) for f in names)]
    total = sum(n for _, n in stacks)
    if not total:
        raise ValueError(f"{path} holds no samples of the main thread")
    shares: Counter = Counter()
    for names, n in stacks:
        for name in names:
            shares[name] += n
    matched = {m: round(100 * sum(n for names, n in stacks if any(m in f for f in names)) / total, 1)
               for m in match}
    return {"profile": str(path), "main_thread_samples": total, "unparsed_lines": unparsed,
            "matched_percent": matched,
            "top_percent": {f: round(100 * n / total, 1) for f, n in shares.most_common(top)}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("profiles", nargs="+", type=Path, help="py-spy raw outputs (-f raw)")
    parser.add_argument("--match", nargs="*", default=[], help="frame substrings to report the share of")
    parser.add_argument("--top", type=int, default=25, help="frames listed by inclusive share")
    args = parser.parse_args(argv)
    if args.top < 0:
        parser.error(f"--top is {args.top}; give 0 or more")
    for p in args.profiles:
        if not p.is_file():
            parser.error(f"{p} is not a file")
    try:
        out = [summary(p, args.match, args.top) for p in args.profiles]
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
