"""Policy shaping (Griffith et al. 2013): act with ``pi ∝ pi_A × pi_H``.

For TanhNormal actors the product is taken on the Gaussians before the squash (a
precision-weighted Gaussian); for discrete actions it is the normalised product of the
probabilities. When the two modes disagree strongly the product is ill-posed (it lands
between them): that is the baseline's expected failure in D3, not a bug.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import TensorSpec
from torchrl.modules import ProbabilisticActor, TanhNormal


def product_of_gaussians(loc_a: torch.Tensor, scale_a: torch.Tensor, loc_h: torch.Tensor,
                         scale_h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The normalised product of two diagonal Gaussians: precision-weighted mean and scale."""
    prec_a, prec_h = scale_a.pow(-2), scale_h.pow(-2)
    prec = prec_a + prec_h
    return (loc_a * prec_a + loc_h * prec_h) / prec, prec.rsqrt()


def product_of_categoricals(logits_a: torch.Tensor, logits_h: torch.Tensor) -> torch.Tensor:
    """Log-probabilities of the normalised product of two categorical distributions."""
    return torch.log_softmax(torch.log_softmax(logits_a, -1) + torch.log_softmax(logits_h, -1), -1)


class _GaussianProduct(TensorDictModuleBase):
    """Runs both actors' parameter networks and writes the product's ``loc`` and ``scale``."""

    def __init__(self, actor_a: ProbabilisticActor, actor_h: ProbabilisticActor) -> None:
        super().__init__()
        self.params_a, self.params_h = actor_a.module[0], actor_h.module[0]
        self.in_keys = sorted(set(self.params_a.in_keys) | set(self.params_h.in_keys), key=str)
        self.out_keys = ["loc", "scale"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = self.params_a(tensordict.select(*self.params_a.in_keys).clone())
        h = self.params_h(tensordict.select(*self.params_h.in_keys).clone())
        loc, scale = product_of_gaussians(a["loc"], a["scale"], h["loc"], h["scale"])
        tensordict.set("loc", loc)
        tensordict.set("scale", scale)
        return tensordict


class PolicyShaping(ProbabilisticActor):
    """A TanhNormal policy acting with the product of two TanhNormal SAC-style actors.

    Args:
        actor_a: the agent's policy (SAC on ``r_A``).
        actor_h: the human-preference policy (DRLHP).
        action_spec: the bounded action spec both actors use.
    """

    def __init__(self, actor_a: ProbabilisticActor, actor_h: ProbabilisticActor,
                 action_spec: TensorSpec) -> None:
        super().__init__(
            _GaussianProduct(actor_a, actor_h), in_keys=["loc", "scale"], spec=action_spec,
            distribution_class=TanhNormal,
            distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
            default_interaction_type="random",
        )
