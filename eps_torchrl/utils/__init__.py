"""Small helpers shared across the package."""

from eps_torchrl.utils.atomic import atomic_write
from eps_torchrl.utils.cpu import cpu_record, native_bf16, resolve_bf16
from eps_torchrl.utils.heap import keep_freed_memory, peak_resident_mb

__all__ = ["atomic_write", "cpu_record", "keep_freed_memory", "native_bf16", "peak_resident_mb",
           "resolve_bf16"]
