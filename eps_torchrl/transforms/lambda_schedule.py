"""Lambda over training: constant, or warmed up from 0 so the agent finds the goal under the task
reward before her expected cost weighs in (a step that risks the pit costs ``lam`` times its
expected fall in ``u_H``, which at a high ``lam`` can keep an agent from ever exploring past it)."""

from __future__ import annotations

import math
from dataclasses import dataclass

SCHEDULES = ("constant", "warmup")
SHAPES = ("linear", "cosine")


@dataclass(frozen=True)
class LambdaSchedule:
    """``lam`` at a number of collected frames: ``lam`` throughout (``constant``), or rising from
    0 at frame 0 to ``lam`` at frame ``warmup`` (``warmup``), along a line or a half cosine."""

    lam: float
    kind: str = "constant"
    warmup: int = 0
    shape: str = "linear"

    def __post_init__(self) -> None:
        if not self.lam >= 0:
            raise ValueError(f"lam={self.lam} is not allowed; allowed: lambda >= 0")
        if self.kind not in SCHEDULES:
            raise ValueError(f"lam_schedule={self.kind!r} is not allowed; allowed: {list(SCHEDULES)}")
        if self.shape not in SHAPES:
            raise ValueError(f"lam_warmup_shape={self.shape!r} is not allowed; allowed: {list(SHAPES)}")
        if self.kind == "warmup" and self.warmup < 1:
            raise ValueError(f"lam_warmup={self.warmup} is not allowed with lam_schedule=warmup; allowed: "
                             "the warm-up's length in frames, >= 1")
        if self.kind == "constant" and self.warmup != 0:
            raise ValueError(f"lam_warmup={self.warmup} does nothing with lam_schedule=constant; allowed: "
                             "lam_schedule=warmup, or lam_warmup=0")

    def __call__(self, frames: int) -> float:
        if self.kind == "constant" or frames >= self.warmup:
            return float(self.lam)
        t = max(frames, 0) / self.warmup
        rise = t if self.shape == "linear" else 0.5 * (1.0 - math.cos(math.pi * t))
        return float(self.lam) * rise
