"""The preference pipeline's stages as a user composes them, and the bad inputs they refuse in one line."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from helpers import load_recipe, tiny_config
from tensordict import TensorDict

from eps_torchrl.envs import LayoutError, make_navigation
from eps_torchrl.envs.domain import Domain, NavigationDomain, load_domain
from eps_torchrl.humans import FunctionalHuman, make_human
from eps_torchrl.modules import GaussianDynamics, SurrogateReward
from eps_torchrl.preferences import (
    BradleyTerryModel,
    ExpectationModel,
    PreferenceModelError,
    RewardFitter,
    make_preference_model,
)
from eps_torchrl.transforms import ReshapedReward, as_surrogate
from eps_torchrl.transforms.reshaped_reward import SURROGATE

eps = load_recipe("eps_sac")
WALLED_GOAL = {"name": "walled", "size": 6, "start": [1, 1], "goal": {"x": [2, 2], "y": [2, 2]},
               "walls": [{"x": [2, 2], "y": [2, 3]}], "pit": None}


def pairs_of(steps: int = 40) -> TensorDict:
    env = make_navigation("d1", batch_size=80, seed=0, exploring_starts=1.0)
    torch.manual_seed(0)
    return env.rollout(10, break_when_any_done=False).reshape(-1, 2, 10)[:steps]


def learners() -> tuple[SurrogateReward, GaussianDynamics]:
    return SurrogateReward(2, 2, obs_range=(0, 7)), GaussianDynamics(2, 2, obs_range=(0, 7))


def test_both_domains_implement_the_one_interface() -> None:
    navigation = load_domain("d1")
    driving = load_domain({"kind": "driving", "name": "highway"})
    for domain in (navigation, driving):
        assert isinstance(domain, Domain), type(domain)
    assert navigation.failure_key == "pit" == navigation.make_env(1, 0).FAILURE_KEY
    assert not navigation.discrete_actions
    assert driving.failure_key == "crashed" and driving.discrete_actions and "oracle" in driving.unsupported
    with pytest.raises(ValueError, match=r"domain.kind='boat' is not allowed; allowed: 'navigation'"):
        load_domain({"kind": "boat"})


def test_a_goal_inside_a_wall_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    with pytest.raises(LayoutError, match=r"layout 'walled': goal cell\(s\) \[\(2, 2\)\] lie in a wall"):
        NavigationDomain.from_spec(WALLED_GOAL)
    run_dir = tmp_path / "run"
    cfg = tiny_config("eps_sac", run_dir)
    cfg.domain = WALLED_GOAL
    with pytest.raises(LayoutError, match="lie in a wall"):
        eps.train_eps(cfg)
    assert not run_dir.exists()


def test_a_preference_model_refuses_predictions_before_any_answer_is_fitted() -> None:
    reward, dynamics = learners()
    for model in (ExpectationModel(reward, dynamics), BradleyTerryModel(reward)):
        with pytest.raises(PreferenceModelError, match=r"has no answers fitted yet"):
            model.logits(pairs_of())
    model = ExpectationModel(reward, dynamics)
    pairs = model.prepare(pairs_of())
    RewardFitter(epochs=1)(model, pairs, torch.ones(pairs.shape[0]), seed=0)
    assert model.logits(pairs).shape == (pairs.shape[0], 1)
    with pytest.raises(ValueError, match=r"model='gpt' is not allowed; allowed: \['expectation', 'bradley"):
        make_preference_model("gpt", reward)


def test_a_model_round_trips_through_its_state_dict() -> None:
    a, b = ExpectationModel(*learners()), ExpectationModel(*learners())
    pairs = a.prepare(pairs_of())
    RewardFitter(epochs=2)(a, pairs, torch.ones(pairs.shape[0]), seed=0)
    b.load_state_dict(a.state_dict())
    assert b.fitted and torch.equal(a.logits(pairs), b.logits(b.prepare(pairs_of())))


def test_a_functional_human_refuses_a_belief_of_the_wrong_shape() -> None:
    good = FunctionalHuman(lambda o, a, n: -(n - o).square().sum(-1), lambda o, a, n: -torch.ones(o.shape[:-1]))
    answers = good.label(pairs_of())
    assert answers["label"].shape == (40,) and not answers["skipped"].any()
    wrong = FunctionalHuman(lambda o, a, n: (n - o), lambda o, a, n: -torch.ones(o.shape[:-1]))
    with pytest.raises(ValueError, match=r"belief_log_prob returned shape \[40, 2, 10, 2\] for steps shaped "
                                         r"\[40, 2, 10\]; allowed: \[40, 2, 10\]"):
        wrong.label(pairs_of())
    nan = FunctionalHuman(lambda o, a, n: torch.full(o.shape[:-1], float("nan")), lambda o, a, n: o[..., 0])
    with pytest.raises(ValueError, match="belief_log_prob returned a non-finite value"):
        nan.label(pairs_of())
    with pytest.raises(TypeError, match="reward=3 is not allowed"):
        FunctionalHuman(lambda o, a, n: o[..., 0], 3)


def test_a_functional_human_with_the_grid_belief_scores_as_the_grid_human_does() -> None:
    """Her belief and reward given as functions reproduce the navigation human's step scores."""
    grid = make_human("d1")
    her = FunctionalHuman(lambda o, a, n: grid.belief_log_prob(TensorDict(
        {"observation": o, "action": a, ("next", "observation"): n,
         ("next", "reward"): torch.zeros(*o.shape[:-1], 1)},
        o.shape[:-1])),
        lambda o, a, n: torch.zeros(o.shape[:-1]))
    pairs = pairs_of()
    expected = grid.step_scores(pairs) - pairs["next", "reward"].squeeze(-1)
    torch.testing.assert_close(her.step_scores(pairs), expected)


def test_the_reshaped_reward_takes_a_tensordict_module_and_honours_its_keys() -> None:
    with pytest.raises(TypeError, match=r"allowed: a TensorDictModule writing u"):
        ReshapedReward(lambda obs, act: obs[..., 0], lam=1.0)
    # A surrogate that reads the observation only and writes its own key.
    mine = as_surrogate(lambda obs: 2 * obs[..., 0], in_keys=("observation",), out_key="u_mine")
    shaping = ReshapedReward(mine, lam=1.0)
    td = TensorDict({"observation": torch.ones(3, 2), ("next", "reward"): torch.zeros(3, 1)}, [3])
    assert torch.equal(shaping.surrogate_u(td), torch.full((3,), 2.0))
    stored = shaping.inv(td.clone())
    assert torch.equal(stored[SURROGATE], torch.full((3,), 2.0))
    assert shaping.in_keys[:1] == ["observation"] and "action" not in shaping.in_keys


def test_sac_on_a_layout_without_a_human_finishes_and_says_so(tmp_path: Path) -> None:
    """SAC needs no human: on a layout with no belief shipped it trains, writes eval.json, and
    eval.json carries no explicability rather than failing at the end."""
    layout = {"name": "plain", "size": 6, "start": [1, 1], "goal": {"x": [4, 4], "y": [4, 4]}, "pit": None,
              "horizon": 12, "v_max": 1.0}
    result = load_recipe("sac").train_sac(tiny_config("sac", tmp_path, domain=layout))
    assert result["domain"] == "plain" and "explicability" not in result and "measured_with" not in result
    assert (tmp_path / "eval.json").is_file() and (tmp_path / "paths.png").is_file()
