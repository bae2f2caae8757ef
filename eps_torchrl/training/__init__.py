"""The training loop's parts, the SAC steps, the factories the recipes share, checkpoints and loggers."""

from eps_torchrl.training.loop import Evaluator, LoopSettings, MetricLog, Run
from eps_torchrl.training.sac_update import METRIC_NAMES, SACUpdater, make_sac_loss
from eps_torchrl.training.stacked_sac import FusedSACUpdater, StackedSACUpdater

__all__ = ["METRIC_NAMES", "Evaluator", "FusedSACUpdater", "LoopSettings", "MetricLog", "Run", "SACUpdater",
           "StackedSACUpdater", "make_sac_loss"]
