"""Win rate and path distance (measures of docs/method.md) and their use against finished runs."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from eps_torchrl.envs import make_navigation
from eps_torchrl.envs.layout import Region
from eps_torchrl.evaluation.measures import comparisons, curve_return, path_distance, pit_clearance, win_rate
from eps_torchrl.evaluation.rollouts import MASK, episode_paths, run_episodes
from eps_torchrl.humans import make_human
from eps_torchrl.training.run import save_eval_trajectories


def random_episodes(seed: int):
    torch.manual_seed(seed)
    return run_episodes(make_navigation("d1", batch_size=16, seed=seed), None, 50)


def test_win_rate_is_a_half_against_itself_and_favours_what_she_expects() -> None:
    human = make_human("d1", beta=1.0)
    a, b = random_episodes(0), random_episodes(1)
    assert win_rate(human, a, a) == pytest.approx(0.5)
    assert win_rate(human, a, b) == pytest.approx(1 - win_rate(human, b, a), abs=1e-6)
    # Her probability on matched lengths, by hand, for the first pair of episodes.
    steps = int(min(a[MASK][0].sum(), b[MASK][0].sum()))
    s_a, s_b = (human.step_scores(ep[0, :steps]).sum() for ep in (a, b))
    assert win_rate(human, a[:1], b[:1]) == pytest.approx(torch.sigmoid(s_a - s_b).item(), rel=1e-5)


def test_pit_clearance_measures_the_closest_approach_to_the_pit_area() -> None:
    pit = Region(2, 4, 4, 5)  # D1's pit: cells x 2..4, y 4..5, i.e. the area [2, 5] x [4, 6]
    below = torch.tensor([[1.0, 1.0], [3.0, 3.5], [5.5, 3.0]])  # passes 0.5 under it
    corner = torch.tensor([[5.3, 3.6]])  # 0.3 right of and 0.4 below its corner (5, 4)
    inside = torch.tensor([[1.0, 1.0], [3.0, 4.2]])
    assert pit_clearance([below], pit) == pytest.approx(0.5)
    assert pit_clearance([corner], pit) == pytest.approx(0.5)
    assert pit_clearance([inside], pit) == 0.0
    assert pit_clearance([below, inside], pit) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="at least one path"):
        pit_clearance([], pit)


def test_curve_return_averages_over_frames_so_a_later_rise_scores_lower() -> None:
    early = [{"frames": 0, "return_mean": 0.0}, {"frames": 10, "return_mean": 100.0},
             {"frames": 20, "return_mean": 100.0}]
    late = [{"frames": 0, "return_mean": 0.0}, {"frames": 10, "return_mean": 0.0},
            {"frames": 20, "return_mean": 100.0}]
    assert curve_return(early) == pytest.approx(75.0)  # trapezoids: (50 + 100) / 2
    assert curve_return(late) == pytest.approx(25.0)
    # Uneven spacing is weighted by frames: a long flat stretch at 100 dominates.
    assert curve_return([{"frames": 0, "return_mean": 0.0}, {"frames": 1, "return_mean": 100.0},
                         {"frames": 101, "return_mean": 100.0}]) == pytest.approx((50 + 10_000) / 101)
    assert curve_return([{"frames": 5, "return_mean": 42.0}]) == 42.0
    with pytest.raises(ValueError, match="frames must increase"):
        curve_return([{"frames": 10, "return_mean": 1.0}, {"frames": 10, "return_mean": 2.0}])
    with pytest.raises(ValueError, match="empty learning curve"):
        curve_return([])


def test_path_distance_is_zero_to_itself_and_follows_a_shift() -> None:
    paths = [torch.tensor([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]])]
    assert path_distance(paths, paths) == 0.0
    assert path_distance(paths, [p + torch.tensor([0.0, 0.5]) for p in paths]) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="at least one path"):
        path_distance(paths, [])


def test_comparisons_read_finished_runs(tmp_path: Path) -> None:
    human = make_human("d1")
    sac, expected, mine = random_episodes(0), random_episodes(1), random_episodes(2)
    save_eval_trajectories(sac, tmp_path / "sac" / "eval_trajectories.pt")
    save_eval_trajectories(expected, tmp_path / "expected" / "expected_trajectories.pt")
    out = comparisons(human, mine, tmp_path / "sac", tmp_path / "expected")
    assert out["win_rate_vs_sac"] == pytest.approx(win_rate(human, mine, sac))
    assert out["path_distance_to_sac"] == pytest.approx(path_distance(episode_paths(mine), episode_paths(sac)))
    assert out["path_distance_to_expected"] == pytest.approx(
        path_distance(episode_paths(mine), episode_paths(expected)))
    assert comparisons(human, mine) == {}
