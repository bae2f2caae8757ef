"""Learners and policies as TensorDictModules."""

from eps_torchrl.modules.ensemble import EnsembleMLP, StackedLinear
from eps_torchrl.modules.learners import GaussianDynamics, SurrogateReward
from eps_torchrl.modules.policy_shaping import (
    PolicyShaping,
    product_of_categoricals,
    product_of_gaussians,
)
from eps_torchrl.modules.ranges import observation_range
from eps_torchrl.modules.sac import make_sac_actor, make_sac_qvalue

__all__ = [
    "EnsembleMLP", "GaussianDynamics", "PolicyShaping", "StackedLinear", "SurrogateReward",
    "make_sac_actor", "make_sac_qvalue", "observation_range", "product_of_categoricals",
    "product_of_gaussians",
]
