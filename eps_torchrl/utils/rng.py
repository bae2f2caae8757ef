"""A block that draws random numbers without moving the generators the rest of a run draws from."""

from __future__ import annotations

import contextlib
import random
from collections.abc import Iterator

import numpy as np
import torch


@contextlib.contextmanager
def untouched_rng() -> Iterator[None]:
    """Runs the block under a copy of torch's (CPU, and every CUDA device already in use),
    numpy's and Python's random state, restored after: measuring or logging inside it never
    changes what a run trains (a buffer on the GPU samples from the CUDA generator)."""
    np_state, py_state = np.random.get_state(), random.getstate()
    cuda = list(range(torch.cuda.device_count())) if torch.cuda.is_initialized() else []
    try:
        with torch.random.fork_rng(devices=cuda):
            yield
    finally:
        np.random.set_state(np_state)
        random.setstate(py_state)
