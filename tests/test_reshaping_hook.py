"""The reshaped reward through the preference learner: after each query / refit round of learned EPS,
every stored ``u`` is the current ``u^_H``, the normaliser is refit on it, and a buffer sample's
reward is ``r_A + lam * u_norm`` (capped at ``r_A`` on non-terminal steps) from the current model."""

from __future__ import annotations

import math

import pytest
import torch
from helpers import REPO, PreferenceParts, preference_parts
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase

from eps_torchrl.envs import make_navigation
from eps_torchrl.envs.layout import Layout
from eps_torchrl.training.config import register_schema, resolved_bound
from eps_torchrl.transforms.reshaped_reward import SURROGATE

# TINY_EPS: the EPS recipe's tiny budget, copied from tests/test_eps_recipe.py's TINY until it moves
# to shared fixtures.
TINY_EPS = ["frames=600", "collect.frames_per_batch=100", "collect.num_envs=4",
            "collect.init_random_frames=200", "sac.hidden=[32,32]", "sac.batch_size=32",
            "sac.buffer_size=2000", "eval.episodes=8", "eval.every=200", "checkpoint_every=200",
            "preferences.start_after=200", "preferences.query_every=200", "preferences.queries=40",
            "preferences.pairs_per_query=20", "preferences.candidates=40", "preferences.segment_length=5",
            "preferences.dynamics_steps=5", "preferences.reward_epochs=2", "logger=none"]
LAM, ENVS, MEMBERS = 2.0, 4, 3
# The same u^_H on the same inputs, computed by refresh over the storage's flat rows and here over
# [time, env]: bit for bit on the AMD EPYC here (u up to 0.66 in size), but BLAS may block another
# number of rows differently in the last bit (CONTRIBUTING.md), so 1e-6 relative and absolute. A
# stale u (refresh skipped) is off by up to 0.33 here, a round's refit moves u by 1.5e-3 to 0.33.
U_TOL = {"rtol": 1e-6, "atol": 1e-6}
# Rewards r_A + lam * u_norm, r_A up to 104 in size (a float32 step there is 7.6e-6): measured bit
# for bit; lam times the u tolerance plus rounding of the sum.
REWARD_TOL = {"rtol": 1e-6, "atol": 1e-5}
# Pit (3.5, 4.5); the goal by the east column, around the pit; two random walkers.
HEADINGS_TO = torch.tensor([[3.5, 4.5], [5.5, 5.5], [0.0, 0.0], [0.0, 0.0]])
STEERED = torch.tensor([True, True, False, False])


def eps_config(run_dir, *overrides: str) -> DictConfig:
    """The tiny learned-EPS config (``configs/eps_sac.yaml``), lambda 2, a 3-member ``u^_H``."""
    register_schema()
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        return compose("eps_sac", overrides=[*TINY_EPS, f"run_dir={run_dir}", f"lam={LAM}",
                                             f"preferences.members={MEMBERS}", *overrides])


class Collector:
    """Seeded D1 steps of 4 envs, continued across calls as the recipe's collector does (an
    episode that ends is reset by the env): two head for the pit and the goal, two walk at random."""

    def __init__(self, layout: Layout, seed: int = 0) -> None:
        self.env = make_navigation(layout, batch_size=ENVS, seed=seed)
        self.generator = torch.Generator().manual_seed(seed)
        self.td = self.env.reset()

    def policy(self, td: TensorDictBase) -> TensorDictBase:
        obs, g = td["observation"], self.generator
        target = HEADINGS_TO.clone()
        target[1] = torch.where(obs[1, 0] < 5.0, torch.tensor([5.5, 2.5]), target[1])  # east first
        d = target - obs
        heading = torch.atan2(d[:, 1], d[:, 0]) / math.pi + 0.2 * torch.randn(ENVS, generator=g)
        steer = torch.stack([torch.full((ENVS,), 0.6), heading], -1)
        walk = 2 * torch.rand(ENVS, 2, generator=g) - 1
        action = torch.where(STEERED.unsqueeze(-1), steer, walk)
        return td.set("action", action.clamp(-1.0, 1.0))

    def collect(self, steps: int) -> TensorDict:
        """The next ``steps`` transitions, ``[env, time]`` as a TorchRL collector gives them."""
        out = []
        for _ in range(steps):
            full, self.td = self.env.step_and_maybe_reset(self.policy(self.td))
            out.append(full)
        return torch.stack(out, dim=-1)


def stored(parts: PreferenceParts) -> TensorDict:
    """Everything in the shaping buffer's storage, untransformed, ``[time, env]``."""
    storage = parts.buffer.storage
    return storage[: storage.shape[0]]


@torch.no_grad()
def current_u(parts: PreferenceParts, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """``u^_H(s, a)`` now: the mean of the reward ensemble's members (pessimism 0)."""
    members = parts.learner.model.reward.predict(obs, action)[0]
    assert members.shape[-1] == MEMBERS
    return members.mean(-1)


def assert_round_is_current(parts: PreferenceParts, refits: list[TensorDict]) -> torch.Tensor:
    """Checks (1) stored u, (2) normaliser and (3) sampled rewards against the current ``u^_H``;
    returns the stored u."""
    data = stored(parts)
    u = current_u(parts, data["observation"], data["action"])
    torch.testing.assert_close(data[SURROGATE], u, **U_TOL, msg=lambda m: f"stale stored u: {m}")
    norm = parts.shaping.normalizer
    # the normaliser was refit after the refresh: on the sample it refit on, its means are the current u^_H's
    fit = refits[-1]
    keep = ~fit["next", "terminated"].reshape(-1)
    assert keep.any() and not keep.all()
    fit_u = current_u(parts, fit["observation"], fit["action"])
    torch.testing.assert_close(norm.u_mean, fit_u[keep].mean(), **U_TOL, msg=lambda m: f"u_mean: {m}")
    torch.testing.assert_close(norm.r_mean, fit["next", "reward"].reshape(-1)[keep].mean(), **U_TOL,
                               msg=lambda m: f"r_mean: {m}")
    assert norm.u_std == 1.0 and norm.r_std == 1.0  # the default "shift" keeps u's scale
    # a sample's reward: r_A + lam * u_norm, u_norm capped at r_A on non-terminal steps
    torch.manual_seed(1)
    sample = parts.buffer.sample(512)
    index = sample["index"]
    at = data[index[:, 0], index[:, 1]]
    task = at["next", "reward"].reshape(-1)
    assert torch.equal(sample["next", "task_reward"].reshape(-1), task)
    u_norm = (current_u(parts, at["observation"], at["action"]) - norm.u_mean) / norm.u_std * norm.r_std \
        + norm.r_mean
    terminal = at["next", "terminated"].reshape(-1)
    capped = torch.where(terminal, u_norm, torch.minimum(u_norm, task))
    torch.testing.assert_close(sample["next", "reward"].reshape(-1), task + LAM * capped, **REWARD_TOL,
                               msg=lambda m: f"sampled reward: {m}")
    # not vacuous: terminal and non-terminal steps sampled; the cap binds on some non-terminal steps, not all
    assert terminal.any() and (~terminal).any()
    assert (u_norm[~terminal] > task[~terminal]).any() and (u_norm[~terminal] < task[~terminal]).any()
    return data[SURROGATE].clone()


def test_two_refit_rounds_leave_no_stale_u_and_shape_with_the_current_model(
        monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    """After each of two query/refit rounds, stored u, normaliser and sampled rewards follow the new u^_H."""
    cfg = eps_config(tmp_path)
    assert resolved_bound(cfg) == "task_reward" and not cfg.oracle  # preferences.bound=auto, learned EPS
    assert cfg.preferences.pessimism == 0 and cfg.preferences.normalizer == "shift"  # u = the ensemble mean
    parts = preference_parts(cfg)  # seeds torch with cfg.seed = 0 before building
    layout = parts.domain.layout
    schedule, hook = parts.learner.schedule, parts.learner
    assert parts.shaping.lam == LAM and parts.shaping.bound_steps == "nonterminal"
    refits: list[TensorDict] = []
    refit = parts.shaping.refit

    def spy(sample: TensorDictBase) -> None:
        refits.append(sample.clone())
        refit(sample)

    monkeypatch.setattr(parts.shaping, "refit", spy)
    collector = Collector(layout, seed=0)
    batches = [collector.collect(40)]
    parts.buffer.extend(batches[-1])  # [env, time] -> the storage's [time, env] (TorchRL's dim_extend)
    data = stored(parts)
    assert tuple(data.shape) == (40, ENVS)
    torch.testing.assert_close(data[SURROGATE], current_u(parts, data["observation"], data["action"]),
                               **U_TOL)  # u stored on insert, from the untrained u^_H

    hook.step(batches[-1], schedule.start_after)  # round 1: query, fit u^_H, refresh, refit
    assert len(refits) == 1 and len(hook.dataset) == schedule.pairs_per_query
    first = assert_round_is_current(parts, refits)

    batches.append(collector.collect(20))
    parts.buffer.extend(batches[-1])
    hook.step(batches[-1], schedule.start_after + schedule.query_every // 2)  # T^_A only
    assert len(refits) == 1 and len(hook.dataset) == schedule.pairs_per_query
    batches.append(collector.collect(20))
    parts.buffer.extend(batches[-1])
    hook.step(batches[-1], schedule.start_after + schedule.query_every)  # round 2
    assert len(refits) == 2 and len(hook.dataset) == 2 * schedule.pairs_per_query
    second = assert_round_is_current(parts, refits)

    data = stored(parts)
    assert tuple(data.shape) == (80, ENVS)
    task = torch.cat([b["next", "reward"].transpose(0, 1) for b in batches])
    assert torch.equal(data["next", "reward"], task)  # r_A as collected: never overwritten by r~
    change = (second[:40] - first).abs()
    assert change.max() > 0.05 and (change > 1e-4).all()  # round 2 moved u^_H everywhere (measured >= 1.5e-3)
