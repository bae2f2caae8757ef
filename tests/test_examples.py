"""The examples run as a user would run them (python examples/<name>.py)."""

from __future__ import annotations

import math
import runpy

import pytest
import torch
from helpers import REPO


def test_learn_and_reshape_gives_a_reshaped_sample(capsys: pytest.CaptureFixture[str]) -> None:
    """The stages composed by hand on D1 run and give a reshaped reward sample."""
    torch.manual_seed(0)
    runpy.run_path(str(REPO / "examples" / "learn_and_reshape.py"), run_name="__main__")
    assert capsys.readouterr().out.strip().endswith("torch.Size([256, 1])")


def load_example(name: str):
    return runpy.run_path(str(REPO / "examples" / f"{name}.py"), run_name=f"example_{name}")


def test_compose_eps_runs_at_a_tiny_budget_and_asks_her() -> None:
    """The hand-composed EPS (TorchRL's Collector, buffer and SACLoss with this package's stages)
    runs end to end: queries answered, episodes evaluated, her explicability measured."""
    result = load_example("compose_eps")["train"](frames=800, eval_episodes=4)
    assert result["answers"] == 200  # rounds at 400 and 800 frames, 100 pairs each
    assert 0.0 <= result["success_rate"] <= 1.0 and math.isfinite(result["explicability"])


@pytest.mark.slow
def test_compose_eps_reaches_its_goal_and_matches_sac_with_an_unbiased_human() -> None:
    """At its default budget the composed EPS reaches the ford layout's goal at >= 90 % of episodes;
    with a human who knows the ford, its return is within 5 % of SAC's at the same seed."""
    train = load_example("compose_eps")["train"]
    eps, sac, unbiased = train(), train(lam=0.0), train(unbiased=True)
    assert eps["success_rate"] >= 0.9, eps
    assert abs(unbiased["return_mean"] - sac["return_mean"]) <= 0.05 * abs(sac["return_mean"]), (unbiased, sac)


def test_custom_env_learns_her_expectations_on_pendulum_at_a_tiny_budget() -> None:
    """EPS on gymnasium's Pendulum with a human given as two functions: her answers are in, and
    every measure is finite."""
    result = load_example("custom_env")["train"](frames=1200, queries=200)
    assert result["answers"] == 200 and result["frames"] == 1200
    assert all(math.isfinite(v) for v in result.values()), result


def test_people_answer_the_composed_eps_through_the_browser_service(tmp_path) -> None:
    """``examples/people.py``: the same stages with the labelling service as the labeler; a
    simulated person answers every pair over its JSON API, and the run trains on her answers."""
    import threading

    from helpers import answer_like_a_person

    from eps_torchrl.labelling import LabelStore

    info, stop = tmp_path / "labelling.json", threading.Event()
    person = threading.Thread(target=answer_like_a_person, args=(info, "ann", stop), daemon=True)
    person.start()
    try:
        result = load_example("people")["train_with_people"](
            frames=800, db=tmp_path / "labels.sqlite", port=0, timeout_s=60, info_path=info)
    finally:
        stop.set()
        person.join(timeout=10)
    assert result["answers"] == 200  # every pair of both rounds answered in time
    progress = LabelStore(tmp_path / "labels.sqlite").progress()
    assert progress["pairs"] == 200 and math.isfinite(result["explicability"])
