"""Learning checks: each part of the method must learn something a broken part cannot.

Seconds each. The preference learners fit D1 labels of the domain's synthetic human; SAC and
oracle EPS train through their recipes on a small layout defined here, whose answer is known:
SAC crosses a strip of floor she believes is deep mud, her expected policy (SAC in her believed
world) takes the road round it, and EPS at a large lambda bends from SAC's path toward hers.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from helpers import recipe_config, run_recipe, synthetic_human_for
from tensordict import TensorDict, TensorDictBase

from eps_torchrl.envs import make_navigation
from eps_torchrl.envs.world import NavigationWorld
from eps_torchrl.evaluation import episode_metrics, episode_paths, run_episodes
from eps_torchrl.evaluation.measures import path_distance
from eps_torchrl.evaluation.rollouts import load_trajectories
from eps_torchrl.humans import make_human
from eps_torchrl.modules import SurrogateReward
from eps_torchrl.preferences.models import preference_accuracy
from eps_torchrl.reproduction import spearman
from eps_torchrl.training.fit import LOG_T_HAT, bradley_terry_pair_logits, expectation_pair_logits, fit_reward


# ---------------------------------------------------------------------- the preference learners
def random_pairs(n: int, k: int, seed: int) -> TensorDictBase:
    """``[n, 2, k]`` D1 segment pairs of random actions from anywhere on the floor."""
    env = make_navigation("d1", batch_size=2 * n, seed=seed, exploring_starts=1.0)
    return env.rollout(k, break_when_any_done=False).reshape(n, 2, k)


@pytest.fixture(scope="module")
def d1_answers() -> tuple[TensorDictBase, torch.Tensor, TensorDictBase, torch.Tensor]:
    """500 training and 1,000 held-out D1 pairs (k = 10) with the default human's answers."""
    torch.manual_seed(0)
    human = make_human("d1", seed=0)
    train, test = random_pairs(500, 10, seed=0), random_pairs(1000, 10, seed=1)
    return train, human.label(train)["label"], test, human.label(test)["label"]


def test_u_hat_fit_with_the_true_dynamics_predicts_her_and_ranks_like_the_oracle(d1_answers) -> None:
    """The expectation model, given the true ``log T_A``, learns a ``u^_H`` that predicts her
    held-out answers and orders state-actions as the exact ``u_H`` does.

    Measured here: accuracy 0.771, Spearman 0.707; with her labels flipped, Spearman -0.64, and
    with the oracle's KL dropped, 0.41. The recipe's full-size net reaches about 0.78 / 0.73."""
    train, labels, test, test_labels = d1_answers
    human = make_human("d1")
    for pairs in (train, test):  # the true T_A in place of a fitted T^_A
        log_t = human.world.motion.log_prob(pairs["observation"], pairs["action"], pairs["next", "observation"])
        pairs.set(LOG_T_HAT, log_t.unsqueeze(-1))
    torch.manual_seed(0)
    reward = SurrogateReward(2, 2, hidden=(64, 64), obs_range=(0.0, 7.0))
    logits = lambda p: expectation_pair_logits(reward, None, p)  # noqa: E731
    fit_reward(reward, logits, train, labels, epochs=60, lr=1e-3, seed=0)
    with torch.no_grad():
        accuracy = preference_accuracy(logits(test), test_labels)
        flat = test.reshape(-1)[:2000]
        u_hat = reward.predict(flat["observation"], flat["action"])[0].mean(-1)
    rank = spearman(u_hat.tolist(), human.oracle_surrogate(flat["observation"], flat["action"]).tolist())
    assert accuracy > 0.70, accuracy
    assert rank > 0.55, rank


def straight_segment(world: NavigationWorld, start: tuple[float, float], action: tuple[float, float],
                     k: int = 5) -> TensorDict:
    """``k`` steps of one fixed action from ``start`` in the true world (seeded noise)."""
    pos, act = torch.tensor([start]), torch.tensor([action])
    g = torch.Generator().manual_seed(0)
    obs, nxt, rew = [], [], []
    for _ in range(k):
        step = world.step(pos, act, g)
        obs.append(pos)
        nxt.append(step.next_pos)
        rew.append(step.reward)
        pos = step.next_pos
    return TensorDict({"observation": torch.cat(obs), "action": act.expand(k, 2),
                       "next": {"observation": torch.cat(nxt), "reward": torch.cat(rew).unsqueeze(-1)}}, [k])


def test_drlhp_reward_ranks_a_walk_to_the_goal_above_a_walk_into_the_pit(d1_answers) -> None:
    """After a Bradley-Terry fit on her answers, ``sum_t r^`` ranks four known-better segments
    (east on the open floor) above their worse twins (north into the pit), as her scores do.

    Measured here: logits 0.69 to 1.12; with her labels flipped, -0.45 to -1.02."""
    train, labels, _, _ = d1_answers
    human = make_human("d1")
    good = [straight_segment(human.world, (x, 1.5), (1.0, 0.0)) for x in (1.5, 1.8, 2.1, 2.4)]
    bad = [straight_segment(human.world, (x, 1.9), (1.0, 0.5)) for x in (2.2, 2.8, 3.4, 4.0)]
    contrast = torch.stack([torch.stack([g, b]) for g, b in zip(good, bad, strict=True)])
    assert (contrast["next", "reward"][:, 1, -1] < -90).all()  # each worse segment ends in the pit
    her = human.segment_scores(contrast)
    assert (her[:, 0] - her[:, 1] > 50).all()  # known better, by her own scores
    torch.manual_seed(0)
    reward = SurrogateReward(2, 2, hidden=(64, 64), obs_range=(0.0, 7.0))
    logits = lambda p: bradley_terry_pair_logits(reward, p)  # noqa: E731
    fit_reward(reward, logits, train, labels, epochs=30, lr=1e-3, seed=0)
    with torch.no_grad():
        ranked = logits(contrast).squeeze(-1)
    assert (ranked > 0.25).all(), ranked


# ---------------------------------------------------------------------- SAC and oracle EPS
# Floor x, y in 1..5 (v_max 1: a cell a step). From the start (1, 2) the goal (5, 2) is 4 steps
# east along row 2, whose middle cells (2..4, 2) are plain floor she believes is deep mud (the
# agent at a tenth of its speed, and noisy), with a wall below them; the road round the mud, over
# row 3, is one step longer. In her believed world the straight road cannot reach the goal within
# the horizon, so her expected policy goes round; the exact u_H charges each mud step its KL
# (about 12), so EPS at a large lambda goes round too.
MUD_LAYOUT = {
    "name": "mud", "size": 7, "start": [1, 2], "goal": {"x": [5, 5], "y": [2, 2]}, "pit": None,
    "walls": [{"x": [2, 4], "y": [1, 1]}],
    "terrain": [{"name": "mud", "x": [2, 4], "y": [2, 2], "speed_factor": 1.0, "noise": 0.05}],
    "horizon": 12, "v_max": 1.0,
}
MUD_BELIEF = {"terrain": {"mud": {"speed_factor": 0.1, "noise": 0.2}}}
LEARN = ["frames=2000", "collect.frames_per_batch=100", "collect.num_envs=4",
         "collect.init_random_frames=200", "sac.hidden=[64,64]", "sac.batch_size=64", "sac.lr=1e-3",
         "sac.buffer_size=5000", "eval.episodes=16", "eval.every=2000", "checkpoint_every=2000",
         "logger=none", "threads=1"]
ORACLE_LAM = 5.0


@pytest.fixture(scope="module")
def mud_runs(tmp_path_factory) -> dict[str, dict]:
    """SAC, her expected policy and oracle EPS at ``ORACLE_LAM`` on the mud layout, trained once,
    and random actions' metrics there (``"random"``)."""
    root = tmp_path_factory.mktemp("mud")
    with synthetic_human_for(MUD_LAYOUT["name"], MUD_BELIEF):
        runs = {
            "sac": run_recipe("sac", recipe_config("sac", root / "sac", *LEARN, domain=MUD_LAYOUT)),
            "expected": run_recipe("sac", recipe_config("sac", root / "expected", *LEARN, "world=human",
                                                        "method=expected", domain=MUD_LAYOUT)),
        }
        runs["eps"] = run_recipe("eps_sac", recipe_config(
            "eps_sac", root / "eps", *LEARN, "oracle=true", f"lam={ORACLE_LAM}",
            "preferences.start_after=200", "preferences.query_every=200",
            f"compare.sac_run={root / 'sac'}", f"compare.expected_run={root / 'expected'}",
            domain=MUD_LAYOUT))
    for name, result in runs.items():
        result["dir"] = root / name
    runs["random"] = random_policy_metrics()
    return runs


def random_policy_metrics() -> dict[str, float]:
    """Uniform random actions on the mud layout: the floor every learned policy must clear."""
    torch.manual_seed(0)
    env = make_navigation(MUD_LAYOUT, batch_size=64, seed=1)
    return episode_metrics(run_episodes(env, None, MUD_LAYOUT["horizon"]))


def test_sac_learns_to_reach_the_goal_far_above_random(mud_runs) -> None:
    """SAC at 2,000 frames reaches the goal; random actions never do.

    Measured here: success 1.0 in about 4 steps and return 132 at seeds 0, 1 and 2, against
    random's -10 (success 0)."""
    sac, rnd = mud_runs["sac"], mud_runs["random"]
    assert json.loads((mud_runs["sac"]["dir"] / "eval.json").read_text())["success_rate"] == sac["success_rate"]
    assert rnd["success_rate"] < 0.1 and sac["success_rate"] >= 0.9, (rnd, sac["success_rate"])
    assert sac["return_mean"] > rnd["return_mean"] + 100


def paths_of(run: dict, name: str = "eval_trajectories.pt") -> list[torch.Tensor]:
    """The evaluation paths a finished run saved (``expected_trajectories.pt``: in her world)."""
    return episode_paths(load_trajectories(Path(run["dir"]) / name))


def test_oracle_eps_beats_random_and_bends_from_sacs_path_toward_hers(mud_runs) -> None:
    """At lambda 5, oracle EPS still reaches the goal, and its paths lie nearer her expected
    policy's paths than SAC's do (path distance, not return, is the measure).

    Measured here at seeds 0 / 1 / 2: success 1.0, return 131-133 (random -10); path distance
    to her paths 0.60 / 0.42 / 0.43 against SAC's 0.79 / 0.60 / 0.62 (ratios 0.69-0.76);
    explicability 135 / 140 / 119 against SAC's 114 (hers 142-149). At 1,200 frames one of the
    three policies missed its road at seeds 1 and 2."""
    eps, sac, rnd = mud_runs["eps"], mud_runs["sac"], mud_runs["random"]
    assert eps["oracle"] is True and eps["lam"] == ORACLE_LAM
    assert eps["return_mean"] > rnd["return_mean"] + 100 and eps["success_rate"] >= 0.9, eps
    hers = paths_of(mud_runs["expected"], "expected_trajectories.pt")
    sac_to_hers = path_distance(paths_of(sac), hers)
    assert eps["path_distance_to_expected"] == pytest.approx(path_distance(paths_of(eps), hers))
    distance = eps["path_distance_to_expected"]
    assert distance < 0.85 * sac_to_hers, (distance, sac_to_hers)
    assert eps["explicability"] > sac["explicability"]  # and she finds it more expected
