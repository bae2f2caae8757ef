"""Queries from the replay buffer, the selectors, the reshaped reward, and policy shaping."""

from __future__ import annotations

import math
import warnings

import pytest
import torch
from helpers import filled_buffer
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type

from eps_torchrl.envs import make_navigation
from eps_torchrl.modules import (
    PolicyShaping,
    make_sac_actor,
    product_of_categoricals,
    product_of_gaussians,
)
from eps_torchrl.preferences import (
    DisagreementSelector,
    EntropySelector,
    UniformSelector,
    recent_segment_buffer,
    sample_pairs,
    segment_buffer,
)
from eps_torchrl.transforms import AffineRewardNormalizer, ReshapedReward, as_surrogate
from eps_torchrl.transforms.reshaped_reward import SURROGATE


def test_pairs_are_contiguous_slices_of_single_trajectories() -> None:
    torch.manual_seed(0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # sampling pairs warns of nothing (it once did on every call)
        pairs = sample_pairs(segment_buffer(filled_buffer(), 6), 50)
    assert pairs.shape == torch.Size([50, 2, 6])
    ids = pairs["collector", "traj_ids"]
    assert (ids == ids[..., :1]).all()
    assert torch.equal(pairs["next", "observation"][..., :-1, :], pairs["observation"][..., 1:, :])
    with pytest.raises(ValueError, match="segment_length=0 must be >= 1"):
        segment_buffer(filled_buffer(400), 0)


def test_recent_segments_come_from_the_last_frames_only() -> None:
    torch.manual_seed(0)
    env = make_navigation("d1", batch_size=8, seed=0, exploring_starts=0.5)
    recent = recent_segment_buffer(800, 6)
    collector = Collector(env, None, frames_per_batch=400, total_frames=2000, init_random_frames=2000)
    batches = list(collector)
    collector.shutdown()
    for batch in batches:
        recent.extend(batch)
    pairs = sample_pairs(recent, 50)
    ids = pairs["collector", "traj_ids"]
    assert (ids == ids[..., :1]).all()  # still inside single trajectories
    last_two = torch.cat([b["collector", "traj_ids"].reshape(-1) for b in batches[-2:]]).unique()
    assert torch.isin(ids.unique(), last_two).all()
    assert not torch.isin(batches[0]["collector", "traj_ids"].unique(), ids.unique()).all()
    with pytest.raises(ValueError, match="frames=0 must be >= 1"):
        recent_segment_buffer(0, 6)


def test_selectors_pick_what_they_promise() -> None:
    candidates = TensorDict({}, batch_size=[4, 2, 3])
    chosen = UniformSelector(seed=0)(candidates, 3)
    assert chosen.unique().numel() == 3
    members = torch.tensor([[5.0, 5.0], [-4.0, 4.0], [0.1, 0.1], [3.0, -3.0]])  # [M, E] logits
    assert set(DisagreementSelector(lambda c: members)(candidates, 2).tolist()) == {1, 3}
    mean_uncertain = torch.tensor([[5.0], [0.05], [-6.0], [2.0]])
    assert EntropySelector(lambda c: mean_uncertain)(candidates, 1).tolist() == [1]
    with pytest.raises(ValueError, match="at least 2 members"):
        DisagreementSelector(lambda c: mean_uncertain)(candidates, 1)


def fn_of(scale: float, shift: float):
    return lambda obs, action: scale * (obs[..., 0] - obs[..., 1]) + shift


def surrogate_of(scale: float, shift: float):
    """A surrogate ``u = scale * (x - y) + shift`` as the TensorDictModule ReshapedReward takes."""
    return as_surrogate(fn_of(scale, shift))


def test_reshaped_reward_is_made_at_sample_time_from_u_stored_on_insert() -> None:
    shaping = ReshapedReward(surrogate_of(1.0, 0.0), lam=2.0)
    buffer = filled_buffer(transform=shaping)
    raw = buffer.storage[: len(buffer)].reshape(-1)
    # Each transition's u was stored when it entered the buffer; the task reward is untouched.
    stored = raw[SURROGATE]
    assert torch.equal(stored, fn_of(1.0, 0.0)(raw["observation"], raw["action"]))
    assert "task_reward" not in buffer.storage[: len(buffer)]["next"].keys()
    shaping.refit(raw)
    torch.manual_seed(1)
    sample = buffer.sample()
    u = shaping.normalizer(fn_of(1.0, 0.0)(sample["observation"], sample["action"]))
    assert torch.allclose(sample["next", "reward"],
                          sample["next", "task_reward"] + 2.0 * u.unsqueeze(-1), atol=1e-5)
    # Swap the surrogate: the stored u is refreshed, and the next sample uses it (no stale rewards).
    shaping.surrogate = surrogate_of(-1.0, 0.0)
    torch.manual_seed(1)
    assert torch.equal(buffer.sample()["next", "reward"], sample["next", "reward"])  # not refreshed yet
    shaping.refresh(buffer.storage)
    shaping.refit(buffer.storage[: len(buffer)].reshape(-1))
    torch.manual_seed(1)
    again = buffer.sample()
    u = shaping.normalizer(fn_of(-1.0, 0.0)(again["observation"], again["action"]))
    assert torch.allclose(again["next", "reward"], again["next", "task_reward"] + 2.0 * u.unsqueeze(-1),
                          atol=1e-5)
    assert not torch.allclose(again["next", "reward"], sample["next", "reward"])
    # A shaped sample's ("next", "reward") is r~: refitting on it would take r~ for r_A.
    with pytest.raises(ValueError, match=r"refit got a shaped sample .* allowed: a raw sample"):
        shaping.refit(again)
    # New transitions get the new u on insert; a surrogate is called once per transition, not per sample.
    calls = []

    def counted(obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        calls.append(obs.shape[:-1].numel())
        return fn_of(-1.0, 0.0)(obs, act)

    shaping.surrogate = as_surrogate(counted)
    for _ in range(5):
        buffer.sample()
    assert calls == []


def test_refresh_rewrites_the_stored_u_of_a_full_buffer_that_has_wrapped() -> None:
    shaping = ReshapedReward(surrogate_of(1.0, 0.0), lam=1.0)
    env = make_navigation("d1", batch_size=8, seed=0, exploring_starts=0.5)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(800, ndim=2), batch_size=64,
                                    transform=shaping, prefetch=None)
    collector = Collector(env, None, frames_per_batch=400, total_frames=2000, init_random_frames=2000)
    for batch in collector:
        buffer.extend(batch)  # 2,000 transitions into room for 800: the storage wraps
    collector.shutdown()
    assert len(buffer) == 800
    shaping.surrogate = surrogate_of(-3.0, 5.0)
    shaping.refresh(buffer.storage)
    data = buffer.storage[: buffer.storage.shape[0]].reshape(-1)
    assert data.shape[0] == 800
    torch.testing.assert_close(data[SURROGATE], fn_of(-3.0, 5.0)(data["observation"], data["action"]))


def test_affine_normalisation_keeps_lambda_meaning_across_refits() -> None:
    raw = filled_buffer(800).storage[:100].reshape(-1)
    a = ReshapedReward(surrogate_of(1.0, 0.0), lam=1.0, normalizer=AffineRewardNormalizer("affine"))
    b = ReshapedReward(surrogate_of(7.0, -30.0), lam=1.0,  # an affine change of u
                       normalizer=AffineRewardNormalizer("affine"))
    a.refit(raw)
    b.refit(raw)
    assert torch.allclose(a.shaped_reward(raw), b.shaped_reward(raw), atol=1e-4)
    keep = ~raw["next", "terminated"].squeeze(-1)  # the statistics' steps (the default)
    assert 0 < int(keep.sum()) < keep.numel()  # random D1 actions end some episodes
    u = a.normalizer(fn_of(1.0, 0.0)(raw["observation"], raw["action"]))[keep]
    task = raw["next", "reward"].squeeze(-1)[keep]
    assert u.mean().item() == pytest.approx(task.mean().item(), abs=1e-3)
    assert u.std().item() == pytest.approx(task.std().item(), rel=1e-3)


def test_center_normalisation_has_zero_mean_whatever_the_task_reward() -> None:
    """``center``: ``u_norm`` averages 0 over the sample's non-terminal steps (not ``r_A``'s mean), keeps the
    learned scale, and a refit that moves ``u`` by a constant leaves ``r~`` unchanged."""
    raw = filled_buffer(800).storage[:100].reshape(-1)
    raw["next", "reward"] += 5.0  # an agent that makes progress: mean r_A well above 0
    a = ReshapedReward(surrogate_of(3.0, 0.0), lam=2.0, normalizer=AffineRewardNormalizer("center"))
    b = ReshapedReward(surrogate_of(3.0, 40.0), lam=2.0, normalizer=AffineRewardNormalizer("center"))
    a.refit(raw)
    b.refit(raw)
    assert torch.allclose(a.shaped_reward(raw), b.shaped_reward(raw), atol=1e-4)
    raw_u = fn_of(3.0, 0.0)(raw["observation"], raw["action"])
    u = a.normalizer(raw_u)
    assert u[~raw["next", "terminated"].squeeze(-1)].mean().item() == pytest.approx(0.0, abs=1e-4)
    assert raw["next", "reward"].mean().item() > 3.0  # so "shift" would have moved it there
    assert u.std().item() == pytest.approx(raw_u.std().item(), rel=1e-4)


def test_shift_normalisation_keeps_the_learned_scale_and_absorbs_constants() -> None:
    """The default: a refit that only moves ``u`` by a constant leaves ``r~`` unchanged, the
    mean matches ``r_A``'s, and the scale the preference model learned is kept."""
    raw = filled_buffer(800).storage[:100].reshape(-1)
    a = ReshapedReward(surrogate_of(3.0, 0.0), lam=1.0)
    b = ReshapedReward(surrogate_of(3.0, -30.0), lam=1.0)
    a.refit(raw)
    b.refit(raw)
    assert a.normalizer.spread == "shift"
    assert torch.allclose(a.shaped_reward(raw), b.shaped_reward(raw), atol=1e-4)
    raw_u = fn_of(3.0, 0.0)(raw["observation"], raw["action"])
    u = a.normalizer(raw_u)
    keep = ~raw["next", "terminated"].squeeze(-1)
    task = raw["next", "reward"].squeeze(-1)
    assert u[keep].mean().item() == pytest.approx(task[keep].mean().item(), abs=1e-3)
    assert u.std().item() == pytest.approx(raw_u.std().item(), rel=1e-4)
    allowed = "\\['shift', 'affine', 'center'\\]"
    with pytest.raises(ValueError, match=f"spread='std' is not allowed; allowed: {allowed}"):
        AffineRewardNormalizer("std")


def test_normaliser_statistics_skip_the_terminal_steps_a_saturated_surrogate_misses() -> None:
    """Labels saturate on the goal, so ``u^_H`` lacks its +100. Over all steps the mean match
    pays every other step the goal's share of the buffer (``p_goal * 100``); over the
    non-terminal steps (the default) it does not."""
    raw = filled_buffer(800).storage[:100].reshape(-1)
    terminal = torch.zeros(raw.shape[0], 1, dtype=torch.bool)
    terminal[::20] = True  # one step in 20 enters the goal
    raw["next", "terminated"] = terminal
    raw["next", "reward"] = torch.where(terminal, torch.tensor(100.0), torch.tensor(-1.0))
    surrogate = as_surrogate(lambda obs, action: -torch.ones(obs.shape[:-1]))  # u = r_A off the goal
    default = ReshapedReward(surrogate, lam=1.0)
    everywhere = ReshapedReward(surrogate, lam=1.0, normalizer=AffineRewardNormalizer("shift", "all"))
    default.refit(raw)
    everywhere.refit(raw)
    keep = ~terminal.squeeze(-1)
    u_default = default.normalizer(surrogate(raw["observation"], raw["action"]))
    u_all = everywhere.normalizer(surrogate(raw["observation"], raw["action"]))
    assert default.normalizer.steps == "nonterminal"
    torch.testing.assert_close(u_default[keep], torch.full_like(u_default[keep], -1.0))  # exact: u = r_A
    share = raw["next", "reward"].mean().item() + 1.0  # 101 / 20
    torch.testing.assert_close(u_all[keep], torch.full_like(u_all[keep], -1.0 + share))
    assert -1.0 + share > 0  # standing still would pay
    # A sample without the terminated key (or with only terminal steps) uses every step.
    bare = raw.exclude(("next", "terminated"))
    default.refit(bare)
    torch.testing.assert_close(default.normalizer(surrogate(raw["observation"], raw["action"])), u_all)
    only_terminal = raw.clone()
    only_terminal["next", "terminated"] = torch.ones_like(terminal)
    default.refit(only_terminal)
    torch.testing.assert_close(default.normalizer(surrogate(raw["observation"], raw["action"])), u_all)
    with pytest.raises(ValueError, match="steps='first' is not allowed; allowed: \\['nonterminal', 'all'\\]"):
        AffineRewardNormalizer("shift", "first")


def test_task_reward_bound_caps_u_at_r_a_so_a_wall_or_a_loop_earns_no_more_than_under_r_a() -> None:
    """``u_H = R_H - KL <= r_A`` when ``R_H = r_A``: under the bound every step's ``r~`` is at
    most ``(1 + lambda) r_A``. A surrogate too high at one place (a wall the agent could push
    into) pays a standing step there without the bound, not with it; below ``r_A`` the bound
    changes nothing."""
    raw = filled_buffer(800).storage[:100].reshape(-1)
    raw["next", "reward"] = torch.full_like(raw["next", "reward"], -1.0)  # a standing step's r_A
    raw["next", "terminated"] = torch.zeros_like(raw["next", "terminated"])  # steps that go on
    wall = raw["observation"][:, 0] > 3.5  # where the learned u is wrong
    surrogate = as_surrogate(lambda obs, act: torch.where(obs[..., 0] > 3.5, 4.0, -3.0))
    free = ReshapedReward(surrogate, lam=3.0)
    bounded = ReshapedReward(surrogate, lam=3.0, bound="task_reward")
    for shaping in (free, bounded):
        shaping.refit(raw)
    task = raw["next", "reward"]
    assert (free.shaped_reward(raw)[wall] > 0).all()  # standing at the wall pays
    torch.testing.assert_close(bounded.shaped_reward(raw)[wall], (1 + 3.0) * task[wall])
    torch.testing.assert_close(bounded.shaped_reward(raw)[~wall], free.shaped_reward(raw)[~wall])
    assert (bounded.shaped_reward(raw) <= (1 + 3.0) * task + 1e-6).all()
    with pytest.raises(ValueError, match="bound='r_h' is not allowed; allowed: \\['none', 'task_reward'\\]"):
        ReshapedReward(surrogate, lam=1.0, bound="r_h")
    with pytest.raises(ValueError, match="bound='task_reward' is not allowed with task_weight=0"):
        ReshapedReward(surrogate, lam=1.0, task_weight=0.0, bound="task_reward")


def test_the_bound_leaves_episode_ending_steps_uncapped_unless_told() -> None:
    """Saturated labels learn the pit as "low enough" (u far above its r_A of -100) and the
    goal as "high enough" (far below +100): capping them would cost the pit (1 + lambda) * 100
    and leave the goal's pay as it is. By default the bound caps the steps that go on only."""
    raw = filled_buffer(800).storage[:100].reshape(-1)
    n = raw.shape[0]
    pit, goal = torch.zeros(n, dtype=torch.bool), torch.zeros(n, dtype=torch.bool)
    pit[::20], goal[10::20] = True, True
    raw["next", "terminated"] = (pit | goal).unsqueeze(-1)
    raw["next", "reward"] = torch.where(pit, -100.0, torch.where(goal, 100.0, -1.0)).unsqueeze(-1)
    surrogate = as_surrogate(lambda obs, act: torch.where(obs[..., 0] > 3.5, 4.0, -3.0))
    free = ReshapedReward(surrogate, lam=2.0)
    default = ReshapedReward(surrogate, lam=2.0, bound="task_reward")
    every = ReshapedReward(surrogate, lam=2.0, bound="task_reward", bound_steps="all")
    for shaping in (free, default, every):
        shaping.refit(raw)
    assert default.bound_steps == "nonterminal"
    task = raw["next", "reward"].squeeze(-1)
    u = free.normalizer(surrogate(raw["observation"], raw["action"]))
    on = ~(pit | goal)
    assert (u[on] > task[on]).any()  # the cap binds on some steps that go on
    for shaping in (default, every):
        torch.testing.assert_close(shaping.shaped_reward(raw).squeeze(-1)[on],
                                   task[on] + 2.0 * torch.minimum(u[on], task[on]))
        torch.testing.assert_close(shaping.shaped_reward(raw)[goal], free.shaped_reward(raw)[goal])
    torch.testing.assert_close(default.shaped_reward(raw)[pit], free.shaped_reward(raw)[pit])
    torch.testing.assert_close(every.shaped_reward(raw)[pit], torch.full_like(task[pit], -300.0).unsqueeze(-1))
    allowed = "allowed: \\['nonterminal', 'all'\\]"
    with pytest.raises(ValueError, match=f"bound_steps='first' is not allowed; {allowed}"):
        ReshapedReward(surrogate, lam=1.0, bound="task_reward", bound_steps="first")


def test_negative_lambda_is_refused() -> None:
    with pytest.raises(ValueError, match="lam=-0.5 is not allowed; allowed: lambda >= 0"):
        ReshapedReward(surrogate_of(1.0, 0.0), lam=-0.5)


def test_products_of_distributions() -> None:
    loc, scale = product_of_gaussians(torch.tensor([0.0]), torch.tensor([1.0]),
                                      torch.tensor([3.0]), torch.tensor([2.0]))
    assert loc.item() == pytest.approx(0.6) and scale.item() == pytest.approx(math.sqrt(0.8))
    logp = product_of_categoricals(torch.tensor([0.0, 0.0, math.log(3)]),
                                   torch.tensor([math.log(2), 0.0, 0.0]))
    assert torch.allclose(logp.exp(), torch.tensor([2.0, 1.0, 3.0]) / 6)


def test_policy_shaping_of_two_equal_actors_keeps_the_mode_and_narrows() -> None:
    env = make_navigation("d1", batch_size=5)
    spec = env.action_spec_unbatched
    actor = make_sac_actor(2, spec, (32, 32), obs_range=(-1.0, 1.0))
    shaped = PolicyShaping(actor, actor, spec)
    td = env.reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        single, both = actor(td.clone()), shaped(td.clone())
    assert torch.allclose(both["loc"], single["loc"], atol=1e-6)
    assert torch.allclose(both["scale"], single["scale"] / math.sqrt(2), atol=1e-6)
    assert torch.allclose(both["action"], single["action"], atol=1e-6)
    assert env.rollout(4, shaped).shape == torch.Size([5, 4])


def test_pessimistic_ensemble_reward_subtracts_the_members_spread() -> None:
    from eps_torchrl.modules import SurrogateReward
    from eps_torchrl.transforms import ensemble_mean

    torch.manual_seed(0)
    reward = SurrogateReward(2, 2, members=3, obs_range=(0.0, 7.0))
    obs, act = torch.rand(16, 2) * 7, torch.rand(16, 2) * 2 - 1
    members = reward.predict(obs, act)[0]
    torch.testing.assert_close(ensemble_mean(reward)(obs, act), members.mean(-1))
    torch.testing.assert_close(ensemble_mean(reward, pessimism=2.0)(obs, act),
                               members.mean(-1) - 2.0 * members.std(-1))
    with pytest.raises(ValueError, match="pessimism=-1"):
        ensemble_mean(reward, pessimism=-1)
