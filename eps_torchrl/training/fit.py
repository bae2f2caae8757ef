"""The learners' fits, where they lived before the preference pipeline had its own package:
``eps_torchrl.preferences.fitting`` (imported from here too, so older scripts keep working)."""

from eps_torchrl.preferences.fitting import (
    LOG_T_HAT,
    bradley_terry_pair_logits,
    expectation_pair_logits,
    fit_dynamics,
    fit_reward,
    with_log_t_hat,
)

__all__ = ["LOG_T_HAT", "bradley_terry_pair_logits", "expectation_pair_logits", "fit_dynamics", "fit_reward",
           "with_log_t_hat"]
