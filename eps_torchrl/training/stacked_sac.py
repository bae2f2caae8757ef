"""K runs' SAC updates as one: the members' parameters stacked ``[K, ...]``, one batched matmul per layer.

Each member is the recipe's ``SACUpdater`` (TorchRL ``SACLoss`` + Adam + Polyak). The stacked
step computes every member's own SACLoss (the same TanhNormal, critic target, actor and alpha
losses), sums them (so each member's gradient is exactly its own loss's) and takes one Adam
step over the stacked tensors (Adam is per element, so this equals K separate Adams).

Hand-written because TorchRL's ``SACLoss`` has no member dimension, and vmapping it fails here
(torch 2.13 / torchrl 0.14: its own inner vmap over the twin critics trips a functorch level
assertion, and TanhNormal's in-place noise refuses per-member randomness). The distribution
and the scale mapping are the library's own (TorchRL's ``TanhNormal``, tensordict's
``NormalParamExtractor``); only the batched matmuls and the loss arithmetic are written here.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor
from torchrl.modules import TanhNormal
from torchrl.objectives import SACLoss

from eps_torchrl.training.sac_update import SACUpdater

ACTOR = "actor_network_params.module.0.module.0."
QVALUE = "qvalue_network_params.module."
TARGET = "target_qvalue_network_params.module."
ADAM_KEYS = ("betas", "eps", "weight_decay", "amsgrad", "maximize", "lr")


class StackedSACError(ValueError):
    """The updaters cannot be stacked (different shapes, optimiser settings or loss kind)."""


class StackedSACUpdater:
    """One update step for K members at once; ``write_back`` puts member k's state into its updater.

    Args:
        updaters: the members' recipe updaters (continuous ``SACLoss``, same net sizes and
            optimiser settings); read once here, so resumed members stack with their Adam state.
        bf16: run the forward under CPU autocast to bfloat16 (weights and Adam stay fp32).
        fused_adam: PyTorch's fused Adam kernel, one pass per tensor (cheaper:
            ``benchmarks/stacked_sac_cost.py --fused``). It rounds differently
            in the last bit; ``False`` is the recipe's Adam exactly.
    """

    def __init__(self, updaters: Sequence[SACUpdater], bf16: bool = False, fused_adam: bool = False) -> None:
        if not updaters:
            raise StackedSACError("updaters is empty; give at least one SACUpdater")
        self.members, self.bf16 = len(updaters), bf16
        losses = [u.loss for u in updaters]
        for i, loss in enumerate(losses):
            if type(loss) is not SACLoss:
                raise StackedSACError(f"updater {i} has a {type(loss).__name__}; only SACLoss "
                                      "(continuous actions) stacks")
        self.names = [n for n, _ in losses[0].named_parameters()]
        self.params = {n: self._stack(losses, "named_parameters", n).requires_grad_() for n in self.names}
        self.targets = {n: self._stack(losses, "named_buffers", n) for n, _ in losses[0].named_buffers()
                        if n.startswith(TARGET) and ".mlp." in n}
        buffers = {n: self._stack(losses, "named_buffers", n) for n in (
            ACTOR + "centre", ACTOR + "half_range", QVALUE + "centre", QVALUE + "half_range")}
        self.actor_centre, self.actor_half = buffers[ACTOR + "centre"], buffers[ACTOR + "half_range"]
        self.q_centre, self.q_half = buffers[QVALUE + "centre"], buffers[QVALUE + "half_range"]
        self.gamma = torch.stack([loss.value_estimator.gamma.detach().clone() for loss in losses])
        self.target_entropy = torch.stack([loss.target_entropy.detach().clone() for loss in losses])
        self.layers = sorted({int(n.split(".mlp.")[1].split(".")[0]) for n in self.names if ".mlp." in n})
        self.extractor = _one(losses[0].actor_network, NormalParamExtractor)
        kwargs = losses[0].actor_network.module[1].distribution_kwargs
        self.low, self.high = kwargs["low"], kwargs["high"]
        self.tau = _same([1 - u.target.eps for u in updaters], "Polyak tau")
        group = {k: _same([u.optimizer.param_groups[0][k] for u in updaters], f"Adam {k}")
                 for k in ADAM_KEYS}
        self.optimizer = torch.optim.Adam(list(self.params.values()), fused=fused_adam or None, **group)
        self.polyak_pairs = ([self.targets[n] for n in self.targets],
                             [self.params[n.replace(TARGET, QVALUE)] for n in self.targets])
        self._stack_adam_state(updaters)

    # ------------------------------------------------------------------ stacking
    def _stack(self, losses: Sequence[SACLoss], kind: str, name: str) -> torch.Tensor:
        tensors = [dict(getattr(loss, kind)())[name].detach() for loss in losses]
        shapes = {tuple(t.shape) for t in tensors}
        if len(shapes) != 1:
            raise StackedSACError(f"{name} has shapes {sorted(shapes)} across members; all must match")
        return torch.stack(tensors).clone()

    def _stack_adam_state(self, updaters: Sequence[SACUpdater]) -> None:
        states = [u.optimizer.state_dict()["state"] for u in updaters]
        if not any(states):
            return
        if not all(len(s) == len(self.names) for s in states):
            raise StackedSACError("some members have Adam state and others none; resume all or none")
        steps = {float(s[i]["step"]) for s in states for i in range(len(self.names))}
        if len(steps) != 1:
            raise StackedSACError(f"members took different numbers of Adam steps {sorted(steps)}; "
                                  "stacked members must have updated in lockstep")
        for i, name in enumerate(self.names):
            self.optimizer.state[self.params[name]] = {
                "step": states[0][i]["step"].clone(),
                "exp_avg": torch.stack([s[i]["exp_avg"] for s in states]).clone(),
                "exp_avg_sq": torch.stack([s[i]["exp_avg_sq"] for s in states]).clone()}

    def write_back(self, k: int, updater: SACUpdater, optimizer_state: bool = True) -> None:
        """Copies member ``k``'s parameters and targets (and Adam state) into its own updater,
        whose actor is the member's acting policy; its ``state_dict`` is then a recipe checkpoint."""
        loss = updater.loss
        with torch.no_grad():
            for name, p in loss.named_parameters():
                p.copy_(self.params[name][k])
            for name, b in loss.named_buffers():
                if name in self.targets:
                    b.copy_(self.targets[name][k])
        if not optimizer_state or not self.optimizer.state:
            return
        state = updater.optimizer.state_dict()
        state["state"] = {}
        for i, name in enumerate(self.names):
            s = self.optimizer.state[self.params[name]]
            state["state"][i] = {"step": s["step"].clone(), "exp_avg": s["exp_avg"][k].clone(),
                                 "exp_avg_sq": s["exp_avg_sq"][k].clone()}
        updater.optimizer.load_state_dict(state)

    # ------------------------------------------------------------------ the nets
    def _mlp(self, prefix: str, weights: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """``x [M, N, in]`` through the stacked MLP whose layers are ``weights[prefix + "mlp.i.*"]``
        flattened to ``M`` members (``[K, 2, ...]`` critics become ``2K``)."""
        for j, i in enumerate(self.layers):
            w = weights[f"{prefix}mlp.{i}.weight"]
            b = weights[f"{prefix}mlp.{i}.bias"]
            w, b = w.reshape(-1, *w.shape[-2:]), b.reshape(-1, 1, b.shape[-1])
            x = torch.baddbmm(b, x, w.transpose(1, 2))
            if j < len(self.layers) - 1:
                x = torch.relu(x)
        return x

    def _policy(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action and its log-probability, ``[K, B, A]`` and ``[K, B]``."""
        x = (obs - self.actor_centre.view(-1, 1, 1)) / self.actor_half.view(-1, 1, 1)
        loc, scale = self.extractor(self._mlp(ACTOR, self.params, x).float())
        dist = TanhNormal(loc, scale, low=self.low, high=self.high)
        return dist.rsample_and_log_prob()

    def _critics(self, weights: dict[str, torch.Tensor], prefix: str, obs: torch.Tensor,
                 action: torch.Tensor) -> torch.Tensor:
        """Both critics of every member: ``[K, 2, B]``."""
        k, n = obs.shape[:2]
        x = (obs.unsqueeze(1) - self.q_centre.view(k, 2, 1, 1)) / self.q_half.view(k, 2, 1, 1)
        x = torch.cat((x, action.unsqueeze(1).expand(k, 2, n, action.shape[-1])), -1)
        return self._mlp(prefix, weights, x.reshape(2 * k, n, -1)).float().view(k, 2, n)

    # ------------------------------------------------------------------ the step
    def losses(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Summed loss and per-member metrics ``[K, len(METRIC_NAMES)]`` (SACLoss v2's order of draws)."""
        log_alpha = self.params["log_alpha"]
        alpha = log_alpha.detach().exp()
        with torch.no_grad():
            next_action, next_logp = self._policy(batch["next_obs"])
            next_q = self._critics(self.targets, TARGET, batch["next_obs"], next_action)
            next_value = (next_q - alpha.view(-1, 1, 1) * next_logp.unsqueeze(1)).min(1).values
            target = batch["reward"] + self.gamma.view(-1, 1) * (~batch["terminated"]) * next_value
        pred = self._critics(self.params, QVALUE, batch["obs"], batch["action"])
        loss_q = (pred - target.unsqueeze(1)).pow(2).sum(1).mean(-1)
        action, logp = self._policy(batch["obs"])
        frozen = {n: p.detach() for n, p in self.params.items()}
        q_pi = self._critics(frozen, QVALUE, batch["obs"], action).min(1).values
        loss_actor = (alpha.view(-1, 1) * logp - q_pi).mean(-1)
        loss_alpha = (-log_alpha.view(-1, 1) * (logp.detach() + self.target_entropy.view(-1, 1))).mean(-1)
        metrics = torch.stack([loss_actor.detach(), loss_q.detach(), loss_alpha.detach(), alpha,
                               -logp.detach().mean(-1)], -1)
        return (loss_actor + loss_q + loss_alpha).sum(), metrics

    def __call__(self, batches: Sequence[TensorDictBase]) -> torch.Tensor:
        """One update of every member on its own sampled batch; returns metrics ``[K, 5]``."""
        if len(batches) != self.members:
            raise StackedSACError(f"got {len(batches)} batches for {self.members} members")
        self.optimizer.zero_grad(set_to_none=True)
        device_type = self.params["log_alpha"].device.type
        with torch.autocast(device_type, dtype=torch.bfloat16, enabled=self.bf16):
            total, metrics = self.losses(stack_batches(batches))
        total.backward()
        self.optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(*self.polyak_pairs, self.tau)
        return metrics


class FusedSACUpdater:
    """The fast SAC step of one run: TorchRL ``SACLoss``'s losses as one batched step with fused Adam.

    It is the stacked step (``StackedSACUpdater``) of a group of one (``sac.updater=stacked``).
    The same SACLoss maths as the recipe's ``SACUpdater`` (without fused Adam, bit for bit where
    BLAS takes the same kernels for its batched matmuls, as on the Xeons here, and to float
    rounding on an AMD EPYC), in batched matmuls with PyTorch's fused Adam, which is cheaper per
    update than TorchRL's SACLoss (``benchmarks/sac_update.py`` measures by how much).
    ``inner`` stays the run's ``SACUpdater``: its actor is the acting policy (``sync`` copies
    the step's weights into it) and its ``state_dict`` is the checkpoint, so checkpoints are
    the recipe's own.
    ``presample``: the trainer draws a batch's updates in one buffer call (``sample_batches``).
    ``bf16``: the forward in bfloat16 autocast (``sac.bf16``), a speed-up only on CPUs with bf16
    instructions.
    """

    presample = True

    def __init__(self, updater: SACUpdater, fused_adam: bool = True, bf16: bool = False) -> None:
        self.inner, self.fused_adam, self.bf16 = updater, fused_adam, bf16
        self.loss = updater.loss
        self.stacked = StackedSACUpdater([updater], bf16=bf16, fused_adam=fused_adam)

    def __call__(self, batch: TensorDictBase) -> torch.Tensor:
        """One update; the detached metrics in the order of ``METRIC_NAMES``."""
        return self.stacked([batch])[0]

    def sync(self) -> None:
        """Copies the step's weights and targets into ``inner`` (the acting policy follows)."""
        self.stacked.write_back(0, self.inner, optimizer_state=False)

    def state_dict(self) -> dict:
        self.stacked.write_back(0, self.inner)
        return self.inner.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.inner.load_state_dict(state)
        self.stacked = StackedSACUpdater([self.inner], bf16=self.bf16, fused_adam=self.fused_adam)


def stack_batches(batches: Sequence[TensorDictBase]) -> dict[str, torch.Tensor]:
    """The members' sampled batches as ``[K, B, ...]`` tensors."""
    def get(key):
        return torch.stack([b.get(key) for b in batches])
    return {"obs": get("observation"), "action": get("action"),
            "next_obs": get(("next", "observation")), "reward": get(("next", "reward"))[..., 0],
            "terminated": get(("next", "terminated"))[..., 0]}


def _one(module: torch.nn.Module, kind: type) -> torch.nn.Module:
    found = [m for m in module.modules() if isinstance(m, kind)]
    if len(found) != 1:
        raise StackedSACError(f"the actor has {len(found)} {kind.__name__} modules; expected one")
    return found[0]


def _same(values: list, what: str):
    if any(v != values[0] for v in values):
        raise StackedSACError(f"{what} differs across members ({values}); stacked members must share it")
    return values[0]

