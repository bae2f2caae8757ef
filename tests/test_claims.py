"""Per-seed verdicts on the reproduction's claims: each EPS run against its own seed's references."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from eps_torchrl.reproduction import Run, markdown, summarise, with_curve_return
from eps_torchrl.reproduction.claims import claims, oracle_gaps


def _results() -> tuple[list[Run], dict[str, dict]]:
    found = {
        Run("sac", "d1", 0): {"return_mean": 140.0, "explicability": 150.0, "curve_return": 100.0},
        Run("sac", "d1", 1): {"return_mean": 140.0, "explicability": 150.0},
        Run("expected", "d1", 0): {"return_mean": 120.0},
        Run("expected", "d1", 1): {"return_mean": 135.0},
        Run("eps", "d1", 0, 0.0): {"return_mean": 140.0, "explicability": 150.0,
                                   "path_distance_to_sac": 0.0, "path_distance_to_expected": 0.3},
        Run("eps", "d1", 0, 1.0): {"return_mean": 130.0, "explicability": 155.0,
                                   "path_distance_to_sac": 0.1, "path_distance_to_expected": 0.2},
        Run("eps", "d1", 1, 1.0): {"return_mean": 130.0, "explicability": 145.0,
                                   "path_distance_to_sac": 0.1, "path_distance_to_expected": 0.0},
        Run("eps_oracle", "d1", 0, 1.0): {"return_mean": 133.0, "explicability": 154.0},
        Run("eps_unbiased", "d1", 0, 1.0): {"return_mean": 133.0, "explicability": 180.0,
                                            "curve_return": 90.0},
        Run("sac", "d3", 0): {"return_mean": 140.0, "pit_clearance": 0.7, "success_rate": 1.0},
        Run("eps", "d3", 0, 1.0): {"return_mean": 139.0, "explicability": 140.0, "pit_clearance": 0.8,
                                   "success_rate": 1.0},
        Run("eps", "d3", 0, 2.0): {"return_mean": -20.0, "explicability": 150.0, "pit_clearance": 3.4,
                                   "success_rate": 0.0},
        Run("policy_shaping", "d3", 0): {"return_mean": -30.0, "success_rate": 0.0},
        Run("policy_shaping", "d1", 0): {"return_mean": 140.0, "success_rate": 1.0},  # EPS's has none
        Run("eps", "d4", 0, 1.0): {"return_mean": 140.0, "explicability": 140.0, "pit_clearance": 0.8,
                                   "success_rate": 1.0},
        Run("policy_shaping", "d4", 0): {"return_mean": 140.0, "success_rate": 1.0},
        Run("eps", "d4", 0, 2.0): {"return_mean": 136.0, "explicability": 165.0, "pit_clearance": 3.3},
    }
    return list(found), {r.name: v for r, v in found.items()}


def test_each_claim_is_judged_against_the_references_of_its_own_seed() -> None:
    runs, results = _results()
    verdicts = claims(runs, results)
    oracle = {(v["claim"], v["seed"]): (v["value"], v["holds"])
              for v in verdicts if v["method"] == "eps_oracle"}
    # The oracle is judged by the same claims, so a learned run's miss can be told from the claim's.
    assert oracle == {("explicability above SAC's", 0): (pytest.approx(4.0), True),
                      ("return above the expected policy's", 0): (pytest.approx(13.0), True)}
    got = {(v["claim"], v["domain"], v["lam"], v["seed"]): (v["value"], v["holds"])
           for v in verdicts if v["method"] != "eps_oracle"}
    assert got.pop(("explicability above SAC's", "d1", 1.0, 0)) == (pytest.approx(5.0), True)
    assert got.pop(("explicability above SAC's", "d1", 1.0, 1)) == (pytest.approx(-5.0), False)
    # Seed 1's expected policy returns 135, above EPS's 130: the claim fails there only.
    assert got.pop(("return above the expected policy's", "d1", 1.0, 0)) == (pytest.approx(10.0), True)
    assert got.pop(("return above the expected policy's", "d1", 1.0, 1)) == (pytest.approx(-5.0), False)
    assert got.pop(("paths differ from SAC's and the expected policy's", "d1", 1.0, 0)) == (
        pytest.approx(0.1), True)
    assert got.pop(("paths differ from SAC's and the expected policy's", "d1", 1.0, 1)) == (0.0, False)
    assert got.pop(("unbiased EPS keeps >= 95 % of SAC's return", "d1", 1.0, 0)) == (pytest.approx(0.95), True)
    # Same final share, but its learning curve averages 90 against SAC's 100: that claim fails.
    assert got.pop(("unbiased EPS's learning curve keeps >= 95 % of SAC's", "d1", 1.0, 0)) == (
        pytest.approx(0.9), False)
    # D3: further from the pit on the ice holds; the sand road (clearance 3.4) is not "on the ice".
    assert got.pop(("on the ice, further from the pit than SAC", "d3", 1.0, 0)) == (pytest.approx(0.1), True)
    assert got.pop(("on the ice, further from the pit than SAC", "d3", 2.0, 0))[1] is False
    assert got.pop(("policy shaping's success below EPS's (lambda 1)", "d3", None, 0)) == (-1.0, True)
    # Outside D3 too (the table shows it everywhere); level success is not "below".
    assert got.pop(("policy shaping's success below EPS's (lambda 1)", "d4", None, 0)) == (0.0, False)
    assert got.pop(("takes her sand road", "d4", 1.0, 0)) == (0.8, False)
    assert got.pop(("takes her sand road", "d4", 2.0, 0)) == (3.3, True)
    assert not got  # lambda 0 is SAC's own objective: no verdicts on it


def test_learned_minus_oracle_uses_the_seeds_with_both() -> None:
    runs, results = _results()
    assert oracle_gaps(runs, results) == [{"domain": "d1", "lam": 1.0, "seeds": 1, "return": -3.0,
                                           "explicability": 1.0, "return_per_seed": [-3.0],
                                           "explicability_per_seed": [1.0]}]


def test_the_table_says_at_how_many_seeds_each_claim_holds_and_where_not() -> None:
    runs, results = _results()
    table = markdown(summarise(runs, results))
    assert "| d1 | explicability above SAC's | eps | 1 | 1 / 2 | 0: 5.00, 1: -5.00 | seed 1 |" in table
    assert "| d1 | explicability above SAC's | eps_oracle | 1 | 1 / 1 | 0: 4.00 | — |" in table
    assert "| d4 | takes her sand road | eps | 2 | 1 / 1 | 0: 3.30 | — |" in table
    assert "| d1 | 1 | 1 | -3.00 | +1.00 |" in table


def test_no_share_of_a_failed_sac_run_is_judged() -> None:
    runs = [Run("sac", "d2", 0), Run("eps_unbiased", "d2", 0, 1.0)]
    results = {runs[0].name: {"return_mean": -10.0, "curve_return": -20.0},
               runs[1].name: {"return_mean": 5.0, "curve_return": 2.0}}
    assert claims(runs, results) == []


def test_curve_return_is_read_from_the_folders_that_hold_a_learning_curve(tmp_path: Path) -> None:
    runs = [Run("sac", "d1", 0), Run("eps_unbiased", "d1", 0, 1.0)]
    results = {r.name: {"return_mean": 140.0} for r in runs}
    (tmp_path / "sac").mkdir()
    (tmp_path / "sac" / "learning_curve.json").write_text(json.dumps(
        [{"frames": 0, "return_mean": 100.0}, {"frames": 10, "return_mean": 140.0}]))
    got = with_curve_return(runs, results, {runs[0].name: tmp_path / "sac", runs[1].name: tmp_path / "none"})
    assert got[runs[0].name]["curve_return"] == pytest.approx(120.0)
    assert "curve_return" not in got[runs[1].name]  # no learning_curve.json there: nothing made up
    assert "curve_return" not in results[runs[0].name]  # the input is left as it was
