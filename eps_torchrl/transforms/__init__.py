"""Transforms: the reshaped reward computed at replay-buffer sample time."""

from eps_torchrl.transforms.lambda_schedule import DualLambda, LambdaSchedule
from eps_torchrl.transforms.reshaped_reward import (
    AffineRewardNormalizer,
    EnsembleMeanSurrogate,
    ReshapedReward,
    as_surrogate,
    ensemble_mean,
)

__all__ = ["AffineRewardNormalizer", "DualLambda", "EnsembleMeanSurrogate", "LambdaSchedule", "ReshapedReward",
           "as_surrogate", "ensemble_mean"]
