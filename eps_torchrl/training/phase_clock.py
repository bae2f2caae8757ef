"""Where a training loop's time goes: wall-clock seconds summed by phase.

The grid is judged against its SAC-update floor. A group that records how long its SAC step
took beside its whole wall says, in the run itself, how far above that floor it trained and what
the rest went to (collection, preference rounds, sampling, evaluation, checkpoints).
Hand-written: ``torch.profiler`` records every operator (far more than a phase costs) and keeps
no totals across a resume; this is a few ``perf_counter`` sums, checkpointed with the group.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

# The phases of RunGroup.train, in loop order; "sac_step" is the floor the grid is measured against.
PHASES = ("collect", "store", "preferences", "sample", "sac_step", "write_back", "log_and_evaluate",
          "checkpoint")


class PhaseClock:
    """Seconds by phase: ``with clock("sac_step"): ...`` adds that block's wall time to its phase.

    On a GPU, time a phase that ends in a synchronising call (``.tolist()``, ``.item()``), or
    its kernels' time lands in whichever phase synchronises next.
    """

    def __init__(self, seconds: dict[str, float] | None = None) -> None:
        self.seconds: dict[str, float] = {p: 0.0 for p in PHASES}
        self.load_state_dict(seconds or {})

    @contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        if phase not in self.seconds:
            raise ValueError(f"phase={phase!r} is not allowed; allowed: {', '.join(PHASES)}")
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] += time.perf_counter() - start

    def split(self, wall_seconds: float) -> dict[str, float]:
        """Each phase's seconds (rounded to 0.01 s) and ``"other"``: the wall's remainder
        (progress bar, Python between the phases)."""
        out = {p: round(s, 2) for p, s in self.seconds.items()}
        out["other"] = round(max(wall_seconds - sum(self.seconds.values()), 0.0), 2)
        return out

    def state_dict(self) -> dict[str, float]:
        return dict(self.seconds)

    def load_state_dict(self, state: dict[str, float]) -> None:
        unknown = sorted(set(state) - set(PHASES))
        if unknown:
            raise ValueError(f"phase clock state has phases {unknown}; allowed: {', '.join(PHASES)}")
        self.seconds.update({p: float(s) for p, s in state.items()})
