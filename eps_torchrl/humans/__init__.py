"""Synthetic humans: believed dynamics T_H, reward R_H, and labelers with irrationalities."""

from eps_torchrl.humans.belief import BeliefMotion, gaussian_kl, region_distance
from eps_torchrl.humans.functional import FunctionalHuman
from eps_torchrl.humans.synthetic import (
    LabelerSettings,
    SyntheticHuman,
    make_belief,
    make_human,
)

__all__ = [
    "BeliefMotion", "FunctionalHuman", "LabelerSettings", "SyntheticHuman", "gaussian_kl", "make_belief",
    "make_human", "region_distance",
]
