"""A block that draws random numbers without moving the generators the rest of a run draws from."""

from __future__ import annotations

import contextlib
import random
from collections.abc import Iterator

import numpy as np
import torch


@contextlib.contextmanager
def untouched_rng() -> Iterator[None]:
    """Runs the block under a copy of torch's (CPU), numpy's and Python's random state, restored
    after: measuring or logging inside it never changes what a run trains."""
    np_state, py_state = np.random.get_state(), random.getstate()
    try:
        with torch.random.fork_rng(devices=[]):
            yield
    finally:
        np.random.set_state(np_state)
        random.setstate(py_state)
