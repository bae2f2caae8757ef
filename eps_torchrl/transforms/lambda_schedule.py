"""Lambda over training: constant; warmed up from 0, so the agent finds the goal under the task
reward before her expected cost weighs in (a step that risks the pit costs ``lam`` times its
expected fall in ``u_H``, which at a high ``lam`` can keep an agent from ever exploring past it);
or a dual variable held to a return budget (:class:`DualLambda`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

SCHEDULES = ("constant", "warmup", "auto")
SHAPES = ("linear", "cosine")


@dataclass(frozen=True)
class LambdaSchedule:
    """``lam`` at a number of collected frames: ``lam`` throughout (``constant``), or rising from
    0 at frame 0 to ``lam`` at frame ``warmup`` (``warmup``), along a line or a half cosine.
    (``auto`` is :class:`DualLambda`'s; here it holds ``lam``, its starting value.)"""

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
        if self.kind != "warmup" and self.warmup != 0:
            raise ValueError(f"lam_warmup={self.warmup} does nothing with lam_schedule={self.kind}; allowed: "
                             "lam_schedule=warmup, or lam_warmup=0")

    def __call__(self, frames: int) -> float:
        if self.kind != "warmup" or frames >= self.warmup:
            return float(self.lam)
        t = max(frames, 0) / self.warmup
        rise = t if self.shape == "linear" else 0.5 * (1.0 - math.cos(math.pi * t))
        return float(self.lam) * rise


def check_hold(hold_evals: int, hold_success: float) -> None:
    """Refuses a hold :class:`DualLambda` could never end, or ends at once, naming the values."""
    if not (int(hold_evals) == hold_evals >= 1 and 0 < hold_success <= 1):
        raise ValueError(f"lam_hold_evals={hold_evals}, lam_hold_success={hold_success} are not allowed; "
                         "allowed: a whole number of evaluations >= 1 and a success rate in (0, 1]")


class DualLambda:
    """Lambda as a dual variable held to a return budget (``lam_schedule=auto``).

    The user gives up at most ``budget`` of a reference return ``reference`` (SAC's, on the
    same evaluation episodes) for explicability: maximise her ``u_H`` subject to the task
    return ``J >= (1 - budget) * reference``. With multiplier ``mu`` on that constraint, the
    Lagrangian's policy maximises ``J + (1 / mu) * u_H``, so ``lam = 1 / mu``: it falls while
    the constraint is violated and rises while it holds, as SAC adapts its temperature to an
    entropy target. Each :meth:`observe` of an evaluation's return is one step of
    ``log lam += rate * clip(slack / (budget * |reference|), -1, 1)``, ``slack = J - target``:
    at most a factor ``e ** rate`` per evaluation, within ``[lam_min, lam_max]``.

    Lambda holds at its start until the agent has learned the task: until ``hold_evals``
    evaluations in a row succeed at least ``hold_success`` of the time. Before that, a return
    below the target says the task is not learned yet, not that lambda costs too much: letting
    lambda fall then settles the route under the task reward alone, which a late rise does not
    undo, and early learning comes in bursts (a run at the goal in every episode at one
    evaluation and in none two evaluations later). Holding until the target itself is met would never
    lower a lambda whose route already costs more than the budget. (All three measured on D1
    and D4, see the library's notes; ``hold_evals=1, hold_success=0.5`` is the earlier rule.)
    Written by hand: TorchRL adapts SAC's temperature inside its loss, not a reward weight.
    """

    def __init__(self, lam: float, budget: float, reference: float, rate: float = 0.5,
                 lam_min: float = 0.01, lam_max: float = 10.0, hold_evals: int = 3,
                 hold_success: float = 0.9) -> None:
        if not 0 < budget < 1:
            raise ValueError(f"lam_budget={budget} is not allowed; allowed: a share of the reference return "
                             "in (0, 1), e.g. 0.03")
        if not reference > 0:
            raise ValueError(f"the reference return {reference} is not allowed for lam_schedule=auto; allowed: "
                             "a SAC run (compare.sac_run) whose evaluation return is > 0")
        if not (rate > 0 and 0 < lam_min <= lam_max):
            raise ValueError(f"rate={rate}, lam_min={lam_min}, lam_max={lam_max} are not allowed; allowed: "
                             "rate > 0 and 0 < lam_min <= lam_max")
        check_hold(hold_evals, hold_success)
        self.budget, self.reference, self.rate = float(budget), float(reference), float(rate)
        self.hold_evals, self.hold_success = int(hold_evals), float(hold_success)
        self.lam_min, self.lam_max = float(lam_min), float(lam_max)
        self.lam = min(max(float(lam), self.lam_min), self.lam_max)
        self.learned = False  # whether the task has been learned (the dual steps from then on)
        self.streak = 0  # evaluations in a row at hold_success or better, while held

    @property
    def target(self) -> float:
        """The return the policy must keep: ``(1 - budget) * reference``."""
        return (1.0 - self.budget) * self.reference

    def __call__(self, frames: int) -> float:
        return self.lam

    def observe(self, task_return: float, success_rate: float = 1.0) -> dict[str, float]:
        """One dual step from an evaluation's mean task return (none while lambda holds, see the
        class); what it saw."""
        slack = task_return - self.target
        self.streak = self.streak + 1 if success_rate >= self.hold_success else 0
        self.learned = self.learned or self.streak >= self.hold_evals
        if self.learned:  # from the evaluation that ends the hold on
            step = self.rate * max(-1.0, min(1.0, slack / (self.budget * abs(self.reference))))
            self.lam = min(max(self.lam * math.exp(step), self.lam_min), self.lam_max)
        return {"lam_target_return": self.target, "lam_slack": slack, "lam_held": float(not self.learned)}

    def state_dict(self) -> dict[str, float | bool]:
        return {"lam": self.lam, "learned": self.learned, "streak": self.streak}

    def load_state_dict(self, state: dict[str, float | bool]) -> None:
        self.lam, self.learned = float(state["lam"]), bool(state.get("learned", True))
        self.streak = int(state.get("streak", 0))
