"""The training loop shared by every recipe, its SAC update, checkpoints and loggers."""

from eps_torchrl.training.sac_update import METRIC_NAMES, SACUpdater, make_sac_loss

__all__ = ["METRIC_NAMES", "SACUpdater", "make_sac_loss"]
