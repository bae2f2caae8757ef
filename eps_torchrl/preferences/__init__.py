"""Preference data: queries from the replay buffer, selectors, the persistent dataset, the models."""

from eps_torchrl.preferences.dataset import (
    PreferenceDataError,
    PreferenceDataset,
    stack_pairs,
)
from eps_torchrl.preferences.queries import (
    DisagreementSelector,
    EntropySelector,
    QuerySelector,
    UniformSelector,
    make_selector,
    recent_segment_buffer,
    sample_pairs,
    segment_buffer,
)

__all__ = [
    "DisagreementSelector", "EntropySelector", "PreferenceDataError", "PreferenceDataset",
    "QuerySelector", "UniformSelector", "make_selector", "recent_segment_buffer", "sample_pairs",
    "segment_buffer", "stack_pairs",
]
