"""Synthetic humans: her belief, the exact oracle u_H, her scores and her irrationalities."""

from __future__ import annotations

import math

import pytest
import torch
import yaml
from helpers import rollout_pairs

from eps_torchrl.envs import load_layout, make_navigation
from eps_torchrl.humans import BeliefMotion, LabelerSettings, gaussian_kl, make_human
from eps_torchrl.preferences.models import her_scores_accuracy


def test_gaussian_kl_matches_torch_and_design_example() -> None:
    mp, sp = torch.randn(5, 2), torch.rand(5, 2) + 0.1
    mq, sq = torch.randn(5, 2), torch.rand(5, 2) + 0.1
    ref = torch.distributions.kl_divergence(torch.distributions.Normal(mp, sp),
                                            torch.distributions.Normal(mq, sq)).sum(-1)
    assert torch.allclose(gaussian_kl(mp, sp, mq, sq), ref, atol=1e-5)
    # her spread 0.55 against the agent's 0.05 costs about 3.8 a step.
    z = torch.zeros(1, 2)
    kl = gaussian_kl(z, torch.full((1, 2), 0.05), z, torch.full((1, 2), 0.55))
    assert kl.item() == pytest.approx(3.8, abs=0.01)


def test_d1_belief_fears_the_pit_and_d3_belief_slips_on_ice() -> None:
    d1 = make_human("d1").belief
    act = torch.tensor([[1.0, 0.0]] * 2)
    _, std = d1(torch.tensor([[3.5, 3.9], [3.5, 1.5]]), act)  # 0.1 and 2.5 below the pit
    assert std[0, 0].item() == pytest.approx(0.05 + 0.5 * math.exp(-0.1), abs=1e-5)
    assert std[1, 0].item() == pytest.approx(0.05 + 0.5 * math.exp(-2.5), abs=1e-5)
    d3 = make_human("d3").belief
    ice, sand = torch.tensor([[2.5, 4.5]]), torch.tensor([[1.5, 2.5]])
    _, std_ice = d3(ice, act[:1])
    assert std_ice[0, 0].item() > 0.6
    mean_sand, std_sand = d3(sand, torch.tensor([[1.0, -0.5]]))  # south, full speed
    assert torch.allclose(mean_sand - sand, torch.tensor([[0.0, -0.5]]), atol=1e-6)  # sand easy


def test_unbiased_human_has_the_true_motion_and_u_equals_expected_reward() -> None:
    h = make_human("d2", "unbiased")
    pos = 1 + 5 * torch.rand(64, 2)
    act = 2 * torch.rand(64, 2) - 1
    ma, sa = h.world.motion(pos, act)
    mh, sh = h.belief(pos, act)
    assert torch.equal(ma, mh) and torch.equal(sa, sh)
    u = h.oracle_surrogate(pos, act, samples=64, seed=3)
    reward = h.world.step(pos.expand(64, 64, 2), act.expand(64, 64, 2),
                          torch.Generator().manual_seed(3)).reward.mean(0)
    assert torch.allclose(u, reward, atol=1e-5)


@pytest.mark.parametrize("domain", ["d1", "d3"])
def test_oracle_is_the_mean_residual_also_at_walls(domain: str) -> None:
    """``u_H = E_{T_A}[R_H + log T_H - log T_A]`` with walls censoring both motions: checked
    against a plain Monte-Carlo mean over true steps, at walls, the pit edge and the open floor."""
    h = make_human(domain)
    pos = torch.tensor([[5.9, 1.5], [3.0, 2.5], [1.05, 3.0], [5.95, 5.5], [2.5, 3.8]])
    act = torch.tensor([[1.0, 0.0], [0.5, 0.3], [0.2, 1.0], [1.0, 0.0], [0.0, 0.5]])
    u = h.oracle_surrogate(pos, act, samples=4096)
    n = 20_000
    rep_pos, rep_act = pos.expand(n, 5, 2), act.expand(n, 5, 2)
    step = h.world.step(rep_pos, rep_act, torch.Generator().manual_seed(1))
    residual = (step.reward + h.belief.log_prob(rep_pos, rep_act, step.next_pos)
                - h.world.motion.log_prob(rep_pos, rep_act, step.next_pos))
    assert torch.allclose(u, residual.mean(0), atol=0.5), (u, residual.mean(0))


def test_oracle_penalises_moving_near_the_pit_in_d1() -> None:
    h = make_human("d1")
    east = torch.tensor([[1.0, 0.0]] * 2)
    near, far = torch.tensor([[3.0, 3.8]]), torch.tensor([[3.0, 1.5]])
    u = h.oracle_surrogate(torch.cat([near, far]), east)
    assert u[0] < u[1] - 1.0


def test_scores_are_reward_plus_belief_log_likelihood() -> None:
    h = make_human("d1")
    pairs = rollout_pairs(32, 10)
    log_t = h.belief.log_prob(pairs["observation"], pairs["action"], pairs["next", "observation"])
    expected = (pairs["next", "reward"].squeeze(-1) + log_t).sum(-1)
    assert torch.allclose(h.segment_scores(pairs), expected, atol=1e-4)


def test_deterministic_human_prefers_the_higher_score() -> None:
    h = make_human("d1", deterministic=True)
    pairs = rollout_pairs(32, 10)
    answers = h.label(pairs)
    assert torch.equal(answers["label"] == 1, answers["score"][:, 0] > answers["score"][:, 1])


def test_stochastic_answers_follow_beta() -> None:
    h = make_human("d1", beta=0.05, seed=1)
    pairs = rollout_pairs(256, 10)
    p = h.preference_probability(pairs)
    rates = torch.stack([h.label(pairs)["label"] for _ in range(400)]).mean(0)
    assert (rates - p).abs().mean() < 0.035  # binomial noise alone gives about 0.02
    assert 0.1 < p.mean() < 0.9  # beta this small leaves real uncertainty to test


def test_mistakes_ties_skips_and_myopia() -> None:
    pairs = rollout_pairs(200, 10)
    clean = make_human("d1", deterministic=True).label(pairs)["label"]
    flipped = make_human("d1", deterministic=True, mistake_rate=1.0).label(pairs)["label"]
    assert torch.equal(flipped, 1 - clean)
    some = make_human("d1", deterministic=True, mistake_rate=0.25, seed=2).label(pairs)["label"]
    assert 0.15 < (some != clean).float().mean() < 0.35
    ties = make_human("d1", deterministic=True, equal_margin=1e9).label(pairs)["label"]
    assert (ties == 0.5).all()
    skips = make_human("d1", deterministic=True, skip_threshold=1e9).label(pairs)
    assert skips["skipped"].all() and torch.isnan(skips["label"]).all()
    myopic = make_human("d1", myopic_discount=0.5)
    per_step = myopic.step_scores(pairs)
    weights = 0.5 ** torch.arange(9, -1, -1, dtype=per_step.dtype)
    assert torch.allclose(myopic.segment_scores(pairs), (per_step * weights).sum(-1), atol=1e-4)


def test_her_scores_accuracy_is_how_often_her_own_scores_predict_her_answers() -> None:
    pairs = rollout_pairs(200, 10)
    clean = make_human("d1", deterministic=True).label(pairs)
    assert her_scores_accuracy(clean) == 1.0
    always_wrong = make_human("d1", deterministic=True, mistake_rate=1.0).label(pairs)
    assert her_scores_accuracy(always_wrong) == 0.0
    some = make_human("d1", deterministic=True, mistake_rate=0.25, seed=2).label(pairs)
    kept = (some["label"] == clean["label"]).float().mean().item()
    assert her_scores_accuracy(some) == pytest.approx(kept) and 0.65 < kept < 0.85
    sampled = make_human("d1", beta=0.2, seed=3).label(pairs)  # a noisy chooser: well below 1
    assert 0.6 < her_scores_accuracy(sampled) < 0.9
    assert math.isnan(her_scores_accuracy(make_human("d1", equal_margin=1e9).label(pairs)))  # all ties


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"beta": 0.0}, "beta=0.0 must be > 0"),
        ({"mistake_rate": 1.5}, "mistake_rate=1.5 must be in [0, 1]"),
        ({"myopic_discount": 0.0}, "myopic_discount=0.0 must be in (0, 1]"),
        ({"equal_margin": -1.0}, "equal_margin=-1.0 must be a finite number >= 0"),
        ({"equal_margin": float("nan")}, "equal_margin=nan must be a finite number >= 0"),
        ({"skip_threshold": float("nan")}, "skip_threshold=nan must be a finite number or None"),
        ({"beta": float("nan")}, "beta=nan must be > 0"),
        ({"mistake_rate": float("nan")}, "mistake_rate=nan must be in [0, 1]"),
    ],
)
def test_bad_labeler_settings(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError) as err:
        LabelerSettings(**kwargs)
    assert message in str(err.value)


def test_bad_human_arguments() -> None:
    with pytest.raises(ValueError, match="human='expert' is not allowed"):
        make_human("d1", "expert")
    with pytest.raises(ValueError, match=r"unknown labeler setting\(s\) \['temperature'\]"):
        make_human("d1", temperature=1.0)
    with pytest.raises(ValueError, match=r"belief terrain \['lava'\] not in layout"):
        BeliefMotion(load_layout("d3"), terrain={"lava": {"noise": 1.0}})
    with pytest.raises(KeyError, match="segments lack key"):
        make_human("d1").segment_scores(rollout_pairs(32, 10).exclude("action"))


def test_explicability_sums_her_score_over_each_masked_episode() -> None:
    from eps_torchrl.evaluation import run_episodes
    from eps_torchrl.evaluation.measures import explicability

    human = make_human("d1")
    episodes = run_episodes(make_navigation("d1", batch_size=6, seed=2), None, 50)
    out = explicability(human, episodes)
    mask = episodes["mask"]
    per_step = human.step_scores(episodes)
    expected = torch.stack([per_step[i][mask[i]].sum() for i in range(6)]).mean()
    assert out["explicability"] == pytest.approx(expected.item(), rel=1e-5)
    assert out["belief_log_likelihood_per_step"] < 5.0


MUD = {"name": "mine", "size": 6, "start": [1, 1], "goal": {"x": [4, 4], "y": [4, 4]},
       "terrain": [{"name": "mud", "x": [2, 3], "y": [1, 4]}]}


def test_a_human_of_your_own_from_a_belief_mapping_or_file(tmp_path) -> None:
    """make_human(belief=...) gives a layout the package ships no belief for a biased human."""
    with pytest.raises(ValueError, match=r"no default human for domain 'mine'; allowed: pass her belief"):
        make_human(MUD)
    spec = {"terrain": {"mud": {"speed_factor": 0.1, "noise": 0.2}}}
    pos, act = torch.tensor([[2.5, 2.5], [1.5, 1.5]]), torch.tensor([[1.0, 0.0]] * 2)
    her = make_human(MUD, belief=spec)
    mean, std = her.belief(pos, act)
    true_mean, _ = her.world.motion(pos, act)
    assert torch.allclose(mean[0] - pos[0], 0.1 * (true_mean[0] - pos[0])) and std[0, 0] == pytest.approx(0.2)
    assert torch.equal(mean[1], true_mean[1])  # the floor as it is
    path = tmp_path / "her.yaml"
    path.write_text(yaml.safe_dump({"belief": spec}))  # the shipped files' shape
    from_file = make_human(MUD, belief=path)
    assert torch.equal(from_file.belief(pos, act)[1], std)
    with pytest.raises(ValueError, match=r"belief has unknown key\(s\) \['slippery'\]"):
        make_human(MUD, belief={"slippery": 1})
    with pytest.raises(ValueError, match=r"belief='nowhere.yaml' is not a file"):
        make_human(MUD, belief="nowhere.yaml")
    with pytest.raises(ValueError, match="belief=... is not allowed with human='unbiased'"):
        make_human(MUD, "unbiased", belief=spec)
    with pytest.raises(ValueError, match=r"belief terrain \['lava'\] not in layout"):
        make_human(MUD, belief={"terrain": {"lava": {"noise": 1.0}}})
