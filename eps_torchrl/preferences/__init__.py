"""Preference data: the persistent dataset of labelled segment pairs."""

from eps_torchrl.preferences.dataset import (
    PreferenceDataError,
    PreferenceDataset,
    stack_pairs,
)

__all__ = ["PreferenceDataError", "PreferenceDataset", "stack_pairs"]
