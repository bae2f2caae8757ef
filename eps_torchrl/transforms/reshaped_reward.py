"""``r~ = r_A + lambda * u^_H``, from each transition's stored ``u^_H`` at every replay-buffer sample.

``u^_H`` of a transition is computed once, when it enters the buffer (TorchRL calls a
transform's ``inv`` on ``extend``), and kept in the storage under ``"surrogate_u"``; after
``u^_H`` is refit, :meth:`ReshapedReward.refresh` recomputes it for every stored transition.
So it is never stale and a sample costs no network call, and a Monte-Carlo oracle ``u_H`` gives
every sample of one transition the same value. The normaliser and the bound are applied at
every sample, so a refit of their statistics takes effect at once. Hand-written: no TorchRL
transform keeps a per-entry value in a buffer's storage and refreshes it when the function
behind it changes.

Preferences between equal-length segments fix ``u^_H`` only up to a constant per step, so it
is normalised against the task reward over the buffer (``spread``):

- ``"shift"`` (default): ``u_norm = u - mean_B(u) + mean_B(r_A)``; the learned scale is kept
  (it is in the units of her score, which the preference model fixes).
- ``"affine"``: also matches ``r_A``'s spread, for a surrogate whose scale means nothing.
- ``"center"``: ``u_norm = u - mean_B(u)``.

The statistics are taken over the steps that do not end an episode by default (``steps``):
labels saturate on the decisive events that end episodes (the goal, the pit, a crash), so
``u^_H`` learns them only as "large / small enough", and counting them would shift every other
step's ``u_norm`` by their share of the buffer.

The bound (``bound="task_reward"``) caps ``u_norm`` at ``r_A``: ``u_H = R_H - KL <= R_H``, and
where her reward is the task's (``R_H = r_A``, only her belief biased) the exact ``u_H`` never
exceeds ``r_A``, so a learned ``u^_H`` that is too high somewhere cannot pay a loop or a wall
more than ``r_A`` does. By default it caps only the steps that go on (``bound_steps``), for the
same saturation reason. The recipes turn it on for learned EPS labelled by a synthetic human of
a domain whose humans share the task's reward.

The measurements behind each default are in the repository's
``docs/notes/2026-12-24-reshaped-reward-record.md``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.data import Storage
from torchrl.envs.transforms import Transform

REWARD, TASK_REWARD = ("next", "reward"), ("next", "task_reward")
SURROGATE = "surrogate_u"  # u (before normalising) of each stored transition
REFRESH_CHUNK = 8192  # transitions per surrogate call in refresh(): bounds its memory


SPREADS = ("shift", "affine", "center")
BOUNDS = ("none", "task_reward")
STEPS = ("nonterminal", "all")
TERMINATED = ("next", "terminated")


class AffineRewardNormalizer(torch.nn.Module):
    """Maps ``u`` to the task reward's mean (and, with ``spread="affine"``, its spread), with
    statistics fitted on a sample (its non-terminal steps by default, see the module doc)."""

    def __init__(self, spread: str = "shift", steps: str = "nonterminal") -> None:
        super().__init__()
        if spread not in SPREADS:
            raise ValueError(f"spread={spread!r} is not allowed; allowed: {list(SPREADS)}")
        if steps not in STEPS:
            raise ValueError(f"steps={steps!r} is not allowed; allowed: {list(STEPS)}")
        self.spread, self.steps = spread, steps
        for name, value in (("u_mean", 0.0), ("u_std", 1.0), ("r_mean", 0.0), ("r_std", 1.0)):
            self.register_buffer(name, torch.tensor(value))

    @torch.no_grad()
    def fit(self, u: torch.Tensor, task_reward: torch.Tensor,
            terminal: torch.Tensor | None = None) -> None:
        """Fits the statistics on ``u`` and ``r_A`` of the same state-actions; with
        ``steps="nonterminal"``, those where ``terminal`` is false (all, if none is)."""
        if self.steps == "nonterminal" and terminal is not None:
            keep = ~terminal.reshape(u.shape).bool()
            if keep.any():
                u, task_reward = u[keep], task_reward.reshape(u.shape)[keep]
        self.u_mean.copy_(u.mean())
        self.r_mean.copy_(0.0 if self.spread == "center" else task_reward.mean())
        if self.spread == "affine":
            self.u_std.copy_(u.std().clamp_min(1e-6))
            self.r_std.copy_(task_reward.std().clamp_min(1e-6))

    def forward(self, u: torch.Tensor) -> torch.Tensor:
        return (u - self.u_mean) / self.u_std * self.r_std + self.r_mean


class ReshapedReward(Transform):
    """Replay-buffer transform writing ``r_A + lambda * u_norm(s, a)`` to ``("next", "reward")``.

    The stored task reward is never changed; the sample carries it as
    ``("next", "task_reward")``. Put it on one buffer only, or ``lambda * u`` is added twice.
    On ``extend`` it stores each transition's ``u`` under ``"surrogate_u"``; call
    :meth:`refresh` on the buffer's storage whenever the surrogate changes.

    Args:
        surrogate: a TensorDictModule whose first out_key is ``u``, computed from its in_keys
            (``ExpectationModel(...).surrogate()``: the ensemble mean of a
            :class:`~eps_torchrl.modules.SurrogateReward`; :func:`as_surrogate` wraps a function).
        lam: lambda >= 0.
        normalizer: the affine normaliser; refit it with :meth:`refit` after ``u`` changes.
        task_weight: weight of ``r_A`` (1 for EPS; 0 gives DRLHP's ``r~ = u_norm``).
        bound: ``"task_reward"`` caps ``u_norm`` at ``r_A`` (``u_H <= R_H = r_A``; module doc).
        bound_steps: ``"nonterminal"`` caps only steps that do not end the episode; ``"all"``
            every step (module doc).
    """

    def __init__(self, surrogate: TensorDictModuleBase, lam: float,
                 normalizer: AffineRewardNormalizer | None = None, task_weight: float = 1.0,
                 bound: str = "none", bound_steps: str = "nonterminal") -> None:
        super().__init__(in_keys=[*_checked(surrogate).in_keys, REWARD], out_keys=[REWARD, TASK_REWARD])
        if not lam >= 0:
            raise ValueError(f"lam={lam} is not allowed; allowed: lambda >= 0")
        if bound not in BOUNDS:
            raise ValueError(f"bound={bound!r} is not allowed; allowed: {list(BOUNDS)}")
        if bound != "none" and task_weight == 0:
            raise ValueError(f"bound={bound!r} is not allowed with task_weight=0 (no r_A in the reward); "
                             "allowed: 'none'")
        if bound_steps not in STEPS:
            raise ValueError(f"bound_steps={bound_steps!r} is not allowed; allowed: {list(STEPS)}")
        self.bound, self.bound_steps = bound, bound_steps
        self.surrogate = surrogate
        self.lam = float(lam)
        self.task_weight = float(task_weight)
        self.normalizer = normalizer or AffineRewardNormalizer()

    def __setattr__(self, name: str, value) -> None:
        if name == "surrogate":
            # Kept out of the module tree, so the buffer's state_dict (which holds its transform's)
            # does not carry a copy of the learner's weights: the learner checkpoints its own.
            self.__dict__["surrogate"] = _checked(value)
            return
        super().__setattr__(name, value)

    def raw_u(self, td: TensorDictBase) -> torch.Tensor:
        """``u`` of each transition of ``td``: its stored value, else the surrogate's (shape ``td``'s)."""
        stored = td.get(SURROGATE, None)
        return stored if stored is not None else self.surrogate_u(td)

    def surrogate_u(self, td: TensorDictBase) -> torch.Tensor:
        """The surrogate's ``u`` of each transition of ``td``, shaped like ``td`` (read from the
        surrogate's first out_key, computed from its in_keys)."""
        module = self.surrogate
        out = module(td.select(*module.in_keys))
        return out.get(module.out_keys[0]).reshape(td.shape)

    @torch.no_grad()
    def refit(self, sample: TensorDictBase) -> None:
        """Refits the normaliser on a sample of buffer state-actions (raw, untransformed).

        Raises:
            ValueError: the sample went through this transform (it carries
                ``("next", "task_reward")``), so its ``("next", "reward")`` is ``r~``, not ``r_A``.
        """
        if TASK_REWARD in sample.keys(include_nested=True):
            raise ValueError("refit got a shaped sample (it carries ('next', 'task_reward'), so its "
                             "('next', 'reward') is r~, not r_A); allowed: a raw sample of the storage, e.g. "
                             "TensorDictReplayBuffer(storage=buffer.storage).sample(n)")
        u = self.raw_u(sample)
        self.normalizer.fit(u, sample.get(REWARD).reshape(u.shape), sample.get(TERMINATED, None))

    @torch.no_grad()
    def refresh(self, storage: Storage) -> None:
        """Recomputes the stored ``u`` of every transition in ``storage`` (call it after ``u^_H``
        changed, and after loading a buffer saved before ``u`` was stored)."""
        if not len(storage):
            return
        data = storage[: storage.shape[0]]
        flat = data.reshape(-1)
        u = torch.cat([self.surrogate_u(chunk) for chunk in flat.split(REFRESH_CHUNK)])
        storage.set(slice(0, data.shape[0]), TensorDict({SURROGATE: u.reshape(data.shape)}, data.shape),
                    set_cursor=False)

    @torch.no_grad()
    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        # Called by the replay buffer's extend: store u of the transitions that enter it.
        return tensordict.set(SURROGATE, self.surrogate_u(tensordict))

    @torch.no_grad()
    def shaped_reward(self, td: TensorDictBase) -> torch.Tensor:
        task = td.get(REWARD)
        u = self.normalizer(self.raw_u(td)).reshape(task.shape)
        if self.bound == "task_reward":
            capped = torch.minimum(u, task)
            terminal = td.get(TERMINATED, None)
            if self.bound_steps == "nonterminal" and terminal is not None:
                capped = torch.where(terminal.reshape(task.shape).bool(), u, capped)
            u = capped
        return self.task_weight * task + self.lam * u

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        task = tensordict.get(REWARD)
        tensordict.set(REWARD, self.shaped_reward(tensordict))
        tensordict.set(TASK_REWARD, task)
        return tensordict


def _checked(surrogate):
    if not isinstance(surrogate, TensorDictModuleBase):
        raise TypeError(f"surrogate={surrogate!r} is not allowed; allowed: a TensorDictModule writing u "
                        "(e.g. ExpectationModel(...).surrogate(), or as_surrogate(fn) for a function "
                        "(observation, action) -> u)")
    return surrogate


class _Function(torch.nn.Module):
    def __init__(self, fn: Callable[..., torch.Tensor]) -> None:
        super().__init__()
        self.fn = fn

    def forward(self, *args: torch.Tensor) -> torch.Tensor:
        return self.fn(*args)


def as_surrogate(fn: Callable[..., torch.Tensor], in_keys: tuple = ("observation", "action"),
                 out_key: str = SURROGATE) -> TensorDictModule:
    """A function ``(observation, action) -> u`` as the TensorDictModule :class:`ReshapedReward` takes."""
    return TensorDictModule(_Function(fn), in_keys=list(in_keys), out_keys=[out_key])


class EnsembleMeanSurrogate(TensorDictModuleBase):
    """``u = mean - pessimism * std`` over the members of a :class:`~eps_torchrl.modules.SurrogateReward`,
    computed through its TensorDict forward (its in_keys, its ``("surrogate", "loc")``) and
    written to ``out_key`` (``"surrogate_u"``, what :class:`ReshapedReward` stores).

    ``pessimism > 0`` (with several members) lowers ``u`` where the members disagree, i.e.
    away from the labelled data, where a policy would otherwise exploit the fit's errors.
    """

    def __init__(self, reward: TensorDictModuleBase, pessimism: float = 0.0, out_key: str = SURROGATE) -> None:
        if pessimism < 0:
            raise ValueError(f"pessimism={pessimism} is not allowed; allowed: >= 0")
        super().__init__()
        self.reward, self.pessimism = reward, float(pessimism)
        self.in_keys, self.out_keys = list(reward.in_keys), [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        members = self.reward(tensordict.select(*self.in_keys)).get(("surrogate", "loc"))  # [..., E]
        u = members.mean(-1)
        if self.pessimism > 0 and members.shape[-1] > 1:
            u = u - self.pessimism * members.std(-1)
        return tensordict.set(self.out_keys[0], u)


def ensemble_mean(reward_module, pessimism: float = 0.0
                  ) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """``(obs, action) -> mean - pessimism * std over members of u^_H`` for a SurrogateReward.

    ``pessimism > 0`` (with several members) lowers ``u`` where the members disagree, i.e.
    away from the labelled data, where a policy would otherwise exploit the fit's errors.
    """
    if pessimism < 0:
        raise ValueError(f"pessimism={pessimism} must be >= 0")

    def u(obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        members = reward_module.predict(obs, action)[0]
        if pessimism == 0 or members.shape[-1] == 1:
            return members.mean(-1)
        return members.mean(-1) - pessimism * members.std(-1)
    return u
