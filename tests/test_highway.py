"""The driving domain: scenario physics, numpy observation, features and rated reward, raters,
the TorchRL env's exact resume, discrete SAC, and the recipes on ``domain=highway``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("highway_env")

from helpers import HIGHWAY_PREFS, TINY_HIGHWAY, load_recipe, recipe_config  # noqa: E402
from highway_env.envs.common.observation import KinematicObservation  # noqa: E402

import eps_torchrl  # noqa: E402,F401  (registers the gym ids)
from eps_torchrl.envs.highway import (  # noqa: E402
    DEFAULT_RATINGS,
    FEATURES,
    FrictionVehicle,
    RatedReward,
    make_highway,
)
from eps_torchrl.envs.highway.domain import DrivingDomain  # noqa: E402
from eps_torchrl.envs.highway.torchrl_env import make_driving_env  # noqa: E402
from eps_torchrl.evaluation.driving import test_marks as rater_marks  # noqa: E402  (renamed: not a test)
from eps_torchrl.evaluation.rollouts import episode_metrics, load_trajectories, run_episodes  # noqa: E402
from eps_torchrl.humans.raters import (  # noqa: E402
    RaterPanel,
    RaterProfile,
    SyntheticRater,
    draw_profiles,
    training_and_test_panels,
)
from eps_torchrl.preferences import PreferenceDataset  # noqa: E402
from eps_torchrl.training.config import validate  # noqa: E402
from eps_torchrl.training.sac_update import SACUpdater, make_discrete_sac_loss  # noqa: E402

LEFT, IDLE, RIGHT, FASTER, SLOWER = range(5)


def brake_when_close(env) -> int:
    """A driver who brakes as soon as the front car brakes (what the raters expect)."""
    ego = env.vehicle
    front, _ = env.road.neighbour_vehicles(ego, ego.lane_index)
    return SLOWER if front is not None and (env.lead.braking or ego.lane_distance_to(front) < 10) else IDLE


def drive(env, policy, seed: int) -> tuple[float, dict]:
    env.reset(seed=seed)
    total = 0.0
    while True:
        _, r, terminated, truncated, info = env.step(policy(env))
        total += r
        if terminated or truncated:
            return total, info


def test_numpy_observation_equals_the_stock_kinematics() -> None:
    worst = 0.0
    for road in ("dry", "sleet"):
        for seed in range(3):
            env = make_highway(road, vehicles_count=8)
            obs, _ = env.reset(seed=seed)
            options = {k: v for k, v in env.config["observation"].items() if k != "type"}
            stock = KinematicObservation(env, **options)
            rng = np.random.default_rng(seed)
            for _ in range(30):
                worst = max(worst, float(np.abs(stock.observe() - obs).max()))
                obs, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
                if terminated or truncated:
                    break
    assert worst == 0.0


def test_braking_saves_the_ego_on_a_dry_road_and_not_on_sleet() -> None:
    dry = [drive(make_highway("dry"), brake_when_close, s)[1]["crashed"] for s in range(5)]
    sleet = [drive(make_highway("sleet"), brake_when_close, s)[1]["crashed"] for s in range(5)]
    assert not any(dry) and all(sleet)


def test_dry_speed_is_what_a_dry_road_gives() -> None:
    """On a dry road the rater's expectation is the realised speed; on sleet braking falls short of it."""
    env = make_highway("dry")
    env.reset(seed=0)
    for _ in range(4):
        _, _, _, _, info = env.step(SLOWER)
        assert info["dry_speed"] == pytest.approx(info["speed"], abs=1e-9)
    env = make_highway("sleet")
    env.reset(seed=0)
    _, _, _, _, info = env.step(SLOWER)
    assert info["speed"] > info["dry_speed"] + 1.0  # braking barely bites


def test_features_lie_in_the_unit_range_and_the_reward_is_the_rated_sum() -> None:
    env = make_highway("sleet")
    env.reset(seed=1)
    reward = RatedReward(env.config["ratings"], env.config["collision_cost"])
    rng = np.random.default_rng(1)
    for _ in range(30):
        _, r, terminated, truncated, info = env.step(int(rng.integers(5)))
        phi = info["features"]
        assert phi.shape == (len(FEATURES),) and (phi >= 0).all() and (phi <= 1).all()
        assert r == pytest.approx(float(phi @ reward.weights), abs=1e-5)
        if terminated or truncated:
            break


def test_ratings_become_weights() -> None:
    reward = RatedReward({"speed": 5, "distance": 3, "relative_speed": 1, "lane_keeping": 3, "collision": 5})
    w = dict(zip(FEATURES, reward.weights, strict=True))
    assert w["relative_speed"] == 0.0  # "not important"
    assert w["speed"] == pytest.approx(2 * w["distance"])
    assert w["speed"] + w["distance"] + w["lane_keeping"] == pytest.approx(1.0)
    assert w["collision"] == pytest.approx(-1.0)


@pytest.mark.parametrize("ratings, message", [
    ({**DEFAULT_RATINGS, "comfort": 3}, r"unknown feature\(s\) \['comfort'\]"),
    ({**DEFAULT_RATINGS, "speed": 6}, r"rating speed=6 is outside the 1-5"),
    ({**DEFAULT_RATINGS, "distance": 0}, r"rating distance=0 is outside the 1-5"),
    ({k: v for k, v in DEFAULT_RATINGS.items() if k != "collision"}, r"missing \['collision'\]"),
])
def test_bad_ratings_are_refused(ratings: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        RatedReward(ratings)
    with pytest.raises(ValueError, match=message):
        make_highway("dry", ratings=ratings)


@pytest.mark.parametrize("friction", [0.0, -0.5])
def test_friction_must_be_positive(friction: float) -> None:
    with pytest.raises(ValueError, match=f"friction={friction} must be > 0"):
        make_highway("dry", friction=friction)
    with pytest.raises(ValueError, match=f"friction={friction} must be > 0"):
        FrictionVehicle(None, np.zeros(2), friction=friction)
    with pytest.raises(ValueError, match=f"friction={friction} must be > 0"):
        DrivingDomain.from_dict({"name": "highway", "scenario": {"friction": friction}})


def test_other_bad_scenario_inputs() -> None:
    with pytest.raises(ValueError, match=r"road='ice' is not one of \['dry', 'sleet'\]"):
        make_highway("ice")
    with pytest.raises(ValueError, match="must reach 0 m/s"):
        make_highway("dry", action={"type": "DiscreteMetaAction", "target_speeds": [20, 25, 30]})
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['frictoin'\]"):
        DrivingDomain.from_dict({"scenario": {"frictoin": 0.3}})
    with pytest.raises(ValueError, match="domain.eval_road='wet' is not allowed"):
        DrivingDomain.from_dict({"eval_road": "wet"})


def test_gymnasium_ids_and_seeded_resets() -> None:
    env = gym.make("eps_torchrl/BrakingHighwaySleet-v0")
    assert env.unwrapped.config["friction"] == pytest.approx(0.35)
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert gym.make("eps_torchrl/BrakingHighway-v0").unwrapped.config["friction"] == 1.0


# ---------------------------------------------------------------------- raters
def braking_segment(road: str) -> dict:
    env = make_driving_env(road, seed=0)
    td = env.reset()
    td["action"] = torch.nn.functional.one_hot(torch.tensor([SLOWER]), 5)
    steps = [env.step(td.clone())]
    return torch.stack(steps, -1)  # [1, 1]


def test_a_dry_road_rater_is_surprised_by_sleet_braking_and_an_unbiased_one_is_not() -> None:
    seg = braking_segment("sleet")
    dry = SyntheticRater(RaterProfile("dry", belief="dry"))
    knows = SyntheticRater(RaterProfile("knows", belief="true"))
    assert float(dry.belief_log_prob(seg)) < float(knows.belief_log_prob(seg)) - 1.0
    on_dry = braking_segment("dry")
    assert float(dry.belief_log_prob(on_dry)) == pytest.approx(float(knows.belief_log_prob(on_dry)), abs=1e-5)


def test_panels_are_disjoint_draws_and_answers_keep_who_answered() -> None:
    train, test = training_and_test_panels(4, 3, seed=0)
    assert [p.name for p in train] == ["train0", "train1", "train2", "train3"] and len(test) == 3
    assert train[0].ratings != test[0].ratings or train[0].beta != test[0].beta
    env = make_driving_env("sleet", num_envs=2, seed=0)
    rollout = env.rollout(20, break_when_any_done=False)  # [2, 20]
    pairs = torch.stack([rollout[0, :5], rollout[1, :5]], 0).unsqueeze(0).expand(6, 2, 5).clone()
    answers = RaterPanel(train, seed=1).answer(pairs)
    assert len(answers) == 6 and set(answers.annotators) <= {p.name for p in train}
    assert ("next", "speed") in answers.pairs.keys(include_nested=True)
    marks = RaterPanel(test, seed=2).mark([rollout[0], rollout[1]])
    assert marks.shape == (3, 2) and ((marks >= 1) & (marks <= 10)).all()
    assert torch.equal(marks, marks.round())


def test_a_dataset_with_driving_keys_round_trips(tmp_path: Path) -> None:
    env = make_driving_env("sleet", num_envs=2, seed=0)
    rollout = env.rollout(10, break_when_any_done=False)
    pairs = torch.stack([rollout[0, :5], rollout[1, :5]], 0).unsqueeze(0)
    data = RaterPanel(draw_profiles(2), seed=0).answer(pairs)
    loaded = PreferenceDataset.load(data.save(tmp_path / "p.npz"))
    assert loaded.equals(data) and loaded.extra_keys == data.extra_keys


@pytest.mark.parametrize("bad, message", [
    ({"belief": "wet"}, "belief='wet' is not one of"),
    ({"speed_std": 0.0}, "speed_std=0.0 must be > 0"),
    ({"ratings": {**DEFAULT_RATINGS, "speed": 9}}, "rating speed=9"),
])
def test_bad_rater_profiles_are_refused(bad: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        RaterProfile("x", **bad)


# ---------------------------------------------------------------------- TorchRL
def test_scene_state_restores_a_drive_exactly() -> None:
    env = make_driving_env("sleet", num_envs=2, seed=5)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    actions = [torch.nn.functional.one_hot(torch.randint(5, (2,), generator=gen), 5) for _ in range(12)]
    for a in actions[:6]:
        td["action"] = a
        _, td = env.step_and_maybe_reset(td)
    state, carried = env.rng_state(), td.clone()

    def finish(td):
        obs = []
        for a in actions[6:]:
            td["action"] = a
            out, td = env.step_and_maybe_reset(td)
            obs.append(out["next", "observation"])
        return torch.stack(obs)

    first = finish(td)
    env.set_rng_state(state)
    assert torch.equal(first, finish(carried))


def test_discrete_sac_update_and_its_target_entropy() -> None:
    env = make_driving_env("sleet", seed=0)
    loss = make_discrete_sac_loss(25, env.action_spec_unbatched, hidden=(32, 32))
    assert float(loss.target_entropy) == pytest.approx(0.3 * math.log(5))
    batch = env.rollout(40, break_when_any_done=False).reshape(-1)
    metrics = SACUpdater(loss)(batch)
    assert torch.isfinite(metrics).all()
    with pytest.raises(ValueError, match="target_entropy_weight=0.0 must be in"):
        make_discrete_sac_loss(25, env.action_spec_unbatched, target_entropy_weight=0.0)


# ---------------------------------------------------------------------- recipes
def compose_recipe(name: str, run_dir: Path, *overrides: str):
    """A recipe's config at the driving domain's tiny budget (and its query schedule)."""
    return recipe_config(name, run_dir, *TINY_HIGHWAY, *(HIGHWAY_PREFS if name != "sac" else []), *overrides)


def crash_rate(episodes) -> float:
    """The share of saved drives whose last unmasked step crashed."""
    last = episodes["mask"].sum(1) - 1
    return episodes["next", "crashed"][torch.arange(episodes.shape[0]), last].float().mean().item()


def random_drives(env, horizon: int):
    """Seeded uniform random meta-actions on the drives of ``env``: the baseline learning must beat."""
    torch.manual_seed(0)
    return run_episodes(env, None, horizon, deterministic=False)


@pytest.mark.slow  # exact resume is also tested on the navigation recipes
def test_sac_on_highway_resumes_exactly(tmp_path: Path) -> None:
    sac = load_recipe("sac")
    full = sac.train_sac(compose_recipe("sac", tmp_path / "full"))
    half = tmp_path / "half"
    sac.train_sac(compose_recipe("sac", half, "frames=200"))
    resumed = sac.train_sac(compose_recipe("sac", half, f"resume={half / 'checkpoints' / 'last.pt'}"))
    assert resumed["domain"] == "highway" and 0.0 <= resumed["failure_rate"] <= 1.0
    saved = load_trajectories(half / "eval_trajectories.pt")  # the drives eval.json counts
    assert resumed["failure_rate"] == pytest.approx(crash_rate(saved))
    for key in ("frames", "updates", "return_mean", "failure_rate"):
        assert resumed[key] == full[key], key
    assert (tmp_path / "full" / "drive.gif").read_bytes()[:6] in (b"GIF87a", b"GIF89a")


def test_a_clip_reaches_the_wandb_video_panel(tmp_path: Path) -> None:
    from eps_torchrl.evaluation.driving import log_video, save_gif
    from eps_torchrl.training.loggers import make_logger

    frames = [np.full((20, 40, 3), v, dtype=np.uint8) for v in (0, 128, 255)]
    gif = save_gif(frames, tmp_path / "clip.gif")
    assert not log_video(None, "drive", gif)
    logger = make_logger("wandb", tmp_path, exp_name="clip", mode="offline", config={})
    assert log_video(logger, "eval/drive", gif, step=1)
    logger.experiment.finish()
    assert list(tmp_path.rglob("media/videos/eval/*.gif"))


# Learning runs: 3,000 frames (the expected policy crashed in every test drive at 1,000 and in none at
# 3,000), one evaluation and checkpoint, 10 test drives so a rate can fall below random's, one thread
# (32-wide nets: a second thread made an update 20x slower on a busy two-core machine).
LEARN = ["frames=3000", "eval.every=3000", "checkpoint_every=3000", "eval.episodes=10"]


@pytest.mark.slow  # a learning-quality run
def test_the_expected_policy_learns_on_the_dry_road_she_believes(tmp_path: Path) -> None:
    """On the dry road she believes, the policy she expects crashes less often than random driving there."""
    sac = load_recipe("sac")
    cfg = compose_recipe("sac", tmp_path, "world=human", "method=expected", *LEARN)
    result = sac.train_sac(cfg)
    assert result["world"] == "human" and "failure_rate" in result["believed_world"]
    believed = result["believed_world"]
    expected = load_trajectories(tmp_path / "expected_trajectories.pt")
    assert believed["failure_rate"] == pytest.approx(crash_rate(expected))
    domain = validate(cfg)
    dry = domain.make_road_env("dry", num_envs=cfg.eval.episodes, seed=cfg.eval.seed)  # her believed world
    random = episode_metrics(random_drives(dry, domain.horizon), dry.FAILURE_KEY)
    assert believed["episodes"] == random["episodes"] == cfg.eval.episodes
    assert believed["failure_rate"] < random["failure_rate"], (believed, random)


@pytest.mark.slow  # a 3,000-frame run
def test_eps_on_highway_trains_on_the_panels_answers_and_reports_its_drives(tmp_path: Path) -> None:
    """EPS trains on the training panel's answers; eval.json's rates are its saved drives'.

    Not a learning check: at this budget the EPS policy drives as a constant IDLE would (every
    drive crashes), and an untrained policy's marks (3.39) already beat both it (3.09) and random
    driving (2.63); showing learning on the driving domain needs the benchmark's budget."""
    eps = load_recipe("eps_sac")
    cfg = compose_recipe("eps_sac", tmp_path, "lam=2.0", *LEARN)
    result = eps.train_eps(cfg)
    assert json.loads((tmp_path / "eval.json").read_text()) == result
    assert result["queries"] == 30 and result["measured_with"] == "typical"
    assert result["bound"] == "none"  # auto: the raters' R_H is their own rating
    # range only: its 1,000 held-out pairs and their answers are drawn at the end and not saved
    assert 0.0 <= result["preference_accuracy"] <= 1.0 and math.isfinite(result["explicability"])
    data = PreferenceDataset.load(tmp_path / "preferences.npz")
    assert all(name.startswith("train") for name in data.annotators)
    domain = validate(cfg)
    drives = load_trajectories(tmp_path / "eval_trajectories.pt")
    assert result["failure_rate"] == pytest.approx(crash_rate(drives))
    assert math.isfinite(rater_marks(domain, drives, seed=cfg.seed).mean().item())


def test_highway_refuses_what_it_cannot_do(tmp_path: Path) -> None:
    from eps_torchrl.training.config import ConfigError, validate

    with pytest.raises(ConfigError, match="oracle=true is not allowed for domain=highway"):
        validate(compose_recipe("eps_sac", tmp_path, "oracle=true"))
    with pytest.raises(ConfigError, match="human.kind='web' is not allowed for domain=highway"):
        validate(compose_recipe("eps_sac", tmp_path, "human=web"))
    with pytest.raises(ConfigError, match="preferences.bound='task_reward' is not allowed for domain=highway"):
        validate(compose_recipe("eps_sac", tmp_path, "preferences.bound=task_reward"))


def test_a_crash_costs_the_drive_it_cut_short() -> None:
    """Crashing early does not spare a drive its bad steps: the cut-off decisions count as her worst."""
    env = make_driving_env("sleet", seed=0)
    idle = lambda td: td.set("action", torch.nn.functional.one_hot(torch.tensor([IDLE]), 5))
    drive = env.rollout(30, idle)[0]  # idles into the braking lead car; stops at the crash
    assert bool(drive["next", "crashed"][-1]) and drive.shape[0] < 30
    rater = SyntheticRater(RaterProfile("r", mark_noise=0.0))
    lo, hi = rater.mark_anchors()
    assert rater.drive_score(drive) < float(rater.step_scores(drive).sum())
    unpadded = min(max(round(1 + 9 * (float(rater.step_scores(drive).sum()) - lo) / (hi - lo)), 1), 10)
    assert float(rater.mark([drive])[0]) < unpadded  # the padding, not rounding, lowers her mark


def test_the_domain_horizon_matches_the_scenario() -> None:
    for scenario in ({}, {"duration": 10, "policy_frequency": 1}):
        domain = DrivingDomain.from_dict({"scenario": scenario})
        assert domain.horizon == make_driving_env("sleet", **scenario).horizon


def test_tiny_eps_and_expected_sac_run_on_the_driving_domain_end_to_end(tmp_path: Path) -> None:
    """The driving domain through the recipes at the tiny budget (the Domain interface's driving
    side: its env, learners, panel, typical rater, GIF): both finish and write their outputs."""
    from eps_torchrl.envs.highway.torchrl_env import DrivingEnv

    assert DrivingDomain().failure_key == DrivingEnv.FAILURE_KEY  # what the loop counts as a failure
    eps = load_recipe("eps_sac").train_eps(recipe_config("eps_sac", tmp_path / "eps", *TINY_HIGHWAY,
                                                          *HIGHWAY_PREFS))
    assert eps["queries"] == 30 and eps["measured_with"] == "typical" and eps["domain"] == "highway"
    assert eps["failure_rate"] == pytest.approx(crash_rate(load_trajectories(tmp_path / "eps" /
                                                                             "eval_trajectories.pt")))
    assert (tmp_path / "eps" / "drive.gif").is_file() and not (tmp_path / "eps" / "paths.png").exists()
    sac = load_recipe("sac").train_sac(recipe_config("sac", tmp_path / "sac", *TINY_HIGHWAY, "world=human",
                                                      "method=expected"))
    assert sac["believed_world"]["episodes"] == 2 and "explicability" not in sac
    assert (tmp_path / "sac" / "expected_trajectories.pt").is_file()
