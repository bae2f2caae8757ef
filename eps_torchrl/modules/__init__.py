"""Learners and policies as TensorDictModules."""

from eps_torchrl.modules.ensemble import EnsembleMLP, StackedLinear
from eps_torchrl.modules.learners import GaussianDynamics, SurrogateReward
from eps_torchrl.modules.sac import make_sac_actor, make_sac_qvalue

__all__ = [
    "EnsembleMLP", "GaussianDynamics", "StackedLinear", "SurrogateReward", "make_sac_actor",
    "make_sac_qvalue",
]
