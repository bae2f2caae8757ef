"""Learners and policies as TensorDictModules."""

from eps_torchrl.modules.sac import make_sac_actor, make_sac_qvalue

__all__ = ["make_sac_actor", "make_sac_qvalue"]
