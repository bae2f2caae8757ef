"""The reproduction grid: its plan, a tiny grid run end to end, and resuming a stopped grid."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import REPO, TINY_GRID

from eps_torchrl.evaluation.measures import explicability
from eps_torchrl.evaluation.rollouts import load_trajectories
from eps_torchrl.humans import make_human
from eps_torchrl.reproduction import (
    METHODS,
    GridClock,
    Run,
    figures,
    markdown,
    plan,
    ready_in_order,
    run_local,
    spearman,
    summarise,
    tasks,
    with_pit_clearance,
    with_reference_explicability,
)
from eps_torchrl.reproduction.clock import calls_cores
from eps_torchrl.reproduction.time_split import SPLIT, time_markdown, time_split
from eps_torchrl.training.checkpoint import load_checkpoint


def test_the_full_plan_lists_prerequisites_first_and_names_runs_uniquely() -> None:
    runs = plan()
    names = [r.name for r in runs]
    assert len(names) == len(set(names)) == 4 * 3 * (4 + 2 * 5 + 1)  # domains x seeds x runs
    seen: set[str] = set()
    for run in runs:
        assert set(run.needs) <= seen, run.name
        read = {o.split("=", 1)[1].rsplit("/", 1)[-1] for o in run.overrides
                if o.split("=", 1)[0] in ("sac_run", "drlhp_run", "compare.sac_run", "compare.expected_run")}
        assert read <= set(run.needs), (run.name, read - set(run.needs))  # waits for what it reads
        seen.add(run.name)
    with pytest.raises(ValueError, match=r"methods \['dqn'\] are not allowed"):
        plan(["dqn"])


def test_eps_overrides_reach_the_eps_runs_only() -> None:
    runs = plan(["sac", "expected", "drlhp", "eps", "eps_oracle", "eps_unbiased", "policy_shaping"],
                ["d3"], [1.0], [0], eps_extra=["preferences.bound=task_reward"])
    bounded = {r.method for r in runs if "preferences.bound=task_reward" in r.overrides}
    assert bounded == {"eps", "eps_oracle", "eps_unbiased"}
    fitted = plan(METHODS, ["d3"], [1.0], [0], fit_extra=["preferences.bf16=auto"])
    in_bf16 = {r.method for r in fitted if "preferences.bf16=auto" in r.overrides}
    assert in_bf16 == {"drlhp", "eps", "eps_unbiased"}


def test_each_grid_run_joins_the_w_and_b_group_of_its_grid_and_domain(tmp_path: Path) -> None:
    from eps_torchrl.reproduction.grid import command

    root = tmp_path / "reproduce" / "runs"
    for run in plan(["sac", "eps"], ["d1", "d3"], [1.0], [0], root=root):
        assert f"logger.group=reproduce-{run.domain}" in command(run, root / run.name, "wandb")


def test_spearman_matches_known_values() -> None:
    assert spearman([0, 1, 2, 3], [10, 20, 30, 40]) == pytest.approx(1.0)
    assert spearman([0, 1, 2, 3], [4, 3, 2, 1]) == pytest.approx(-1.0)
    assert spearman([0, 0, 1, 1], [1, 2, 3, 4]) == pytest.approx(0.894, abs=1e-3)


def test_lambda_trends_are_reported_for_learned_and_oracle_eps_separately() -> None:
    runs = [Run(m, "d2", 0, lam) for m in ("eps", "eps_oracle") for lam in (0.0, 1.0, 3.0)]
    runs.append(Run("sac", "d2", 0))
    ret = {"eps": [140.0, 120.0, 130.0], "eps_oracle": [141.0, 139.0, 137.0]}
    expl = {"eps": [150.0, 140.0, 160.0], "eps_oracle": [150.0, 155.0, 160.0]}
    results = {r.name: {"return_mean": ret[r.method][i % 3], "explicability": expl[r.method][i % 3]}
               for i, r in enumerate(runs[:6])}
    results["sac_d2_seed0"] = {"return_mean": 141.0}
    trends = summarise(runs, results)["lambda_trends"]["d2"]
    assert trends["eps_oracle"] == {"spearman_lam_return": pytest.approx(-1.0),
                                    "spearman_lam_explicability": pytest.approx(1.0),
                                    "spearman_lam_return_within_seeds": pytest.approx(-1.0),
                                    "spearman_lam_explicability_within_seeds": pytest.approx(1.0),
                                    "runs": 3, "seeds_swept": 1,
                                    "per_seed": [{"seed": 0, "lams": [0.0, 1.0, 3.0],
                                                  "return": pytest.approx(-1.0),
                                                  "explicability": pytest.approx(1.0)}]}
    assert trends["eps"]["spearman_lam_return"] == pytest.approx(-0.5)
    assert trends["eps"]["spearman_lam_explicability"] == pytest.approx(0.5)
    table = markdown(summarise(runs, results))
    assert "| d2 | eps_oracle | 3 | -1.00 | 1.00 | 1 | -1.00 | 1.00 |" in table
    assert "| d2 | eps | 3 | -0.50 | 0.50 | 1 | -0.50 | 0.50 |" in table
    assert "| d2 | eps | 0 | 0, 1, 3 | -0.50 | 0.50 |  |  |" in table  # two lambdas > 0: no sub-trend


def test_each_seed_sweep_is_reported_with_and_without_lambda_0() -> None:
    lams = (0.0, 0.5, 1.0, 2.0)
    runs = [Run("eps", "d3", seed, lam) for seed in (0, 1) for lam in lams]
    returns = {0: [120.0, 140.0, 139.0, 138.0], 1: [140.0, 139.0, 138.0, 137.0]}
    results = {Run("eps", "d3", seed, lam).name: {"return_mean": returns[seed][i], "explicability": 100.0 + i}
               for seed in (0, 1) for i, lam in enumerate(lams)}
    per_seed = summarise(runs, results)["lambda_trends"]["d3"]["eps"]["per_seed"]
    assert [sw["seed"] for sw in per_seed] == [0, 1]
    assert per_seed[0]["return"] == pytest.approx(0.2)  # lambda 0's low return reads as a rise
    assert per_seed[0]["return_lam_positive"] == pytest.approx(-1.0)  # without it, a fall
    assert per_seed[1]["return"] == pytest.approx(-1.0) and per_seed[1]["explicability_lam_positive"] == 1.0
    assert "| d3 | eps | 0 | 0, 0.5, 1, 2 | 0.20 | 1.00 | -1.00 | 1.00 |" in markdown(summarise(runs, results))


def test_lambda_trend_within_seeds_is_not_spoilt_by_one_seed_running_higher() -> None:
    # Each seed's return falls with lambda, but seed 1 runs 5 higher and swept the larger
    # lambdas: pooled, its runs outrank seed 0's and read as a rise.
    lams = {0: (0.0, 0.5, 1.0), 1: (1.0, 2.0, 3.0)}
    runs = [Run("eps", "d1", seed, lam) for seed, found in lams.items() for lam in found]
    returns = {0: [140.0, 139.0, 138.0], 1: [145.0, 144.0, 143.0]}
    results = {Run("eps", "d1", seed, lam).name: {"return_mean": returns[seed][i], "explicability": 150.0}
               for seed, found in lams.items() for i, lam in enumerate(found)}
    trend = summarise(runs, results)["lambda_trends"]["d1"]["eps"]
    assert trend["spearman_lam_return"] > 0
    assert trend["spearman_lam_return_within_seeds"] == pytest.approx(-1.0)
    assert math.isnan(trend["spearman_lam_explicability_within_seeds"])  # constant: no trend to rank
    assert trend["seeds_swept"] == 2
    # A seed with fewer than 3 lambdas is left out of the within-seed mean.
    del results["eps_d1_lam2_seed1"]
    trend = summarise(runs, results)["lambda_trends"]["d1"]["eps"]
    assert trend["seeds_swept"] == 1 and trend["spearman_lam_return_within_seeds"] == pytest.approx(-1.0)


def test_the_grid_clock_sums_every_call_a_killed_one_included(tmp_path: Path) -> None:
    path = tmp_path / "grid_clock.json"
    killed = GridClock(path, every=0.05, note={"finished_before": 0}).start()
    time.sleep(0.3)  # the call is killed here: its thread never gets to stop()
    seen = json.loads(path.read_text())["calls"]
    assert len(seen) == 1 and seen[0]["seconds"] >= 0.15 and seen[0]["finished_before"] == 0
    killed._stop.set()
    again = GridClock(path, every=10).start()
    time.sleep(0.1)
    total = again.stop()
    calls = json.loads(path.read_text())["calls"]
    assert len(calls) == 2 and calls[0] == seen[0]
    assert total == pytest.approx(seen[0]["seconds"] + calls[1]["seconds"], abs=0.11)
    assert calls[1]["seconds"] >= 0.1
    path.write_text("not json")
    with pytest.raises(ValueError, match="is not a grid clock"):
        GridClock(path)
    with pytest.raises(ValueError, match="every=0"):
        GridClock(tmp_path / "other.json", every=0)


def test_free_cpus_take_the_first_ready_run_in_plan_order() -> None:
    runs = plan(["sac", "expected", "eps"], ["d1"], [1.0], [0, 1])
    names = [r.name for r in ready_in_order(runs, set(), set())]
    assert names == ["sac_d1_seed0", "expected_d1_seed0", "sac_d1_seed1", "expected_d1_seed1"]
    # Seed 0's prerequisites finished: its EPS run comes before seed 1's, not after it.
    done = {"sac_d1_seed0", "expected_d1_seed0"}
    names = [r.name for r in ready_in_order(runs, done, done)]
    assert names == ["eps_d1_lam1_seed0", "sac_d1_seed1", "expected_d1_seed1"]
    names = [r.name for r in ready_in_order(runs, {"sac_d1_seed0"}, done | {"sac_d1_seed1"})]
    assert names == ["expected_d1_seed1"]  # EPS still waits for the expected policy


@pytest.mark.slow  # the whole grid end to end, 13 processes
def test_a_tiny_grid_runs_reports_and_resumes_only_what_is_missing(tmp_path: Path) -> None:
    methods = [m for m in METHODS if m not in ("eps_oracle", "eps_unbiased")]
    root = tmp_path / "runs"  # the layout of reproduce.py --out tmp_path
    runs = plan(methods, ["d1"], [0.0, 1.0], [0], root=root, extra=TINY_GRID)
    assert [r.method for r in runs] == ["sac", "expected", "drlhp", "eps", "eps", "policy_shaping"]
    results = run_local(runs, root)
    assert set(results) == {r.name for r in runs}
    eps = results["eps_d1_lam1_seed0"]
    assert {"win_rate_vs_sac", "path_distance_to_sac", "path_distance_to_expected"} <= set(eps)
    # SAC and the expected policy are scored by her as EPS is; eval.json files that predate
    # that get her score of their saved episodes.
    human = make_human("d1")
    for name in ("sac_d1_seed0", "expected_d1_seed0", "eps_d1_lam1_seed0"):
        episodes = load_trajectories(root / name / "eval_trajectories.pt")
        assert results[name]["explicability"] == pytest.approx(explicability(human, episodes)["explicability"])
    older = {n: {k: v for k, v in r.items() if not (n.startswith(("sac", "expected")) and k == "explicability")}
             for n, r in results.items()}
    filled = with_reference_explicability(runs, older, root)
    for name in ("sac_d1_seed0", "expected_d1_seed0"):
        assert filled[name]["explicability"] == pytest.approx(results[name]["explicability"])
    # A run whose eval.json predates pit_clearance gets it from its saved episodes.
    older = {n: {k: v for k, v in r.items() if k != "pit_clearance"} for n, r in results.items()}
    filled = with_pit_clearance(runs, older, root)
    for name, found in results.items():
        assert filled[name]["pit_clearance"] == pytest.approx(found["pit_clearance"]), name
    summary = summarise(runs, results)
    assert set(summary["lambda_trends"]["d1"]) == {"eps"}  # no oracle runs in this grid
    table = markdown(summary)
    assert "| d1 | eps | 1 | 1 |" in table and "Spearman(lambda, return)" in table
    written = figures(runs, root, tmp_path / "figures")
    assert {p.name for p in written} == {"behaviours_d1.png", "lambda_sweep_d1.png", "learning_curves_d1.png"}
    # Runs made outside the grid: the same figures from folders named per run, not under root.
    elsewhere = figures(runs, tmp_path / "absent", tmp_path / "figures_elsewhere",
                        folders={r.name: root / r.name for r in runs})
    assert [p.name for p in elsewhere] == [p.name for p in written]

    # Stopped grid: one run lost its eval.json; only it runs again, from its checkpoint.
    before = {r.name: (root / r.name / "eval.json").stat().st_mtime_ns for r in runs}
    (root / "eps_d1_lam0_seed0" / "eval.json").unlink()
    # The stopped grid's progress: a report of the 5 finished runs, its own folder left alone.
    grid = [sys.executable, str(REPO / "benchmarks" / "reproduce.py"), "--methods", *methods, "--domains", "d1",
            "--lams", "0", "1", "--seeds", "0", "--out", str(tmp_path)]
    shown = subprocess.run([*grid, "--report", str(tmp_path / "progress")], capture_output=True, text=True,
                           check=True).stdout
    assert "5 of 6 runs finished" in shown and not (tmp_path / "table.md").exists()
    progress = json.loads((tmp_path / "progress" / "results.json").read_text())
    assert sorted(progress["runs"]) == sorted(r.name for r in runs if r.name != "eps_d1_lam0_seed0")
    assert progress["summary"]["grid"]["finished"] == 5 and progress["summary"]["grid"]["runs"] == 6
    partial = (tmp_path / "progress" / "table.md").read_text()
    assert partial.startswith("**Partial: 5 of 6 runs of the grid had finished**")
    assert "| d1 | eps | 1 | 1 |" in partial
    assert (tmp_path / "progress" / "behaviours_d1.png").is_file()
    refused = subprocess.run([*grid, "--report", str(tmp_path)], capture_output=True, text=True)
    assert refused.returncode != 0 and "is the grid's own folder" in refused.stderr
    again = run_local(runs, root)
    after = {r.name: (root / r.name / "eval.json").stat().st_mtime_ns for r in runs}
    assert [n for n in before if before[n] != after[n]] == ["eps_d1_lam0_seed0"]
    assert again["eps_d1_lam0_seed0"]["frames"] == 400
    log = (root / "eps_d1_lam0_seed0.log").read_text()
    assert json.loads((root / "eps_d1_lam0_seed0" / "eval.json").read_text())["lam"] == 0.0
    assert log.count("eps d1 lam 0.0 seed 0") == 2
    # The finished grid from the command: nothing left to train; its own table, no "Partial".
    subprocess.run([*grid, "--local"], capture_output=True, text=True, check=True)
    assert not (tmp_path / "table.md").read_text().startswith("**Partial")
    subprocess.run([*grid, "--report", str(tmp_path / "progress")], capture_output=True, text=True, check=True)
    assert (tmp_path / "progress" / "table.md").read_text().startswith("**All 6 runs of the grid had finished")
    finished = json.loads((tmp_path / "results.json").read_text())["summary"]["grid"]
    assert finished["finished_before"] == 6 and finished["calls"] == 1
    assert finished["wall_seconds_all_calls"] >= 0
    assert finished["cpu_this_call"]["model"] and isinstance(finished["cpu_this_call"]["native_bf16"], bool)


def test_stacking_makes_each_lambda_sweep_one_task() -> None:
    runs = plan(["sac", "expected", "eps", "eps_oracle"], ["d1"], [0.0, 1.0, 2.0], [0, 1])
    grouped = tasks(runs, stack=True)
    assert [t.name for t in grouped] == [
        "sac_d1_seed0", "expected_d1_seed0", "eps_d1_seed0_stack3", "eps_oracle_d1_seed0_stack3",
        "sac_d1_seed1", "expected_d1_seed1", "eps_d1_seed1_stack3", "eps_oracle_d1_seed1_stack3"]
    assert grouped[2].needs == ("sac_d1_seed0", "expected_d1_seed0")
    assert sorted(r.name for t in grouped for r in t.runs) == sorted(r.name for r in runs)
    assert [len(t.runs) for t in tasks(runs)] == [1] * len(runs)
    by_seed = tasks(runs, stack=True, stack_seeds=True)
    assert [t.name for t in by_seed] == [
        "sac_d1_seed0+1_stack2", "expected_d1_seed0+1_stack2", "eps_d1_seed0_stack3",
        "eps_oracle_d1_seed0_stack3", "eps_d1_seed1_stack3", "eps_oracle_d1_seed1_stack3"]
    # Seed 1's EPS sweeps can start once the seed-stacked SAC and expected tasks have finished.
    finished = {r.name for t in by_seed[:2] for r in t.runs}
    ready = ready_in_order(by_seed, finished, {t.name for t in by_seed[:2]})
    assert [t.name for t in ready] == [t.name for t in by_seed[2:]]


def test_sweep_seeds_stacks_a_domains_sweeps_of_every_seed_as_one_task() -> None:
    runs = plan(["sac", "expected", "eps", "eps_oracle"], ["d1", "d2"], [0.0, 1.0, 2.0], [0, 1])
    grouped = tasks(runs, stack=True, stack_seeds=True, sweep_seeds=True)
    assert [t.name for t in grouped] == [
        "sac_d1_seed0+1_stack2", "expected_d1_seed0+1_stack2", "eps_d1_seed0+1_stack6",
        "eps_oracle_d1_seed0+1_stack6", "sac_d2_seed0+1_stack2", "expected_d2_seed0+1_stack2",
        "eps_d2_seed0+1_stack6", "eps_oracle_d2_seed0+1_stack6"]
    assert [(r.seed, r.lam) for r in grouped[2].runs] == [(s, lam) for s in (0, 1) for lam in (0.0, 1.0, 2.0)]
    # The group waits for every seed's SAC and expected runs, and for nothing of the other domain.
    assert set(grouped[2].needs) == {f"{m}_d1_seed{s}" for m in ("sac", "expected") for s in (0, 1)}
    assert sorted(r.name for t in grouped for r in t.runs) == sorted(r.name for r in runs)
    # Without seed stacking of SAC, the sweep group waits for each seed's own SAC task.
    alone = tasks(runs, stack=True, sweep_seeds=True)
    assert [t.name for t in alone][:6] == ["sac_d1_seed0", "expected_d1_seed0", "eps_d1_seed0+1_stack6",
                                          "eps_oracle_d1_seed0+1_stack6", "sac_d1_seed1", "expected_d1_seed1"]
    assert ready_in_order(alone, {"sac_d1_seed0", "expected_d1_seed0"}, {"sac_d1_seed0", "expected_d1_seed0"}) \
        == [t for t in alone if t.name in {"sac_d1_seed1", "expected_d1_seed1", "sac_d2_seed0",
                                           "expected_d2_seed0", "sac_d2_seed1", "expected_d2_seed1"}]
    with pytest.raises(ValueError, match="sweep_seeds=True .* needs stack=True"):
        tasks(runs, sweep_seeds=True)


def test_stack_domains_stacks_the_seed_groups_of_every_domain_as_one_task() -> None:
    runs = plan(["sac", "expected", "eps"], ["d1", "d2"], [0.0, 1.0], [0, 1])
    grouped = tasks(runs, stack=True, stack_seeds=True, sweep_seeds=True, stack_domains=True)
    assert [t.name for t in grouped] == ["sac_d1+d2_seed0+1_stack4", "expected_d1+d2_seed0+1_stack4",
                                         "eps_d1_seed0+1_stack4", "eps_d2_seed0+1_stack4"]
    assert [(r.domain, r.seed) for r in grouped[0].runs] == [(d, s) for d in ("d1", "d2") for s in (0, 1)]
    # Each domain's sweep still waits for its own domain's runs only, which the one SAC task holds.
    assert set(grouped[3].needs) == {f"{m}_d2_seed{s}" for m in ("sac", "expected") for s in (0, 1)}
    assert ready_in_order(grouped, set(), set()) == grouped[:2]
    finished = {r.name for t in grouped[:2] for r in t.runs}
    assert ready_in_order(grouped, finished, {t.name for t in grouped[:2]}) == grouped[2:]
    # One domain: the same tasks, under the same names, as without it (a grid resumes either way).
    one = plan(["sac", "eps"], ["d1"], [0.0, 1.0], [0, 1])
    across = tasks(one, stack=True, stack_seeds=True, stack_domains=True)
    assert across == tasks(one, stack=True, stack_seeds=True)
    with pytest.raises(ValueError, match="stack_domains=True .* needs stack_seeds=True"):
        tasks(runs, stack=True, stack_domains=True)


@pytest.mark.slow  # a group resumes in test_stacked.py
def test_a_stacked_tiny_grid_trains_each_sweep_as_one_group_and_resumes(tmp_path: Path) -> None:
    short = plan(["sac", "eps"], ["d1"], [0.0, 1.0], [0], root=tmp_path, extra=(*TINY_GRID, "frames=200"))
    results = run_local(short, tmp_path, stack=True)
    assert set(results) == {r.name for r in short}
    for name in ("eps_d1_lam0_seed0", "eps_d1_lam1_seed0"):
        assert results[name]["stacked_group"]["members"] == 2
        assert results[name]["frames"] == 200 and "win_rate_vs_sac" in results[name]
    assert results["eps_d1_lam0_seed0"]["lam"] == 0.0 and results["eps_d1_lam1_seed0"]["lam"] == 1.0
    assert "eps d1 lam 1.0 seed 0" in (tmp_path / "eps_d1_seed0_stack2.log").read_text()
    # As if stopped at 200 of 400 frames: the group resumes from its group checkpoint.
    for name in ("eps_d1_lam0_seed0", "eps_d1_lam1_seed0"):
        (tmp_path / name / "eval.json").unlink()
    runs = plan(["sac", "eps"], ["d1"], [0.0, 1.0], [0], root=tmp_path, extra=TINY_GRID)
    results = run_local(runs, tmp_path, stack=True)
    for name in ("eps_d1_lam0_seed0", "eps_d1_lam1_seed0"):
        assert results[name]["frames"] == 400 and results[name]["stacked_group"]["members"] == 2
    state = load_checkpoint(tmp_path / "eps_d1_seed0_stack2.pt")
    assert [m["frames"] for m in state["members"]] == [400, 400]
    # One member lost its eval.json: it alone finishes, from the checkpoint the group wrote.
    (tmp_path / "eps_d1_lam1_seed0" / "eval.json").unlink()
    again = run_local(runs, tmp_path, stack=True)
    assert again["eps_d1_lam1_seed0"]["updates"] == results["eps_d1_lam1_seed0"]["updates"]
    assert again["eps_d1_lam1_seed0"]["return_mean"] == results["eps_d1_lam1_seed0"]["return_mean"]
    assert "stacked_group" not in again["eps_d1_lam1_seed0"]  # finished alone


def test_seed_stacking_trains_a_domains_sac_seeds_as_one_group(tmp_path: Path) -> None:
    runs = plan(["sac"], ["d1"], [1.0], [0, 1], root=tmp_path, extra=TINY_GRID)
    results = run_local(runs, tmp_path, stack_seeds=True, bf16="on")  # the mode reaches the group
    assert [results[f"sac_d1_seed{s}"]["seed"] for s in (0, 1)] == [0, 1]
    assert all(r["stacked_group"]["members"] == 2 and "explicability" in r for r in results.values())
    assert all(r["stacked_group"]["bf16"] is True for r in results.values())
    with pytest.raises(ValueError, match=r"bf16=True is not allowed; allowed: auto, on, off"):
        run_local(runs, tmp_path, stack_seeds=True, bf16=True)  # the mode, not a yes or no
    assert results["sac_d1_seed0"]["return_mean"] != results["sac_d1_seed1"]["return_mean"]
    assert (tmp_path / "sac_d1_seed0+1_stack2.log").is_file()
    # Rerun: every run has its eval.json, so nothing trains and each result is read back.
    written = {r.name: (tmp_path / r.name / "eval.json").stat().st_mtime_ns for r in runs}
    log = (tmp_path / "sac_d1_seed0+1_stack2.log").read_text()
    assert run_local(runs, tmp_path, stack_seeds=True, bf16="on") == results
    assert {r.name: (tmp_path / r.name / "eval.json").stat().st_mtime_ns for r in runs} == written
    assert (tmp_path / "sac_d1_seed0+1_stack2.log").read_text() == log


def test_a_tiny_grid_trains_a_domains_sweeps_of_every_seed_as_one_group(tmp_path: Path) -> None:
    runs = plan(["sac", "eps"], ["d1"], [0.0, 1.0], [0, 1], root=tmp_path, extra=TINY_GRID)
    results = run_local(runs, tmp_path, stack=True, stack_seeds=True, sweep_seeds=True)
    eps = {n: r for n, r in results.items() if n.startswith("eps")}
    assert sorted(eps) == [f"eps_d1_lam{lam}_seed{s}" for lam in (0, 1) for s in (0, 1)]
    assert all(r["stacked_group"]["members"] == 4 and r["frames"] == 400 for r in eps.values())
    assert {(r["seed"], r["lam"]) for r in eps.values()} == {(s, lam) for s in (0, 1) for lam in (0.0, 1.0)}
    assert all("win_rate_vs_sac" in r for r in eps.values())  # each against its own seed's SAC
    assert (tmp_path / "eps_d1_seed0+1_stack4.log").is_file()
    split = time_split(results, None, cores=1)  # each group's own clock, from its eval.json
    assert split["groups"] == 2 and split["by_method"]["eps"]["sac_step"] > 0
    assert 1 < split["walls_over_sac_step"] < 100 and "grid_over_floor" not in split


def _member(method: str, checkpoint: str, wall: float, sac_step: float, **more: float) -> dict:
    phases = dict.fromkeys(SPLIT, 0.0) | {"sac_step": sac_step, **more}
    return {"method": method, "updates": 10, "wall_seconds": wall, "stacked_group": {
        "members": 2, "checkpoint": checkpoint, "wall_seconds": wall, "phase_seconds": phases}}


def test_the_time_split_is_the_grid_clock_over_its_in_run_sac_floor() -> None:
    """Groups count once however many members report them; the clock over the floor is the
    schedule's ratio times the walls' over the SAC step, and is given only when every run that
    trained has a split (policy shaping trains nothing)."""
    results = {"sac_a": _member("sac", "s.pt", 100.0, 80.0, collect=15.0),
               "sac_b": _member("sac", "s.pt", 100.0, 80.0, collect=15.0),
               "eps_a": _member("eps", "e.pt", 200.0, 120.0, preferences=60.0),
               "eps_b": _member("eps", "e.pt", 200.0, 120.0, preferences=60.0),
               "shaping": {"method": "policy_shaping", "updates": 0, "wall_seconds": 1.0}}
    split = time_split(results, grid_seconds=200.0, cores=2, methods={"eps_a": "eps_oracle"})
    assert sorted(split["by_method"]) == ["eps_oracle", "sac"]  # the grid's name where eval.json says eps
    split = time_split(results, grid_seconds=200.0, cores=2)
    assert split["groups"] == 2 and split["runs_in_groups"] == 4 and split["runs_without_split"] == []
    assert split["sac_step_core_seconds"] == 200.0 and split["floor_seconds_on_these_cores"] == 100.0
    assert split["wall_core_seconds"] == 300.0 and split["walls_over_sac_step"] == 1.5
    assert split["grid_over_floor"] == 2.0
    assert split["schedule_over_walls"] == pytest.approx(200 / 150, abs=1e-3)
    assert split["by_method"]["eps"]["preferences"] == 60.0 and split["by_method"]["sac"]["collect"] == 15.0
    assert "**2.00×**" in time_markdown(split) and "| eps | 200 |" in time_markdown(split)
    # a run trained alone, and a group from before groups kept a split: walls still, no clock ratio
    old = {"method": "sac", "updates": 10, "wall_seconds": 90.0,
           "stacked_group": {"members": 2, "checkpoint": "old.pt"}}
    alone = {"method": "drlhp", "updates": 10, "wall_seconds": 50.0}
    more = {**results, "alone": alone, "old_a": old, "old_b": old}
    partial = time_split(more, grid_seconds=400.0, cores=2)
    assert partial["runs_without_split"] == ["alone", "old_a", "old_b"] and "grid_over_floor" not in partial
    assert partial["walls_over_sac_step"] == 1.5
    assert "3 runs that trained have no split" in time_markdown(partial)
    assert time_split({"alone": alone, "old_a": old}, 10.0, 2) is None
    no_updates = time_split({"a": _member("sac", "s.pt", 3.0, 0.0, collect=2.0)}, 3.0, 1)
    assert no_updates["walls_over_sac_step"] is None and "grid_over_floor" not in no_updates
    assert "no SAC update" in time_markdown(no_updates)
    with pytest.raises(ValueError, match="cores=0 is not allowed"):
        time_split(results, 200.0, cores=0)
    cluster = time_split(results, 200.0, cores=None)  # a Ray cluster's cores are not known here
    assert "grid_over_floor" not in cluster and cluster["walls_over_sac_step"] == 1.5
    assert "are not known" in time_markdown(cluster)
    resumed = {n: {**r, "stacked_group": {**r["stacked_group"], "phase_clock_from_frames": 300}}
               if n.startswith("eps") else r for n, r in results.items()}
    partial_clock = time_split(resumed, 200.0, cores=2)  # a group resumed from a checkpoint without a split
    assert partial_clock["groups_with_partial_split"] == ["e.pt"] and "grid_over_floor" not in partial_clock
    # the report takes the cores from the clock's calls: one floor only if every call ran as many
    assert calls_cores([{"cores": 2}, {"cores": 2}]) == 2
    assert calls_cores([{"cores": 2}, {"cores": 1}]) is None and calls_cores([{"seconds": 5.0}]) is None


def test_a_tiny_grid_trains_the_sac_seeds_of_two_domains_as_one_group(tmp_path: Path) -> None:
    runs = plan(["sac"], ["d1", "d3"], [1.0], [0, 1], root=tmp_path, extra=TINY_GRID)
    results = run_local(runs, tmp_path, stack_seeds=True, stack_domains=True)
    assert sorted(results) == [f"sac_{d}_seed{s}" for d in ("d1", "d3") for s in (0, 1)]
    assert all(r["stacked_group"]["members"] == 4 for r in results.values())
    assert [results[f"sac_{d}_seed0"]["domain"] for d in ("d1", "d3")] == ["d1", "d3"]
    assert (tmp_path / "sac_d1+d3_seed0+1_stack4.log").is_file()


def test_nothing_in_the_package_resolves_a_path_above_itself() -> None:
    """An installed package has no repository around it: recipes and configs are found as package
    resources (``eps_torchrl.recipes``, ``eps_torchrl.configs``), never as ``parents[k]`` of a file."""
    found = [f"{p.relative_to(REPO)}:{i + 1}" for p in sorted((REPO / "eps_torchrl").rglob("*.py"))
             for i, line in enumerate(p.read_text().splitlines())
             if re.search(r"parents\[\d\]|__file__\).*\.parent\.parent|\"\.\./", line)]
    assert not found, found


@pytest.mark.slow
def test_an_installed_package_runs_the_grid_from_another_folder(tmp_path: Path) -> None:
    """``pip install .`` (not editable) into a fresh venv, then ``eps-reproduce`` from a folder
    outside the repository trains a tiny grid and writes its table."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    purelib = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    own = subprocess.check_output([str(python), "-c", purelib], text=True).strip()
    borrowed = next(p for p in sys.path if p.endswith("site-packages"))  # torch and the rest, no download
    Path(own, "borrowed.pth").write_text(borrowed + "\n")
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", str(REPO)],
                   check=True, capture_output=True)
    where = subprocess.check_output([str(python), "-c", "import eps_torchrl; print(eps_torchrl.__file__)"],
                                    text=True, cwd=tmp_path).strip()
    assert where.startswith(own), where  # the installed copy, not the repository
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    grid = [str(venv / "bin" / "eps-reproduce"), "--methods", "sac", "--domains", "d1", "--seeds", "0",
            "--frames", "400", "--local", "--out", "grid"]
    done = subprocess.run(grid, cwd=elsewhere, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    assert (elsewhere / "grid" / "table.md").is_file()
    assert json.loads((elsewhere / "grid" / "runs" / "sac_d1_seed0" / "eval.json").read_text())["frames"] == 400



def test_a_grid_logged_to_wandb_has_its_runs_in_groups_and_one_summary_run(tmp_path: Path) -> None:
    from wandb_records import records, run_of

    from eps_torchrl.reproduction.__main__ import write_report

    dest = tmp_path / "mygrid"  # the layout of eps-reproduce --out mygrid --logger wandb
    root = dest / "runs"
    runs = plan(["sac", "expected", "eps"], ["d1"], [0.0, 1.0], [0], root=root,
                extra=(*TINY_GRID, "frames=200"))
    results = run_local(runs, root, logger="wandb")
    write_report(runs, results, root, dest, {"domains": ["d1"], "logger": "wandb", "runs": len(runs)})
    run, _ = run_of(root / "eps_d1_lam1_seed0")
    assert run.run_group == "mygrid-d1" and run.job_type == "eps"
    (summary_file,) = (dest / "wandb").glob("offline-run-*/run-*.wandb")
    found = records(summary_file)
    summary_run = next(r.run for r in found if r.WhichOneof("record_type") == "run")
    assert summary_run.run_group == "mygrid" and summary_run.job_type == "summary"
    config = {item.key: json.loads(item.value_json) for item in summary_run.config.update}
    assert config["domains"] == ["d1"] and config["logger"] == "wandb"
    logged = {item.key or "/".join(item.nested_key) for r in found if r.WhichOneof("record_type") == "history"
              for item in r.history.item}
    assert {"claims/_type", "table/_type", "figures/behaviours_d1/_type", "figures/lambda_sweep_d1/_type",
            "figures/learning_curves_d1/_type"} <= logged
    report = json.loads((dest / "results.json").read_text())
    (claims_table,) = (dest / "wandb").glob("offline-run-*/files/media/table/claims_*.table.json")
    assert len(json.loads(claims_table.read_text())["data"]) == len(report["summary"]["claims"]) > 0
    (artifact,) = [r.artifact for r in found
                   if r.WhichOneof("record_type") == "artifact" and r.artifact.type == "grid-results"]
    assert {e.path for e in artifact.manifest.contents} == {
        "results.json", "table.md", *(f"runs/{name}/eval.json" for name in report["runs"])}
