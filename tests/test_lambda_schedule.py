"""Lambda over training: a warm-up from 0 to lambda (linear or half-cosine), set on the reshaped
reward at every step, logged at every evaluation, and refused in one line when it cannot work."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest
from helpers import load_recipe, tiny_config

from eps_torchrl.training.config import ConfigError
from eps_torchrl.transforms import DualLambda, LambdaSchedule


def test_a_warmup_rises_from_zero_to_lambda_and_stays() -> None:
    linear = LambdaSchedule(2.0, "warmup", warmup=1000)
    assert [linear(f) for f in (0, 250, 500, 1000, 5000)] == [0.0, 0.5, 1.0, 2.0, 2.0]
    cosine = LambdaSchedule(2.0, "warmup", warmup=1000, shape="cosine")
    assert cosine(0) == 0.0 and cosine(500) == pytest.approx(1.0) and cosine(1000) == 2.0
    assert cosine(250) == pytest.approx(1.0 - math.cos(math.pi / 4)) and cosine(250) < linear(250)
    assert [LambdaSchedule(3.0)(f) for f in (0, 10, 10**6)] == [3.0, 3.0, 3.0]


@pytest.mark.parametrize("args, message", [
    ((1.0, "ramp"), "lam_schedule='ramp' is not allowed; allowed: ['constant', 'warmup', 'auto']"),
    ((1.0, "warmup", 0), "lam_warmup=0 is not allowed with lam_schedule=warmup"),
    ((1.0, "constant", 500), "lam_warmup=500 does nothing with lam_schedule=constant"),
    ((1.0, "warmup", 10, "square"), "lam_warmup_shape='square' is not allowed; allowed: ['linear', 'cosine']"),
    ((-1.0,), "lam=-1.0 is not allowed"),
])
def test_a_schedule_that_cannot_work_is_refused(args: tuple, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        LambdaSchedule(*args)


@pytest.mark.parametrize("overrides, message", [
    (["lam_schedule=warmup", "lam_warmup=601"], "lam_warmup=601 is longer than the run (frames=600)"),
    (["lam_schedule=warmup"], "lam_warmup=0 is not allowed with lam_schedule=warmup"),
    (["lam_schedule=cosine"], "lam_schedule='cosine' is not allowed"),
    # lam_schedule=auto without what it needs
    (["lam_schedule=auto"], "lam_budget=0.0 is not allowed with lam_schedule=auto; allowed: the share"),
    (["lam_schedule=auto", "lam_budget=1.2"], "lam_budget=1.2 is not allowed with lam_schedule=auto"),
    (["lam_schedule=auto", "lam_budget=0.03"], "lam_schedule=auto needs compare.sac_run="),
    (["lam_budget=0.03"], "lam_budget=0.03 does nothing with lam_schedule=constant"),
    (["lam_schedule=auto", "lam_budget=0.03", "lam_hold_success=0"],
     "lam_hold_evals=3, lam_hold_success=0.0 are not"),
])
def test_a_bad_schedule_is_refused_in_one_line_before_anything_is_written(tmp_path: Path, overrides: list[str],
                                                                           message: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_recipe("eps_sac").train_eps(tiny_config("eps_sac", tmp_path / "run", *overrides))
    assert not (tmp_path / "run").exists()


def test_an_eps_run_warms_lambda_up_logs_it_and_resumes_on_the_same_schedule(tmp_path: Path) -> None:
    eps = load_recipe("eps_sac")
    found = eps.train_eps(tiny_config("eps_sac", tmp_path, "lam=2", "lam_schedule=warmup", "lam_warmup=400"))
    assert found["lam"] == 2.0 and found["lam_schedule"] == "warmup" and found["lam_warmup"] == 400
    curve = json.loads((tmp_path / "learning_curve.json").read_text())
    assert [row["lam"] for row in curve] == [1.0, 2.0, 2.0]  # frames 200, 400, 600
    with pytest.raises(Exception, match="lam_warmup=400 but this run has lam_warmup=200"):
        eps.train_eps(tiny_config("eps_sac", tmp_path, "lam=2", "lam_schedule=warmup", "lam_warmup=200",
                                  "frames=800", f"resume={tmp_path / 'checkpoints' / 'last.pt'}"))


def test_a_dual_lambda_falls_below_the_budget_rises_above_it_and_stays_in_bounds() -> None:
    dual = DualLambda(1.0, budget=0.05, reference=100.0, hold_evals=1, hold_success=0.5)
    assert dual.target == pytest.approx(95.0) and dual(0) == 1.0
    seen = dual.observe(-30.0, success_rate=0.25)  # the task not learned yet: lambda holds
    assert seen["lam_slack"] == pytest.approx(-125.0) and dual.lam == 1.0 and not dual.learned
    assert seen["lam_held"] == 1.0
    seen = dual.observe(97.5, success_rate=0.5)  # learned; half a budget above: half a step up
    assert dual.learned and dual.lam == pytest.approx(math.exp(0.25)) and seen["lam_held"] == 0.0
    seen = dual.observe(90.0)  # 5 below the target: one budget's width, the full step down
    assert seen["lam_slack"] == pytest.approx(-5.0) and dual.lam == pytest.approx(math.exp(-0.25))
    for _ in range(50):
        dual.observe(-1000.0)
    assert dual.lam == pytest.approx(0.01)  # lam_min
    for _ in range(50):
        dual.observe(1000.0)
    assert dual.lam == pytest.approx(10.0)  # lam_max
    again = DualLambda(1.0, budget=0.05, reference=100.0)
    again.load_state_dict(dual.state_dict())
    assert again(123) == 10.0


def test_a_burst_of_early_successes_does_not_end_the_hold_nor_does_a_reload() -> None:
    """D1's early learning: the goal at every episode of one evaluation, then lost again."""
    dual = DualLambda(2.0, budget=0.05, reference=100.0)  # held until 3 evaluations in a row at >= 0.9
    for success in (1.0, 0.4, 0.0, 1.0, 0.9):
        dual.observe(-25.0, success_rate=success)
    assert dual.lam == 2.0 and not dual.learned and dual.streak == 2
    reloaded = DualLambda(2.0, budget=0.05, reference=100.0)
    reloaded.load_state_dict(dual.state_dict())  # a resumed run keeps its streak
    seen = reloaded.observe(90.0, success_rate=1.0)  # the third in a row ends the hold and steps
    assert reloaded.learned and seen["lam_held"] == 0.0 and reloaded.lam == pytest.approx(2.0 * math.exp(-0.5))


@pytest.mark.parametrize("args, message", [
    ((1.0, 0.0, 100.0), "lam_budget=0.0 is not allowed; allowed: a share of the reference return in (0, 1)"),
    ((1.0, 1.5, 100.0), "lam_budget=1.5 is not allowed"),
    ((1.0, 0.03, -5.0), "the reference return -5.0 is not allowed for lam_schedule=auto"),
    ((1.0, 0.03, 100.0, 0.5, 0.01, 10.0, 0), "lam_hold_evals=0, lam_hold_success=0.9 are not allowed"),
    ((1.0, 0.03, 100.0, 0.5, 0.01, 10.0, 3, 1.5), "lam_hold_evals=3, lam_hold_success=1.5 are not allowed"),
])
def test_a_dual_lambda_that_cannot_work_is_refused(args: tuple, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        DualLambda(*args)


@pytest.fixture
def sac_run(tmp_path: Path) -> Path:
    """A finished tiny SAC run whose eval.json says return 10 (tiny runs never reach the goal)."""
    folder = tmp_path / "sac"
    load_recipe("sac").train_sac(tiny_config("sac", folder, "logger=none"))
    result = json.loads((folder / "eval.json").read_text())
    (folder / "eval.json").write_text(json.dumps({**result, "return_mean": 10.0}))
    return folder


def test_lam_auto_holds_lambda_to_the_budget_of_a_sac_runs_return(tmp_path: Path, sac_run: Path) -> None:
    eps = load_recipe("eps_sac")
    found = eps.train_eps(tiny_config("eps_sac", tmp_path / "auto", "lam=1", "lam_schedule=auto",
                                      "lam_budget=0.05", f"compare.sac_run={sac_run}"))
    curve = json.loads((tmp_path / "auto" / "learning_curve.json").read_text())
    assert all(row["lam_target_return"] == pytest.approx(9.5) for row in curve)
    assert all(row["lam_slack"] < -0.5 and row["success_rate"] < 0.5 for row in curve)  # not learned: it holds
    assert [row["lam"] for row in curve] == [1.0, 1.0, 1.0] and all(row["lam_held"] == 1.0 for row in curve)
    assert found["lam_final"] == 1.0 and found["lam_reference_return"] == 10.0 and found["lam_held_to_the_end"]
    assert (found["lam_hold_evals"], found["lam_hold_success"]) == (3, 0.9)


def test_the_grid_report_draws_lambda_over_training_only_for_runs_whose_lambda_moved(tmp_path: Path) -> None:
    from eps_torchrl.reproduction.grid import plan
    from eps_torchrl.reproduction.report import figures, lambda_curves

    runs = [r for r in plan(["eps"], ["d4"], [2.0], [0, 1], root=tmp_path) if r.method == "eps"]
    moving, constant = runs
    for run, lams in ((moving, [2.0, 0.5, 1.0, 4.0]), (constant, [2.0] * 4)):
        (tmp_path / run.name).mkdir()
        curve = [{"frames": 1000 * (i + 1), "lam": lam, "return_mean": 100.0 + i, "explicability": 150.0 - i,
                  "lam_target_return": 133.0} for i, lam in enumerate(lams)]
        (tmp_path / run.name / "learning_curve.json").write_text(json.dumps(curve))
    found = lambda_curves(runs, lambda r: tmp_path / r.name)
    assert list(found) == ["d4"] and list(found["d4"]) == [moving.name]
    written = figures(runs, tmp_path, tmp_path / "figures")
    assert [p.name for p in written] == ["lambda_over_training.png"] and written[0].stat().st_size > 0


def test_the_grid_report_tables_each_budget_run_against_its_target() -> None:
    from eps_torchrl.reproduction.grid import Run
    from eps_torchrl.reproduction.report import markdown, summarise

    runs = [Run("eps", "d4", seed, 2.0) for seed in (0, 1)] + [Run("eps", "d4", 2, 1.0)]
    common = {"lam_budget": 0.05, "lam_reference_return": 140.0, "lam_target_return": 133.0,
              "explicability": 160.0, "pit_clearance": 3.4, "success_rate": 1.0}
    results = {runs[0].name: {**common, "return_mean": 135.0, "lam_final": 6.0},
               runs[1].name: {**common, "return_mean": 132.0, "lam_final": 0.5},
               runs[2].name: {"return_mean": 140.0, "explicability": 139.0}}  # a fixed lambda: no budget
    budgets = summarise(runs, results)["budgets"]
    assert [(b["seed"], b["met"]) for b in budgets] == [(0, True), (1, False)]
    table = markdown(summarise(runs, results))
    assert "| d4 | eps | 0 | 0.05 | 140.00 | 133.00 | 135.00 | yes | 6.00 | 160.00 | 3.40 |" in table
    assert "| d4 | eps | 1 | 0.05 | 140.00 | 133.00 | 132.00 | no | 0.50 |" in table
