"""Every gymnasium id the package registers: gymnasium's env checker passes on it, and a drive that
never ends early is truncated exactly at the horizon of its layout or scenario."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import eps_torchrl  # noqa: F401  (registers the gym ids)

PREFIX = "eps_torchrl/"
IDS = sorted(env_id for env_id in gym.registry if env_id.startswith(PREFIX))
SLOWER = 4  # the driving meta-action that brakes
# highway-env's Kinematics space is Box(-inf, inf) although its normalised observation is clipped to
# [-1, 1]; the package keeps the stock space, so these two warnings are expected of the driving ids.
UNBOUNDED_BOX = ("A Box observation space minimum value is -infinity",
                 "A Box observation space maximum value is infinity")


def is_driving(env_id: str) -> bool:
    entry = gym.spec(env_id).entry_point
    return isinstance(entry, str) and entry.startswith("eps_torchrl.envs.highway")


def make(env_id: str) -> gym.Env:
    if is_driving(env_id):
        pytest.importorskip("highway_env")
    return gym.make(env_id)


def horizon_of(env: gym.Env) -> int:
    """Decisions in one episode: the navigation layout's ``horizon``, or the scenario's duration x frequency."""
    inner = env.unwrapped
    if hasattr(inner, "layout"):
        return int(inner.layout.horizon)
    return int(round(inner.config["duration"] * inner.config["policy_frequency"]))


def never_ending_action(env_id: str, env: gym.Env) -> np.ndarray | int:
    """Navigation: speed -1 (decoded to 0) stands at the start; driving: braking from the first decision."""
    # Standing, only the 0.05 noise a step moves the agent; braking early, the ego never reaches the lead car.
    return SLOWER if is_driving(env_id) else np.array([-1.0, 0.0], dtype=np.float32)


def test_the_package_registers_the_ids_register_gym_envs_documents() -> None:
    """``register_gym_envs`` names NavD1..NavD4 and the dry and sleet driving scenarios."""
    assert set(IDS) == {*(f"{PREFIX}NavD{n}-v0" for n in (1, 2, 3, 4)),
                        f"{PREFIX}BrakingHighway-v0", f"{PREFIX}BrakingHighwaySleet-v0"}


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_env_checker_passes_without_warnings(env_id: str, tmp_path, monkeypatch) -> None:
    """check_env on the raw env (as gymnasium advises); any warning it raises fails, but the two known ones."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # its render check opens render_mode="human" headless
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    env = make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    allowed = UNBOUNDED_BOX if is_driving(env_id) else ()
    problems = [f"{w.category.__name__}: {w.message}" for w in caught
                if not any(known in str(w.message) for known in allowed)]
    assert not problems, problems
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_an_episode_is_truncated_exactly_at_its_horizon(env_id: str) -> None:
    """A fixed action that never terminates: ``truncated`` stays false before the horizon and is true on it."""
    env = make(env_id)
    horizon = horizon_of(env)
    assert horizon > 1
    obs, _ = env.reset(seed=0)
    action = never_ending_action(env_id, env)
    for step in range(1, horizon + 1):
        obs, reward, terminated, truncated, _ = env.step(action)
        assert env.observation_space.contains(obs), (step, obs)
        assert np.isfinite(reward)
        assert not terminated, f"{env_id} ended at step {step} of {horizon}: pick an action that never ends it"
        assert truncated == (step == horizon), (step, horizon)
    env.close()
