"""Transforms: the reshaped reward computed at replay-buffer sample time."""

from eps_torchrl.transforms.reshaped_reward import (
    AffineRewardNormalizer,
    ReshapedReward,
    ensemble_mean,
)

__all__ = ["AffineRewardNormalizer", "ReshapedReward", "ensemble_mean"]
