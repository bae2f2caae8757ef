"""benchmarks/ holds scripts a user runs, each documented and with --help; results hold results."""

from __future__ import annotations

import ast
import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest
import torch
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


def _script(name: str) -> ModuleType:
    """``benchmarks/<name>.py`` as a module (benchmarks are scripts, not package modules)."""
    spec = importlib.util.spec_from_file_location(f"benchmark_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_routes_crossover_lambda_is_where_its_human_term_pays_for_its_lost_task_return() -> None:
    crossover = _script("route_values").crossover
    ref = {"A": 10.0, "H": 1.0}
    assert crossover(ref, {"A": 8.0, "H": 2.0}) == (pytest.approx(2.0), "above")  # 10 + 2 * 1 = 8 + 2 * 2
    assert crossover(ref, {"A": 11.0, "H": 0.5}) == (pytest.approx(2.0), "below")  # 10 + 2 * 1 = 11 + 2 * 0.5
    assert crossover(ref, {"A": 8.0, "H": 1.0}) == (None, "never")  # costs task return, pays no more
    assert crossover(ref, {"A": 8.0, "H": 0.5}) == (None, "never")
    assert crossover(ref, {"A": 11.0, "H": 1.5}) == (None, "always")
    assert crossover(ref, {"A": 10.0, "H": 1.0}) == (None, "tie")


def test_route_values_splits_a_runs_own_reward_into_task_return_and_human_term(tmp_path: Path) -> None:
    from helpers import run_recipe, tiny_config

    from eps_torchrl.evaluation.rollouts import load_trajectories
    from eps_torchrl.preferences import PreferenceDataset

    run = tmp_path / "eps"
    run_recipe("eps_sac", tiny_config("eps_sac", run, "lam=2.0"))
    rv = _script("route_values")
    learner, gamma, cfg, _ = rv.rebuilt_learner(run)
    own, again = rv.routes(learner.shaping, gamma, [run, run], episodes=20)
    assert (again["crossover_lam"], again["other_preferred"]) == (None, "tie")  # a route against itself
    # A + lambda H is the run's own r~ of its evaluation episodes, discounted
    ep = load_trajectories(run / "eval_trajectories.pt")[:20]
    shaped = learner.shaping.shaped_reward(ep.reshape(-1).exclude("surrogate_u")).reshape(ep["mask"].shape)
    discount = gamma ** torch.arange(shaped.shape[-1], dtype=shaped.dtype)
    r_tilde = ((shaped * ep["mask"]) * discount).sum(-1).mean().item()
    assert own["A"] + cfg["lam"] * own["H"] == pytest.approx(r_tilde, rel=1e-4, abs=1e-3)
    # The command line: the exact u_H beside it, and a fresh fit on the first 10 answers
    out = tmp_path / "routes.json"
    subprocess.run([sys.executable, str(BENCHMARKS / "route_values.py"), str(run), str(run), "--oracle",
                    "--fresh-fits", "0", "--answers", "10", "--out", str(out)], check=True, capture_output=True,
                   cwd=REPO)
    found = json.loads(out.read_text())
    names = [s["surrogate"] for s in found["scores"]]
    assert names == ["learned u^_H", "exact u_H", "a fresh u^_H, seed 0"]
    assert found["scores"][0]["routes"][0]["A"] == pytest.approx(own["A"])
    assert found["scores"][2]["fit"]["answers"] == 10 and -1 <= found["scores"][2]["calibration"][
        "correlation_with_exact"] <= 1
    # more answers asked for than the run has: the fit records what it used
    subprocess.run([sys.executable, str(BENCHMARKS / "route_values.py"), str(run), str(run),
                    "--fresh-fits", "0", "--answers", "10000", "--out", str(out)],
                   check=True, capture_output=True, cwd=REPO)
    used = json.loads(out.read_text())["scores"][1]["fit"]["answers"]
    assert used == len(PreferenceDataset.load(run / "preferences.npz").trainable()[1]) < 10000


def _gpu_check(tmp_path: Path, **settings: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "DEVICE": "cpu", "OUT": str(tmp_path), **settings}
    return subprocess.run(["bash", str(BENCHMARKS / "gpu_check.sh")], env=env, cwd=REPO,
                          capture_output=True, text=True)


def test_the_gpu_check_refuses_an_unknown_stage(tmp_path: Path) -> None:
    done = _gpu_check(tmp_path, STAGES="warp")
    assert done.returncode == 2 and "unknown stage warp; allowed: tests lone group grid" in done.stderr


@pytest.mark.slow  # a lone EPS run and a 15-run group, briefly, on the CPU: about 2 minutes
def test_the_gpu_check_runs_dry_on_the_cpu(tmp_path: Path) -> None:
    done = _gpu_check(tmp_path, STAGES="lone group", CHECK_FRAMES="2200")
    assert done.returncode == 0, done.stderr
    stages = json.loads((tmp_path / "gpu_check.json").read_text())["stages"]
    assert stages["lone"]["cpu"]["exit_code"] == 0 and stages["lone"]["cpu"]["runs"] == 1
    assert stages["group"]["cpu"]["exit_code"] == 0 and stages["group"]["cpu"]["runs"] == 15
