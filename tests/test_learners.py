"""The learners (T^_A, u^_H, stacked ensembles) and the two preference models with their loss."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from eps_torchrl.envs import make_navigation
from eps_torchrl.modules.ensemble import EnsembleMLP
from eps_torchrl.modules.learners import GaussianDynamics, SurrogateReward
from eps_torchrl.preferences.models import (
    bradley_terry_logits,
    expectation_logits,
    preference_accuracy,
    preference_loss,
)
from eps_torchrl.training.fit import bradley_terry_pair_logits, fit_dynamics, fit_reward


def rollout(seed: int, batch: int = 256, steps: int = 40):
    env = make_navigation("d1", batch_size=batch, seed=seed, exploring_starts=1.0)
    return env.rollout(steps, break_when_any_done=False)


def test_ensemble_members_are_independent() -> None:
    net = EnsembleMLP(4, 1, (16, 16), members=3, obs_dim=2, obs_range=(0.0, 7.0))
    x = torch.rand(10, 2) * 7, torch.rand(10, 2)
    out = net(*x)
    assert out.shape == (10, 3, 1)
    assert not torch.allclose(out[:, 0], out[:, 1])
    out[:, 0].sum().backward()
    w = net.layers[0].weight.grad
    assert w[0].abs().sum() > 0 and w[1:].abs().sum() == 0


def test_learner_outputs_and_clipping() -> None:
    td = rollout(0, batch=8, steps=5)
    dyn = GaussianDynamics(2, 2, hidden=(32, 32), members=2, obs_range=(0.0, 7.0))
    out = dyn(td.clone())
    assert out["dynamics", "loc"].shape == (8, 5, 2, 2)
    assert ((out["dynamics", "loc"] >= 0) & (out["dynamics", "loc"] <= 7)).all()
    assert dyn.log_prob(td).shape == (8, 5, 2)
    reward = SurrogateReward(2, 2, hidden=(32, 32), members=3, clip=0.5, obs_range=(0.0, 7.0))
    mean, log_std = reward.predict(td["observation"] * 100, td["action"])
    assert mean.shape == (8, 5, 3) and mean.abs().max() <= 0.5
    with pytest.raises(ValueError, match="clip=0 must be > 0"):
        SurrogateReward(2, 2, clip=0, obs_range=(0.0, 7.0))


@pytest.mark.slow  # a long fit to an accuracy target
def test_gaussian_dynamics_nll_within_5_percent_of_the_true_dynamics() -> None:
    """With the layout's walls, every transition counts, the stuck ones as the stay atom."""
    torch.manual_seed(0)
    world = make_navigation("d1").world
    model = GaussianDynamics(2, 2, walls=world.layout.wall_mask(), obs_range=(0.0, 7.0))
    fit_dynamics(model, rollout(0, steps=80), steps=3000, batch_size=256, lr=1e-3)
    test = rollout(1, steps=20).reshape(-1)
    stuck = (test["next", "observation"] == test["observation"]).all(-1)
    assert stuck.float().mean() > 0.03  # random walks do hit the walls
    true_nll = -world.motion.log_prob(test["observation"], test["action"],
                                               test["next", "observation"]).mean()
    with torch.no_grad():
        learned = model.nll(test)
    assert (learned - true_nll).abs() <= 0.05 * true_nll.abs(), (learned.item(), true_nll.item())


def test_uncensored_dynamics_collapse_on_stuck_transitions() -> None:
    """Why walls matter: a density fitted to ``s' == s`` rewards a shrinking spread."""
    torch.manual_seed(0)
    td = rollout(0, steps=40).reshape(-1)
    stuck = td[(td["next", "observation"] == td["observation"]).all(-1)]
    world = make_navigation("d1").world
    plain = GaussianDynamics(2, 2, obs_range=(0.0, 7.0))
    censored = GaussianDynamics(2, 2, walls=world.layout.wall_mask(), obs_range=(0.0, 7.0))
    for model in (plain, censored):
        fit_dynamics(model, stuck, steps=300, batch_size=256, lr=1e-3)
    true = world.motion.log_prob(stuck["observation"], stuck["action"], stuck["next", "observation"])
    with torch.no_grad():
        assert plain.log_prob(stuck).mean() > 5.0  # a "likelihood" above any real density here
        # Fitted to stays alone, the censored model learns them at least as likely as they are
        # (the fit works through the wall mass), and a log-probability is never above 0.
        assert true.mean() < censored.log_prob(stuck).mean() <= 0.0
    with pytest.raises(ValueError, match="walls must be a"):
        GaussianDynamics(2, 2, walls=world.layout.wall_mask().float(), obs_range=(0.0, 7.0))


def test_bradley_terry_logits_are_return_differences() -> None:
    reward = torch.tensor([[[1.0, 2.0], [0.5, 0.5]], [[0.0, 0.0], [1.0, 1.0]]])  # [N=2, 2, k=2]
    assert torch.allclose(bradley_terry_logits(reward), torch.tensor([2.0, -2.0]))


def test_expectation_logits_add_log_t_and_shrink_with_spread() -> None:
    u = torch.tensor([[[1.0, 1.0], [0.0, 0.0]]])
    log_t = torch.tensor([[[0.0, 0.0], [0.5, 0.5]]])
    tiny = torch.full_like(u, -20.0)
    assert torch.allclose(expectation_logits(u, tiny, log_t), torch.tensor([1.0]), atol=1e-6)
    wide = torch.zeros_like(u)  # unit variance for each of the 4 steps
    assert torch.allclose(expectation_logits(u, wide, log_t),
                          torch.tensor([1.0 / math.sqrt(1 + math.pi / 8 * 4)]))


def test_loss_is_the_appendix_cross_entropy() -> None:
    logits = torch.tensor([2.0, -1.0, 0.3])
    mu = torch.tensor([1.0, 0.0, 0.5])
    expected = -(mu * F.logsigmoid(logits) + (1 - mu) * F.logsigmoid(-logits)).mean()
    assert torch.allclose(preference_loss(logits, mu), expected)
    noisy = preference_loss(torch.tensor([-50.0]), torch.tensor([1.0]), label_noise=0.2)
    assert noisy.item() == pytest.approx(-math.log(0.1), rel=1e-4)  # bounded, not 50
    members = logits.unsqueeze(-1).expand(3, 4)
    assert torch.allclose(preference_loss(members, mu), expected)
    with pytest.raises(ValueError, match=r"label_noise=1.0 must be in \[0, 1\)"):
        preference_loss(logits, mu, label_noise=1.0)
    with pytest.raises(ValueError, match="do not match"):
        preference_loss(logits, mu[:2])


def test_accuracy_counts_strict_labels_with_the_ensemble_mean() -> None:
    logits = torch.tensor([[1.0, 3.0], [-1.0, -0.5], [2.0, -4.0], [5.0, 5.0]])
    labels = torch.tensor([1.0, 1.0, 0.0, 0.5])
    assert preference_accuracy(logits, labels) == pytest.approx(2 / 3)


def test_under_bf16_autocast_the_hidden_layers_run_in_bf16_and_the_output_layer_in_fp32() -> None:
    net = EnsembleMLP(4, 2, (32, 32), members=3, obs_dim=2, obs_range=(0.0, 7.0))
    x = torch.rand(5, 4)
    seen = []
    hooks = [layer.register_forward_hook(lambda m, i, o: seen.append(o.dtype)) for layer in net.layers]
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = net(x)
    full = net(x)
    for h in hooks:
        h.remove()
    assert seen == [torch.bfloat16, torch.bfloat16] + [torch.float32] * 4  # fp32 throughout without
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, full, rtol=0.05, atol=0.05)  # bf16 rounding of the hidden layers


def test_a_bf16_reward_fit_learns_the_preferences_as_the_fp32_fit_does() -> None:
    """Pairs of 5-step segments preferred by their summed x: both fits reach the same accuracy,
    and bf16 moves the fitted reward far less than the reward's own spread."""
    g = torch.Generator().manual_seed(0)
    obs = 7 * torch.rand(400, 2, 5, 2, generator=g)
    pairs = TensorDict({"observation": obs, "action": torch.rand(400, 2, 5, 2, generator=g) * 2 - 1},
                       batch_size=[400, 2, 5])
    score = obs[..., 0].sum(-1)
    labels = (score[:, 0] > score[:, 1]).float()
    fitted = {}
    for bf16 in (False, True):
        torch.manual_seed(0)
        reward = SurrogateReward(2, 2, hidden=(64, 64), obs_range=(0.0, 7.0))
        logits = lambda p, r=reward: bradley_terry_pair_logits(r, p)  # noqa: E731
        losses = fit_reward(reward, logits, pairs[:300], labels[:300], epochs=15, lr=1e-3, bf16=bf16)
        assert all(math.isfinite(v) for v in losses) and losses[-1] < 0.6 * losses[0]
        with torch.no_grad():
            fitted[bf16] = (preference_accuracy(logits(pairs[300:]), labels[300:]),
                            reward.predict(obs[300:], pairs[300:]["action"])[0])
    assert fitted[True][0] > 0.85 and abs(fitted[True][0] - fitted[False][0]) < 0.05
    gap = (fitted[True][1] - fitted[False][1]).abs().mean()
    assert gap < 0.1 * fitted[False][1].std()


def test_a_bf16_dynamics_fit_reaches_the_fp32_fits_likelihood() -> None:
    data = rollout(0, batch=64, steps=40).reshape(-1)
    held_out = rollout(1, batch=64, steps=10).reshape(-1)
    nll = {}
    for bf16 in (False, True):
        torch.manual_seed(0)
        model = GaussianDynamics(2, 2, hidden=(64, 64), walls=make_navigation("d1").layout.wall_mask(),
                                 obs_range=(0.0, 7.0))
        fit_dynamics(model, data, steps=300, seed=0, bf16=bf16)
        with torch.no_grad():
            nll[bf16] = model.nll(held_out).item()
    assert nll[True] != nll[False] and abs(nll[True] - nll[False]) < 0.05 * abs(nll[False]) + 0.05


def test_learners_and_sac_nets_need_an_observation_range_and_read_it_from_the_env() -> None:
    """No grid-sized default: a range is passed or read from a bounded spec, else one line says so."""
    from eps_torchrl.modules import make_sac_actor, observation_range

    env = make_navigation("d1")
    assert observation_range(env) == (0.0, 7.0)
    big = make_navigation({"name": "big", "size": 12, "start": [1, 1], "goal": {"x": [9, 9], "y": [9, 9]}})
    assert observation_range(big) == (0.0, 12.0)
    for build, what in ((lambda: GaussianDynamics(2, 2), "GaussianDynamics"),
                        (lambda: SurrogateReward(2, 2), "SurrogateReward"),
                        (lambda: make_sac_actor(2, env.action_spec_unbatched), "make_sac_actor")):
        with pytest.raises(ValueError, match=f"{what} needs obs_range=\\(low, high\\)"):
            build()
    with pytest.raises(ValueError, match=r"obs_range=\(3.0, 3.0\) is not allowed; allowed: finite low < high"):
        SurrogateReward(2, 2, obs_range=(3.0, 3.0))
