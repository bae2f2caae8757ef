"""Small helpers shared across the package."""

from eps_torchrl.utils.atomic import atomic_write
from eps_torchrl.utils.heap import keep_freed_memory, peak_resident_mb

__all__ = ["atomic_write", "keep_freed_memory", "peak_resident_mb"]
