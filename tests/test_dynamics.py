"""Dynamics of the navigation domains: walls, pit, goal, terrain, seeding, batching."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.utils import check_env_specs

import eps_torchrl  # noqa: F401  (registers the gymnasium ids)
from eps_torchrl.envs import NavigationWorld, load_layout, make_navigation
from eps_torchrl.envs.layout import GOAL, PIT, WALL
from eps_torchrl.envs.motion import cell_index

NORTH, EAST, SOUTH = 0.5, 0.0, -0.5  # heading action = heading / pi
FULL = 1.0  # speed action for v_max


def act(n: int, speed: float, heading: float) -> torch.Tensor:
    return torch.tensor([[speed, heading]]).expand(n, 2).clone()


def policy_of(fn) -> TensorDictModule:
    """Wraps ``obs -> action`` as a policy module (rollout wraps bare callables otherwise)."""
    return TensorDictModule(fn, in_keys=["observation"], out_keys=["action"])


@pytest.mark.parametrize("domain", ["d1", "d2", "d3", "d4"])
def test_specs_and_walls_never_entered(domain: str) -> None:
    env = make_navigation(domain, batch_size=256, seed=1)
    check_env_specs(env)
    td = env.rollout(200, break_when_any_done=False)  # random actions, auto-resets
    world = env.world
    for key in ("observation", ("next", "observation")):
        assert (world.cell_kind(td[key].reshape(-1, 2)) != WALL).all()


def test_pushing_into_a_wall_holds_the_agent_and_pays_no_progress() -> None:
    world = NavigationWorld(load_layout("d1"))
    pos = torch.tensor([[1.1, 3.5]] * 64)  # hugging the west wall
    out = world.step(pos, act(64, FULL, 1.0), torch.Generator().manual_seed(0))  # heading west
    assert torch.equal(out.next_pos, pos)
    assert torch.allclose(out.reward, torch.full((64,), -1.0))


def test_pit_ends_the_episode_with_its_penalty() -> None:
    env = make_navigation("d1", batch_size=32, seed=0)
    td = env.reset()
    td["observation"] = torch.tensor([[3.5, 3.8]] * 32)  # just below the pit (y >= 4)
    td["action"] = act(32, FULL, NORTH)
    nxt = env.step(td)["next"]
    assert nxt["pit"].all() and nxt["terminated"].all() and nxt["done"].all()
    world = env.world
    progress = 10.0 * (world.goal_distance(td["observation"]) - world.goal_distance(nxt["observation"]))
    assert torch.allclose(nxt["reward"].squeeze(-1), progress - 1.0 - 100.0, atol=1e-4)


def test_goal_ends_the_episode_with_its_reward() -> None:
    env = make_navigation("d1", batch_size=32, seed=0)
    td = env.reset()
    td["observation"] = torch.tensor([[5.5, 4.8]] * 32)  # just below the goal cell (5, 5)
    td["action"] = act(32, FULL, NORTH)
    nxt = env.step(td)["next"]
    assert nxt["success"].all() and nxt["terminated"].all() and not nxt["pit"].any()
    world = env.world
    progress = 10.0 * (world.goal_distance(td["observation"]) - world.goal_distance(nxt["observation"]))
    assert torch.allclose(nxt["reward"].squeeze(-1), progress - 1.0 + 100.0, atol=1e-4)


def test_horizon_truncates() -> None:
    env = make_navigation("d1", batch_size=8, seed=0)
    td = env.rollout(60, policy_of(lambda obs: act(8, -1.0, 0.0)), break_when_any_done=False)
    trunc = td["next", "truncated"].squeeze(-1)
    assert trunc[:, 49].all() and not trunc[:, :49].any()
    assert not td["next", "terminated"].any()


@pytest.mark.parametrize("domain, factor", [("d3", 0.1), ("d4", 0.85)])
def test_terrain_scales_speed_and_sets_noise(domain: str, factor: float) -> None:
    world = NavigationWorld(load_layout(domain))
    sand = torch.tensor([[1.5, 2.5]])  # column 1 is sand
    mean, std = world.motion(sand, act(1, FULL, SOUTH))
    assert torch.allclose(mean - sand, torch.tensor([[0.0, -0.5 * factor]]), atol=1e-6)
    assert torch.allclose(std, torch.full((1, 2), 0.05))
    floor = torch.tensor([[5.5, 2.5]])
    mean, _ = world.motion(floor, act(1, FULL, SOUTH))
    assert torch.allclose(mean - floor, torch.tensor([[0.0, -0.5]]), atol=1e-6)
    # Empirical spread of the sampled moves matches the terrain's noise.
    pos = floor.expand(20000, 2)
    out = world.step(pos, act(20000, FULL, SOUTH), torch.Generator().manual_seed(3))
    assert abs((out.next_pos - pos)[:, 0].std().item() - 0.05) < 0.002


def test_a_seed_replays_exactly_and_seeds_differ() -> None:
    def trajectory(seed: int) -> torch.Tensor:
        env = make_navigation("d2", batch_size=16, seed=seed)
        actions = torch.Generator().manual_seed(7)
        policy = policy_of(lambda obs: 2 * torch.rand(16, 2, generator=actions) - 1)
        return env.rollout(80, policy, break_when_any_done=False)["next", "observation"]

    assert torch.equal(trajectory(5), trajectory(5))
    assert not torch.equal(trajectory(5), trajectory(6))


def test_gym_env_runs_the_same_dynamics_as_the_batched_env() -> None:
    gym_env = gym.make("eps_torchrl/NavD1-v0").unwrapped
    env = make_navigation("d1", batch_size=1, seed=11)
    td = env.reset()
    obs, _ = gym_env.reset(seed=11)
    assert np.allclose(obs, td["observation"][0].numpy())
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-1, 1, size=2).astype(np.float32)
        td["action"] = torch.as_tensor(a).unsqueeze(0)
        td = env.step(td)
        obs, reward, terminated, truncated, _ = gym_env.step(a)
        nxt = td["next"]
        assert np.allclose(obs, nxt["observation"][0].numpy())
        assert reward == pytest.approx(nxt["reward"].item(), abs=1e-5)
        assert terminated == nxt["terminated"].item()
        if terminated or truncated:
            break
        td = td["next"].exclude("reward")


def test_collector_partial_resets_keep_each_env_continuous() -> None:
    env = make_navigation("d1", batch_size=4, seed=0)
    policy = policy_of(lambda obs: torch.tensor([[1.0, 0.25]]).expand(4, 2).clone())
    collector = Collector(env, policy, frames_per_batch=400, total_frames=400,
                          auto_register_policy_transforms=False)
    batch = next(iter(collector))
    collector.shutdown()
    done = batch["next", "done"].squeeze(-1)[:, :-1]
    nxt, obs = batch["next", "observation"][:, :-1], batch["observation"][:, 1:]
    assert done.any() and (~done).any()
    assert torch.equal(nxt[~done], obs[~done])
    # After a done, the next step starts again at the start cell.
    assert ((obs[done] - torch.tensor([1.5, 1.5])).abs() <= 0.1 + 1e-6).all()


@pytest.mark.parametrize("domain,batch,exploring", [("d1", 1, 0.0), ("d2", 7, 0.3), ("d4", 256, 1.0)])
def test_the_fused_step_and_reset_gives_generic_data(domain: str, batch: int, exploring: float) -> None:
    """Batch 1 resets every env at once; larger batches reset some (TorchRL zero-pads the
    keys a reset does not write there, such as a policy's extra outputs; the fused path must too)."""
    fused, generic = (make_navigation(domain, batch_size=batch, seed=4, exploring_starts=exploring)
                      for _ in range(2))
    td_f, td_g = fused.reset(), generic.reset()
    actions = torch.Generator().manual_seed(0)
    resets = 0
    for step in range(300):
        action = 2 * torch.rand(batch, 2, generator=actions) - 1
        for td in (td_f, td_g):
            td["action"], td["loc"] = action.clone(), 3 * action
            td["policy", "memory"] = action.sum(-1, keepdim=True)  # a nested key, as collectors add
        out_f, td_f = fused.step_and_maybe_reset(td_f)
        out_g, td_g = EnvBase._step_and_maybe_reset(generic, td_g)
        for got, want in ((out_f, out_g), (td_f, td_g)):
            assert set(got.keys(True, True)) == set(want.keys(True, True)), step
            assert (got == want).all(), step
        resets += int(out_g["next", "done"].any())
    assert resets > 5 and torch.equal(fused.rng_state(), generic.rng_state())


def test_the_flat_cell_lookups_match_indexing_the_grid_with_an_off_grid_check() -> None:
    world = make_navigation("d1").world
    size = world.layout.size
    pos = torch.rand(5000, 2, generator=torch.Generator().manual_seed(0)) * (size + 4) - 2
    cx, cy = cell_index(pos, size)
    off = ((pos < 0) | (pos >= size)).any(-1)
    assert off.any() and (~off).any()
    assert torch.equal(world.cell_kind(pos), torch.where(off, WALL, world.cells[cx, cy]))
    mean, std = world.motion(pos.clamp(0, size - 1e-3), torch.zeros(5000, 2))
    inside = pos.clamp(0, size - 1e-3)
    cx, cy = cell_index(inside, size)
    assert torch.equal(std[:, 0], world.motion.noise[cx, cy])
    # A strided start would round the progress reward's norms differently from a contiguous one.
    assert world.reset_positions(64, torch.Generator().manual_seed(0), exploring_starts=1.0).is_contiguous()
    kinds = torch.tensor([WALL, GOAL, PIT, 0])
    lay = world.layout
    assert world.kind_bonus[kinds].tolist() == pytest.approx([0.0, lay.goal_reward, lay.pit_reward, 0.0])


def test_bad_env_arguments() -> None:
    with pytest.raises(ValueError, match="batch_size=0 must be a positive integer"):
        make_navigation("d1", batch_size=0)
    env = make_navigation("d1", batch_size=2)
    wrong = r"shape==env.batch_size, got torch.Size\(\[3\]\) and torch.Size\(\[2\]\)"  # torchrl's check
    with pytest.raises(RuntimeError, match=wrong):
        env.step(TensorDict({"action": torch.zeros(3, 2)}, batch_size=[3]))


def test_exploring_starts_cover_the_free_floor_and_default_to_the_start() -> None:
    world = NavigationWorld(load_layout("d3"))
    g = torch.Generator().manual_seed(0)
    plain = world.reset_positions(1000, g)
    assert ((plain - torch.tensor([1.5, 5.5])).abs() <= 0.1 + 1e-6).all()
    anywhere = world.reset_positions(4000, g, exploring_starts=1.0)
    kinds = world.cell_kind(anywhere)
    assert (kinds == 0).all()  # FLOOR only: never a wall, the pit or the goal
    cells = {tuple(c) for c in anywhere.floor().long().tolist()}
    assert len(cells) == int((world.cells == 0).sum())
    half = world.reset_positions(4000, g, exploring_starts=0.5)
    at_start = ((half - torch.tensor([1.5, 5.5])).abs() <= 0.1 + 1e-6).all(-1).float().mean()
    assert 0.45 < at_start.item() < 0.6
    with pytest.raises(ValueError, match=r"exploring_starts=1.5 must be in \[0, 1\]"):
        make_navigation("d1", exploring_starts=1.5)


def test_blocked_probability_is_the_worlds_chance_of_staying_put() -> None:
    """The stay atom's mass (closed form) matches how often the world leaves the agent in place."""
    from eps_torchrl.envs.motion import blocked_probability

    world = NavigationWorld(load_layout("d3"))  # border walls and the inner block (y 2..3)
    pos = torch.tensor([[5.8, 1.5], [4.5, 1.95], [3.0, 1.8], [1.5, 2.5]])
    action = torch.tensor([[FULL, EAST], [-1.0, NORTH], [-0.5, NORTH], [-1.0, NORTH]])
    n = 20_000
    step = world.step(pos.expand(n, 4, 2), action.expand(n, 4, 2), torch.Generator().manual_seed(0))
    stayed = (step.next_pos == pos).all(-1).float().mean(0)
    mean, std = world.motion(pos, action)
    p = blocked_probability(mean, std, world.motion.walls)
    assert stayed[0] > 0.9 and stayed[3] < 0.01 and 0.05 < stayed[1] < 0.95
    assert torch.allclose(p, stayed, atol=0.01), (p, stayed)
    log_p = world.motion.log_prob(pos, action, pos)  # a stuck outcome: the atom
    assert torch.allclose(log_p, p.log())


def test_a_layout_with_its_goal_on_the_border_is_refused_by_the_world() -> None:
    """The loader refuses it; a Layout built directly skips the loader, and the world's off-grid
    rule (positions clamp onto the border, which must be wall) would read the goal there."""
    import dataclasses

    from eps_torchrl.envs.layout import Region

    layout = load_layout("d1")
    on_border = dataclasses.replace(layout, goal=Region(0, 0, 3, 3))
    with pytest.raises(ValueError, match="has a goal or pit on its border; allowed: walls all around"):
        NavigationWorld(on_border)
