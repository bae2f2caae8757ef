"""benchmarks/ holds scripts a user runs, each documented and with --help; results hold results."""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import REPO

BENCHMARKS = REPO / "benchmarks"
SCRIPTS = sorted(BENCHMARKS.glob("*.py"))
SCRIPT_SUFFIXES = {".py", ".sh", ".bash", ".ipynb"}


def test_every_benchmark_has_a_docstring_and_runs_only_as_a_script() -> None:
    assert 10 <= len(SCRIPTS) <= 16, [p.name for p in SCRIPTS]  # about a dozen a user runs
    for script in SCRIPTS:
        tree = ast.parse(script.read_text())
        assert ast.get_docstring(tree), f"{script.name} has no module docstring"
        assert 'if __name__ == "__main__":' in script.read_text(), f"{script.name} runs on import"


def test_the_performance_page_lists_every_benchmark_and_no_other() -> None:
    page = (REPO / "docs" / "performance.md").read_text()
    listed = set(re.findall(r"^\| `(\w+\.py)`", page, flags=re.M))
    listed |= {n for row in re.findall(r"^\| (`\w+\.py`(?:, `\w+\.py`)+) \|", page, flags=re.M)
               for n in re.findall(r"`(\w+\.py)`", row)}
    assert listed == {p.name for p in SCRIPTS}


def test_results_folders_hold_results_not_scripts() -> None:
    scripts = [p.relative_to(REPO) for p in (BENCHMARKS / "results").rglob("*")
               if p.is_file() and p.suffix in SCRIPT_SUFFIXES]
    assert scripts == []


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="a pinned pair needs two cores")
def test_a_pinned_pair_runs_each_command_on_each_core(tmp_path: Path) -> None:
    cores = sorted(os.sched_getaffinity(0))[:2]
    # Each command writes the core it ran on: the pair, then the pair swapped.
    code = 'import os; print(sorted(os.sched_getaffinity(0)), os.environ["OMP_NUM_THREADS"])'
    probe = f"{sys.executable} -c '{code}'"
    out = tmp_path / "ab.json"
    subprocess.run([sys.executable, str(BENCHMARKS / "pinned_ab.py"), "--a", probe, "--b", probe,
                    "--cores", *map(str, cores), "--out", str(out)], check=True, capture_output=True)
    result = json.loads(out.read_text())
    assert [(p["a"]["core"], p["b"]["core"]) for p in result["pairs"]] == [tuple(cores), tuple(cores[::-1])]
    for folder, (a, b) in (("first", cores), ("swapped", cores[::-1])):
        assert (out.with_suffix("") / folder / f"a_core{a}.log").read_text().split() == [f"[{a}]", "1"]
        assert (out.with_suffix("") / folder / f"b_core{b}.log").read_text().split() == [f"[{b}]", "1"]
    assert result["b_speedup_over_a"] > 0


def test_a_failing_command_stops_the_pair_with_one_line(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, str(BENCHMARKS / "pinned_ab.py"), "--a", "exit 3", "--b", "true",
                           "--cores", *map(str, sorted(os.sched_getaffinity(0))[:1] * 2),
                           "--out", str(tmp_path / "ab.json")], capture_output=True, text=True)
    assert done.returncode != 0
    assert done.stderr.strip().startswith("command A exited with 3") and len(done.stderr.splitlines()) == 1


@pytest.mark.slow  # each script imports torch: about 3 s apiece
@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_every_benchmark_answers_help(script: Path) -> None:
    done = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True, cwd=REPO)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage:")
