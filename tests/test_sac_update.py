"""The SAC update: it learns a known answer, acts through the shared policy, and compiles."""

from __future__ import annotations

import math
from itertools import pairwise

import pytest
import torch
from tensordict import TensorDict

from eps_torchrl.envs import make_navigation
from eps_torchrl.training import METRIC_NAMES, SACUpdater, make_sac_loss


def terminal_batch(n: int = 64, reward: float = 3.0) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    obs = 1 + 5 * torch.rand(n, 2, generator=g)
    ones = torch.ones(n, 1, dtype=torch.bool)
    return TensorDict({
        "observation": obs, "action": 2 * torch.rand(n, 2, generator=g) - 1,
        "next": {"observation": obs, "reward": torch.full((n, 1), reward), "done": ones,
                 "terminated": ones},
    }, batch_size=[n])


def q_values(loss, batch: TensorDict) -> torch.Tensor:
    with loss.qvalue_network_params[0].to_module(loss.qvalue_network):
        return loss.qvalue_network(batch.clone())["state_action_value"]


def make_updater(**kwargs) -> SACUpdater:
    torch.manual_seed(0)
    spec = make_navigation("d1").action_spec_unbatched
    loss = make_sac_loss(2, spec, hidden=(32, 32), obs_range=(0.0, 7.0))
    return SACUpdater(loss, lr=1e-3, **kwargs)


def test_critic_learns_the_reward_of_terminal_transitions() -> None:
    updater, batch = make_updater(), terminal_batch(reward=3.0)
    before = (q_values(updater.loss, batch) - 3.0).abs().mean()
    for _ in range(300):
        updater(batch)
    after = (q_values(updater.loss, batch) - 3.0).abs().mean()
    assert before > 1.0 and after < 0.2


def test_updates_move_the_acting_policy() -> None:
    updater, batch = make_updater(), terminal_batch()
    policy = updater.loss.actor_network
    obs = TensorDict({"observation": batch["observation"]}, batch_size=batch.batch_size)
    loc0 = policy(obs.clone())["loc"].detach().clone()
    for _ in range(20):
        updater(batch)
    assert not torch.allclose(policy(obs.clone())["loc"], loc0)


def policy_entropy(loss, batch: TensorDict, samples: int = 64) -> float:
    """The acting policy's mean ``-log_prob`` on the batch's observations (its entropy, sampled)."""
    obs = TensorDict({"observation": batch["observation"]}, batch_size=batch.batch_size)
    with torch.no_grad():
        dist = loss.actor_network.get_dist(obs)
        return -dist.log_prob(dist.sample((samples,))).mean().item()


@pytest.mark.parametrize("target_entropy", [-10.0, 10.0])
def test_alpha_is_learned_towards_the_target_entropy(target_entropy: float) -> None:
    """Alpha falls while the policy's entropy is above the target and rises while below (SACLoss)."""
    # -10 nats is far below, +10 far above, the entropy of any policy on the box [-1, 1]^2 (at most log 4).
    torch.manual_seed(0)
    spec = make_navigation("d1").action_spec_unbatched
    loss = make_sac_loss(2, spec, hidden=(32, 32), obs_range=(0.0, 7.0), target_entropy=target_entropy)
    assert float(loss.target_entropy) == target_entropy
    updater, batch = SACUpdater(loss, lr=1e-3), terminal_batch()
    gaps = [target_entropy - policy_entropy(loss, batch)]
    alphas = [updater(batch)[METRIC_NAMES.index("alpha")].item() for _ in range(50)]
    gaps.append(target_entropy - policy_entropy(loss, batch))
    alphas.append(loss.log_alpha.exp().item())
    assert alphas[0] == pytest.approx(1.0)  # alpha_init, before any step
    assert all(abs(g) > 5.0 for g in gaps) and gaps[0] * gaps[1] > 0  # the gap kept its sign
    direction = math.copysign(1.0, gaps[0])  # the gradient step on log_alpha is along target - entropy
    assert (alphas[-1] - alphas[0]) * direction > 0.01, (gaps, alphas)
    assert all((b - a) * direction > 0 for a, b in pairwise(alphas)), alphas  # every step, not only overall


@pytest.mark.slow  # torch.compile takes most of it
def test_compiled_update_matches_eager() -> None:
    eager, compiled = make_updater(), make_updater(compile="aot_eager")
    batch = terminal_batch()
    for _ in range(3):
        torch.manual_seed(1)
        m_eager = eager(batch)
        torch.manual_seed(1)
        m_compiled = compiled(batch)
    assert torch.allclose(m_eager, m_compiled, atol=1e-5)
    for (k, a), b in zip(eager.loss.state_dict().items(), compiled.loss.state_dict().values(),
                         strict=True):
        assert torch.allclose(a, b, atol=1e-5), k
