"""The observation range a network scales its input by: read from the env's spec, or given.

No default range: a learner sized for a 7x7 grid silently misscales any other domain, so a range
is always either read from a bounded observation spec or passed by the caller.
"""

from __future__ import annotations

import math

from torchrl.envs import EnvBase


def checked_range(obs_range: tuple[float, float] | None, what: str) -> tuple[float, float]:
    """``obs_range`` as floats, or a ValueError naming ``what`` needs one and how to get it."""
    if obs_range is None:
        raise ValueError(f"{what} needs obs_range=(low, high) of the observation; allowed: a finite pair "
                         "with low < high, e.g. eps_torchrl.modules.observation_range(env)")
    low, high = (float(v) for v in obs_range)
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ValueError(f"{what}: obs_range={tuple(obs_range)!r} is not allowed; allowed: finite low < high")
    return low, high


def observation_range(env: EnvBase, key: str = "observation") -> tuple[float, float]:
    """``(low, high)`` over the components of a bounded observation spec (the navigation grids:
    ``(0, size)``); a ValueError for an unbounded one, which needs the range passed by hand."""
    spec = env.observation_spec[key]
    space = getattr(spec, "space", None)
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    if low is None or high is None or not (low.isfinite().all() and high.isfinite().all()):
        raise ValueError(f"the env's {key!r} spec ({type(spec).__name__}) is not bounded; allowed: pass "
                         "obs_range=(low, high) by hand")
    return checked_range((low.min().item(), high.max().item()), "observation_range")
