"""The stacked SAC step member by member: K = 3 members that differ in seed, gamma, target
entropy and alpha, each on its own batch, each equal after every step to its own recipe update
(TorchRL ``SACLoss`` + Adam + Polyak): parameters, target critics and Adam moments."""

from __future__ import annotations

import copy
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import pytest
import torch
import torch.distributions.normal as normal_module
from tensordict import TensorDict

from eps_torchrl.envs import make_navigation
from eps_torchrl.training import SACUpdater, make_sac_loss
from eps_torchrl.training.sac_update import METRIC_NAMES
from eps_torchrl.training.stacked_sac import StackedSACUpdater

# Float rounding. The stacked step's batched matmuls are TorchRL's linear layers' sums, but BLAS may
# round a [K, ...] bmm's last bit differently from an mm (CONTRIBUTING.md). Measured on the AMD EPYC
# here (one thread, 3 members, 4 steps), as |difference| and as a share of the tensor's largest
# |value|: parameters 3.7e-9 (2.1e-8), Adam exp_avg 1.1e-8 (1.8e-7), exp_avg_sq 3.6e-11 (2.4e-7);
# target critics and the losses' metrics bit for bit. Each tensor is held to ``atol = SCALE *
# max |reference|`` (SCALE 4x the worst share measured) plus ``RTOL`` of each element: an exp_avg_sq
# whose largest value is 1.5e-4 is held to about 1.5e-10, where a fixed atol of 1e-6 would pass it
# whatever it held. A target critic that skipped one Polyak update is off by up to 1.5e-6 (allowed
# there: 4.9e-7), so that break fails at the first step.
RTOL, SCALE = 1e-5, 1e-6
STEPS, BATCH = 4, 64
LOSS_PARAMS = ("actor_network_params", "qvalue_network_params", "log_alpha")
TARGET_PREFIX = "target_qvalue_network_params"


@dataclass(frozen=True)
class Member:
    """What a member of a stacked group may set for itself: its seed and the SAC settings that
    ``make_sac_loss`` takes per run (net sizes and the optimiser must match across members)."""

    seed: int
    gamma: float
    target_entropy: float | str
    alpha_init: float


MEMBERS = (Member(seed=0, gamma=0.99, target_entropy="auto", alpha_init=1.0),
           Member(seed=1, gamma=0.9, target_entropy=-0.5, alpha_init=0.3),
           Member(seed=2, gamma=0.5, target_entropy=-4.0, alpha_init=2.5))


def recipe_updater(member: Member) -> SACUpdater:
    """The recipe's SAC update for one member, initialised from its own seed."""
    torch.manual_seed(member.seed)
    spec = make_navigation("d1").action_spec_unbatched
    return SACUpdater(make_sac_loss(2, spec, hidden=(32, 32), obs_range=(0.0, 7.0), gamma=member.gamma,
                                    alpha_init=member.alpha_init, target_entropy=member.target_entropy))


def copied(updater: SACUpdater) -> SACUpdater:
    """An independent copy of a fresh (not yet stepped) updater: a deep copy of its loss in a new
    ``SACUpdater`` with the same learning rate and Polyak rate. ``copy.deepcopy`` of the whole
    updater is no copy to compare against: its Adam then holds copies of the actor and critic
    parameters apart from those of its loss (only ``log_alpha`` stays shared), so it learns alpha
    alone (tensordict 0.14's ``TensorDictParams`` deep copy; the ids check below catches it)."""
    assert not updater.optimizer.state, "copy members before they take a step"
    twin = SACUpdater(copy.deepcopy(updater.loss), lr=updater.optimizer.param_groups[0]["lr"],
                      tau=1 - updater.target.eps)
    assert twin.target.eps == updater.target.eps
    return twin


def navigation_batch(seed: int, n: int = BATCH) -> TensorDict:
    """``n`` D1-like transitions: positions in [1, 6]^2, actions in [-1, 1]^2, moves of at most
    0.25 a coordinate, the living reward plus progress, about a fifth terminal (pit or goal)."""
    g = torch.Generator().manual_seed(seed)
    obs = 1 + 5 * torch.rand(n, 2, generator=g)
    action = 2 * torch.rand(n, 2, generator=g) - 1
    step = 0.5 * torch.rand(n, 2, generator=g) - 0.25
    terminated = torch.rand(n, 1, generator=g) < 0.2
    terminated[0], terminated[1] = True, False  # both kinds in every batch
    reward = -1.0 + 10 * (step.sum(-1, keepdim=True) / 2) + 0.1 * torch.randn(n, 1, generator=g)
    pit = torch.rand(n, 1, generator=g) < 0.5
    reward = torch.where(terminated, torch.where(pit, -100.0, 100.0), reward)
    return TensorDict({"observation": obs, "action": action,
                       "next": {"observation": (obs + step).clamp(1.0, 6.0), "reward": reward,
                                "terminated": terminated, "done": terminated.clone()}}, batch_size=[n])


@contextmanager
def noise_tape(monkeypatch: pytest.MonkeyPatch,
               replay: list[torch.Tensor] | None) -> Iterator[list[torch.Tensor]]:
    """Records (``replay=None``) or replays the standard-normal draws of ``TanhNormal.rsample``.

    Seeding both sides alike (``tests/test_stacked.py``) gives equal noise only for K = 1: the
    stacked step draws one ``[K, B, A]`` block for all members' next actions, then another for
    their current actions, so member k's noise lies at offsets ``k B A`` and ``(K + k) B A`` of
    the stream, and its recipe update (``[B, A]`` twice) would need the generator moved to each
    of those offsets, which depends on how the CPU normal kernel consumes its stream. Instead
    the stacked step's own draws are recorded here and member k's slices are handed to its
    recipe update in the same order (SACLoss v2: next action, then current action), through
    ``torch.distributions.Normal.rsample``'s ``_standard_normal``, which both sides call.
    """
    original = normal_module._standard_normal
    tape: list[torch.Tensor] = []

    def draw(shape: torch.Size, dtype: torch.dtype | None, device: torch.device | None) -> torch.Tensor:
        if replay is None:
            eps = original(shape, dtype, device)
        else:
            assert replay, "the recipe update drew more noise than the stacked step"
            eps = replay.pop(0)
            assert tuple(eps.shape) == tuple(shape), (tuple(eps.shape), tuple(shape))
        tape.append(eps.detach().clone())
        return eps.clone()

    monkeypatch.setattr(normal_module, "_standard_normal", draw)
    try:
        yield tape
    finally:
        monkeypatch.setattr(normal_module, "_standard_normal", original)


def close(actual: torch.Tensor, expected: torch.Tensor, what: str) -> float:
    """Asserts ``actual`` equals ``expected`` to float rounding; returns their largest difference."""
    atol = SCALE * float(expected.abs().max()) if expected.numel() else 0.0
    torch.testing.assert_close(actual, expected, rtol=RTOL, atol=atol, msg=lambda m: f"{what}: {m}")
    return float((actual - expected).abs().max()) if expected.numel() else 0.0


def assert_member_is_its_recipe_update(stacked: StackedSACUpdater, k: int, reference: SACUpdater,
                                       step: int) -> float:
    """Member ``k``'s parameters, target critics and Adam state, read from the stacked tensors,
    equal its reference's; returns the largest difference seen."""
    worst = 0.0
    params = dict(reference.loss.named_parameters())
    assert sorted(params) == sorted(stacked.names)
    assert all(name.startswith(LOSS_PARAMS) for name in params)
    assert all(p.shape[0] == 2 for n, p in params.items() if n.startswith("qvalue"))  # both critics
    for name, expected in params.items():
        ours = stacked.params[name]
        worst = max(worst, close(ours[k].detach(), expected.detach(), f"step {step} member {k} {name}"))
        adam, their_adam = stacked.optimizer.state[ours], reference.optimizer.state[expected]
        assert torch.equal(adam["step"], their_adam["step"]), f"step {step} member {k} {name} Adam step"
        for moment in ("exp_avg", "exp_avg_sq"):
            worst = max(worst, close(adam[moment][k], their_adam[moment],
                                     f"step {step} member {k} {name} {moment}"))
    targets = {n: b for n, b in reference.loss.named_buffers() if n.startswith(TARGET_PREFIX) and ".mlp." in n}
    assert targets and sorted(targets) == sorted(stacked.targets)
    for name, expected in targets.items():
        worst = max(worst, close(stacked.targets[name][k], expected, f"step {step} member {k} target {name}"))
    return worst


def test_differing_members_each_follow_their_own_recipe_update(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each of 3 differing members, on its own batches, equals its own recipe update after every step."""
    members = [recipe_updater(m) for m in MEMBERS]
    references = [copied(u) for u in members]  # before stacking: the members as they start
    for ref in references:  # the copies update their own tensors, not the members'
        ids = {id(p) for p in ref.loss.parameters()}
        assert ids == {id(p) for group in ref.optimizer.param_groups for p in group["params"]}
        assert not ids & {id(p) for u in members for p in u.loss.parameters()}
    stacked = StackedSACUpdater(members, fused_adam=False)
    assert torch.equal(stacked.gamma, torch.tensor([m.gamma for m in MEMBERS]))
    assert stacked.target_entropy.unique().numel() == len(MEMBERS)
    assert stacked.params["log_alpha"].exp().unique().numel() == len(MEMBERS)
    start = [{n: t.detach().clone() for n, t in ref.loss.state_dict().items()} for ref in references]
    worst = 0.0
    for step in range(STEPS):
        batches = [navigation_batch(100 * step + k) for k in range(len(MEMBERS))]
        torch.manual_seed(step)
        with noise_tape(monkeypatch, replay=None) as tape:
            metrics = stacked(batches)
        assert [tuple(t.shape) for t in tape] == [(len(MEMBERS), BATCH, 2)] * 2
        for k, (ref, batch) in enumerate(zip(references, batches, strict=True)):
            with noise_tape(monkeypatch, replay=[t[k] for t in tape]) as used:
                expected = ref(batch.clone())
            assert len(used) == 2, f"member {k}'s recipe update drew noise {len(used)} times, not 2"
            for i, metric in enumerate(METRIC_NAMES):  # one by one: a loss of 1e3 sets no atol for alpha
                what = f"step {step} member {k} metrics {metric}"
                worst = max(worst, close(metrics[k, i], expected[i], what))
            worst = max(worst, assert_member_is_its_recipe_update(stacked, k, ref, step))
            if step == 0:  # the reference itself learns: every parameter and target moved
                moved = {n for n, t in ref.loss.state_dict().items() if not torch.equal(t, start[k][n])}
                learned = {n for n in start[k] if n.startswith((*LOSS_PARAMS, TARGET_PREFIX)) and ".mlp." in n}
                assert learned <= moved and "log_alpha" in moved, sorted(learned - moved)
    assert worst <= 1e-6  # absolute, over every tensor: 1.1e-8 measured here (see RTOL, SCALE above)
    for k, (member, ref) in enumerate(zip(members, references, strict=True)):  # write_back agrees
        stacked.write_back(k, member)
        ours, theirs = member.loss.state_dict(), ref.loss.state_dict()
        for name in theirs:
            close(ours[name], theirs[name], f"written back member {k} {name}")
        mine, reference_state = member.optimizer.state_dict()["state"], ref.optimizer.state_dict()["state"]
        for i in reference_state:
            assert torch.equal(mine[i]["step"], reference_state[i]["step"])
            for moment in ("exp_avg", "exp_avg_sq"):
                close(mine[i][moment], reference_state[i][moment], f"written back member {k} Adam {i} {moment}")
