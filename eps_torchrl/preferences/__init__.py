"""The preference pipeline in stages: segment pairs, selectors, the dataset, the models, the learner."""

from eps_torchrl.preferences.dataset import (
    PreferenceDataError,
    PreferenceDataset,
    stack_pairs,
)
from eps_torchrl.preferences.fitting import bradley_terry_pair_logits, expectation_pair_logits
from eps_torchrl.preferences.learner import (
    Labeler,
    PreferenceLearner,
    QueryRound,
    QuerySchedule,
    SegmentSampler,
)
from eps_torchrl.preferences.preference_model import (
    BradleyTerryModel,
    ExpectationModel,
    PreferenceModel,
    PreferenceModelError,
    RewardFitter,
    make_preference_model,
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
    "BradleyTerryModel", "DisagreementSelector", "EntropySelector", "ExpectationModel", "Labeler",
    "PreferenceDataError", "PreferenceDataset", "PreferenceLearner", "PreferenceModel", "PreferenceModelError",
    "QueryRound", "QuerySchedule", "QuerySelector", "RewardFitter", "SegmentSampler", "UniformSelector",
    "bradley_terry_pair_logits", "expectation_pair_logits", "make_preference_model", "make_selector",
    "recent_segment_buffer", "sample_pairs", "segment_buffer", "stack_pairs",
]
