"""The method's math against independent estimates: the probit preference, the cached T^_A, the oracle u_H."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
import torch
from tensordict import TensorDictBase

from eps_torchrl.envs import make_navigation
from eps_torchrl.humans import make_human
from eps_torchrl.humans.synthetic import SyntheticHuman
from eps_torchrl.modules.learners import GaussianDynamics, SurrogateReward
from eps_torchrl.preferences.models import expectation_logits, preference_loss
from eps_torchrl.training.fit import LOG_T_HAT, expectation_pair_logits, fit_dynamics, with_log_t_hat

# ---------------------------------------------------------------------- probit preference
N_PAIRS, K_STEPS, MEMBERS, MC_DRAWS = 8, 4, 3, 100_000
# Max |probit - MC| measured on these pairs: 0.0051 (MC standard error <= 0.0012); over a
# grid of delta in [-8, 8] and sum var in [0, 40] (Gauss-Hermite) the approximation's max
# error is 0.015. Each broken variant below misses the MC mean by >= 0.038 here.
PROBIT_ATOL = 0.01

Logits = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


def probit_pairs() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-step ``(u_mean, u_log_std, log_t_hat)`` ``[N, 2, k, E]`` of pairs whose delta and
    spread differ by pair and member (sum var from about 2 to 15); ``log T^_A`` is shared by
    the members, as the ensemble mean is."""
    g = torch.Generator().manual_seed(0)
    shape = (N_PAIRS, 2, K_STEPS, MEMBERS)
    u_mean = 0.8 * torch.randn(shape, generator=g)
    u_log_std = torch.empty(shape).uniform_(-1.5, 0.7, generator=g)
    log_t_hat = 0.5 * torch.randn((N_PAIRS, 2, K_STEPS, 1), generator=g)
    return u_mean, u_log_std, log_t_hat.expand(shape)


@pytest.fixture(scope="module")
def probit_case() -> tuple[tuple[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor, torch.Tensor]:
    """The pairs, the MC mean of ``sigmoid(delta + eps)`` ``[N, E]`` and its standard error."""
    u_mean, u_log_std, log_t_hat = probit_pairs()
    score = (u_mean + log_t_hat).sum(2)
    delta = score[:, 0] - score[:, 1]
    std = u_log_std.exp()
    g = torch.Generator().manual_seed(1)
    total = torch.zeros(N_PAIRS, MEMBERS, dtype=torch.float64)
    total_sq = torch.zeros_like(total)
    chunks = 4
    for _ in range(chunks):  # per-step residuals drawn independently for both segments
        residual = std * torch.randn((MC_DRAWS // chunks, *std.shape), generator=g)
        per_segment = residual.sum(3)
        p = torch.sigmoid(delta + per_segment[:, :, 0] - per_segment[:, :, 1]).double()
        total += p.sum(0)
        total_sq += p.square().sum(0)
    mean = total / MC_DRAWS
    se = ((total_sq / MC_DRAWS - mean.square()) / MC_DRAWS).sqrt()
    return (u_mean, u_log_std, log_t_hat), mean.float(), se.float()


def test_expectation_preference_matches_monte_carlo_per_pair_and_member(probit_case) -> None:
    """``sigmoid(expectation_logits)`` is the preference averaged over Gaussian residuals of u^_H."""
    (u_mean, u_log_std, log_t_hat), mc, se = probit_case
    p = torch.sigmoid(expectation_logits(u_mean, u_log_std, log_t_hat))
    assert p.shape == (N_PAIRS, MEMBERS)
    assert (mc[:, 0] - mc[:, 1]).abs().max() > 0.1  # members differ: the member dim is checked
    assert se.max() < PROBIT_ATOL / 5  # MC noise is small against the tolerance
    torch.testing.assert_close(p, mc, rtol=0.0, atol=PROBIT_ATOL)


def _one_segment_var(m: torch.Tensor, s: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    score = (m + t).sum(2)
    return (score[:, 0] - score[:, 1]) / torch.sqrt(1 + (math.pi / 8) * (2 * s).exp().sum(2)[:, 0])


def _no_pi_over_8(m: torch.Tensor, s: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    score = (m + t).sum(2)
    return (score[:, 0] - score[:, 1]) / torch.sqrt(1 + (2 * s).exp().sum((1, 2)))


def _no_sqrt(m: torch.Tensor, s: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    score = (m + t).sum(2)
    return (score[:, 0] - score[:, 1]) / (1 + (math.pi / 8) * (2 * s).exp().sum((1, 2)))


def _std_not_var(m: torch.Tensor, s: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    score = (m + t).sum(2)
    return (score[:, 0] - score[:, 1]) / torch.sqrt(1 + (math.pi / 8) * s.exp().sum((1, 2)))


def _no_log_t_hat(m: torch.Tensor, s: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    return expectation_logits(m, s, torch.zeros_like(t))


def _no_spread(m: torch.Tensor, s: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    return expectation_logits(m, torch.full_like(s, -30.0), t)


@pytest.mark.parametrize("broken", [_one_segment_var, _no_pi_over_8, _no_sqrt, _std_not_var,
                                    _no_log_t_hat, _no_spread])
def test_probit_tolerance_rejects_broken_variants(probit_case, broken: Logits) -> None:
    """The MC check has power: each plausible slip in the formula misses by several tolerances."""
    (u_mean, u_log_std, log_t_hat), mc, _ = probit_case
    miss = (torch.sigmoid(broken(u_mean, u_log_std, log_t_hat)) - mc).abs().max().item()
    assert miss > 3 * PROBIT_ATOL, (broken.__name__, miss)


# ---------------------------------------------------------------------- cached log T^_A
def fitted_learners() -> tuple[GaussianDynamics, SurrogateReward, TensorDictBase]:
    """A walled T^_A (3 members) moved off its init by a few NLL steps, a u^_H (2 members)
    and D1 pairs ``[16, 2, 6]`` that include wall-stuck steps (the censored atom)."""
    n, k = 16, 6
    env = make_navigation("d1", batch_size=2 * n, seed=3, exploring_starts=1.0)
    pairs = env.rollout(k, break_when_any_done=False).reshape(n, 2, k)
    dynamics = GaussianDynamics(2, 2, hidden=(32, 32), members=3, walls=env.layout.wall_mask(),
                                obs_range=(0.0, 7.0))
    losses = fit_dynamics(dynamics, pairs, steps=20, batch_size=64, lr=1e-2, seed=0)
    assert losses[-1] < losses[0] - 1.0  # really moved away from init
    reward = SurrogateReward(2, 2, hidden=(32, 32), members=2, obs_range=(0.0, 7.0))
    return dynamics, reward, pairs


def loss_grads(module: torch.nn.Module, logits: torch.Tensor,
               labels: torch.Tensor) -> list[torch.Tensor | None]:
    """Gradients of the preference loss w.r.t. a module's parameters (None where unused)."""
    return list(torch.autograd.grad(preference_loss(logits, labels), list(module.parameters()),
                                    retain_graph=True, allow_unused=True))


def test_cached_and_uncached_log_t_hat_give_the_same_logits_and_reward_gradients() -> None:
    """``with_log_t_hat`` is only a cache: the fit sees the same logits and gradients, T^_A fixed."""
    dynamics, reward, pairs = fitted_learners()
    assert (pairs["next", "observation"] == pairs["observation"]).all(-1).any()  # stuck steps
    cached = with_log_t_hat(dynamics, pairs.clone())
    assert cached[LOG_T_HAT].shape == (16, 2, 6, 1) and LOG_T_HAT not in pairs.keys()
    labels = (torch.rand(16, generator=torch.Generator().manual_seed(2)) < 0.5).float()

    from_cache = expectation_pair_logits(reward, dynamics, cached)
    computed = expectation_pair_logits(reward, dynamics, pairs)
    assert from_cache.shape == (16, 2)
    torch.testing.assert_close(from_cache, computed, rtol=0.0, atol=1e-6)
    grads_cache = loss_grads(reward, from_cache, labels)
    grads_computed = loss_grads(reward, computed, labels)
    assert any(g.abs().sum() > 0 for g in grads_cache)
    for a, b in zip(grads_cache, grads_computed, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-8)
    for logits in (from_cache, computed):  # T^_A is held fixed both ways
        assert all(g is None for g in loss_grads(dynamics, logits, labels))

    # The cache is really read: refitting T^_A changes the computed logits, not the cached ones.
    fit_dynamics(dynamics, pairs, steps=5, batch_size=64, lr=1e-2, seed=1)
    with torch.no_grad():
        assert torch.equal(expectation_pair_logits(reward, dynamics, cached), from_cache.detach())
        assert (expectation_pair_logits(reward, dynamics, pairs) - computed).abs().max() > 1e-3


# ---------------------------------------------------------------------- oracle u_H
ORACLE_SAMPLES, KL_DRAWS = 2**17, 2**18
# Max |(oracle - E[R_H]) - MC mean of log T_H - log T_A| measured on these cases: 0.0041 (d2;
# 0.011 over eight oracle seeds at S = 2^16). Noise: MC standard error <= 0.0028, the oracle's
# own wall-share MC <= 0.0037 (std over seeds, scaled to S = 2^17), so <= 0.004 combined per
# case and the tolerance is about 6 of those. A dropped KL term (gaussian_kl -> 0) misses by
# 0.07 to 4.8; at 7 of these 18 cases (d4's slow sand step: 0.06) the old atol=0.5 check passes.
ORACLE_ATOL = 0.025

# (position, action) per domain: cells are [i, i+1] x [j, j+1], the border cells are walls.
# action = (speed in [-1, 1] -> [0, 0.5], heading / pi): east 0, north 0.5, west 1, south -0.5.
ORACLE_CASES = {
    "d1": [  # pit [2, 5] x [4, 6] against the top wall
        ((1.2, 1.2), (1.0, 0.0)),  # open floor, far corner: KL only about 0.29
        ((2.5, 1.5), (0.0, -0.5)),  # open floor, 2.5 below the pit
        ((1.3, 2.5), (0.2, 1.0)),  # west, mean on the wall's edge: half blocked
        ((5.9, 1.5), (1.0, 0.0)),  # east into the wall: always stuck
        ((3.5, 3.9), (1.0, 0.0)),  # along the pit's lower edge: strong fear
        ((1.1, 5.5), (1.0, 0.5)),  # north beside the pit and the top-left wall corner
    ],
    "d2": [  # pit [2, 5] x [3, 5], a corridor above it
        ((1.5, 1.5), (0.0, 0.0)),  # open floor
        ((3.5, 5.5), (1.0, 0.0)),  # corridor above the pit
        ((3.5, 5.7), (1.0, 0.5)),  # corridor, north into the top wall
        ((5.95, 2.5), (1.0, 0.0)),  # east into the wall
        ((3.0, 2.9), (0.0, 0.5)),  # towards the pit from below
    ],
    "d4": [  # block [2, 5] x [2, 4]; ice [1, 6] x [4, 6]; sand [1, 2] x [1, 4] and [2, 5] x [1, 2]
        ((1.5, 1.5), (-0.5, 0.0)),  # slow on sand she thinks easy: KL only about 0.07
        ((3.5, 1.85), (-0.4, 0.5)),  # sand, north, partly into the block
        ((3.5, 1.9), (0.0, 0.5)),  # sand, north into the block
        ((1.1, 3.0), (0.0, 1.0)),  # sand, west into the wall
        ((2.5, 4.5), (1.0, 0.0)),  # ice she thinks slippery
        ((3.5, 4.1), (1.0, -0.5)),  # ice, south into the block
        ((4.5, 5.5), (1.0, 0.0)),  # ice, east to the pit's edge
    ],
}


def mc_log_ratio(human: SyntheticHuman, pos: torch.Tensor, action: torch.Tensor, draws: int,
                 seed: int, chunks: int = 4) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and standard error of ``log T_H(s') - log T_A(s')`` over true steps ``s' ~ T_A``."""
    g = torch.Generator().manual_seed(seed)
    total = torch.zeros(pos.shape[0], dtype=torch.float64)
    total_sq = torch.zeros_like(total)
    m = draws // chunks
    for _ in range(chunks):
        next_pos = human.world.step(pos.expand(m, *pos.shape), action.expand(m, *action.shape), g).next_pos
        # (pos, action) broadcast against the draws: the walls' atom is computed once per case.
        ratio = (human.belief.log_prob(pos, action, next_pos)
                 - human.world.motion.log_prob(pos, action, next_pos)).double()
        total += ratio.sum(0)
        total_sq += ratio.square().sum(0)
    mean = total / draws
    return mean, ((total_sq / draws - mean.square()) / draws).sqrt()


@pytest.mark.parametrize("domain", ["d1", "d2", "d4"])
def test_oracle_kl_part_matches_monte_carlo_on_floor_walls_pit_and_terrain(domain: str) -> None:
    """``u_H - E[R_H] = E_{T_A}[log T_H - log T_A]``, to 0.025: tight enough to catch a lost KL.

    The oracle draws its ``E[R_H]`` first from its seeded generator, so the same draws give
    that term exactly and the comparison is left with the KL part's MC noise alone.
    """
    human = make_human(domain)
    pos = torch.tensor([p for p, _ in ORACLE_CASES[domain]])
    action = torch.tensor([a for _, a in ORACLE_CASES[domain]])
    u = human.oracle_surrogate(pos, action, samples=ORACLE_SAMPLES, seed=0)
    expected_reward = human.world.step(pos.expand(ORACLE_SAMPLES, *pos.shape),
                                       action.expand(ORACLE_SAMPLES, *action.shape),
                                       torch.Generator().manual_seed(0)).reward.mean(0)
    mc, se = mc_log_ratio(human, pos, action, KL_DRAWS, seed=1)
    assert se.max() < ORACLE_ATOL / 5
    torch.testing.assert_close((u - expected_reward).double(), mc, rtol=0.0, atol=ORACLE_ATOL)
