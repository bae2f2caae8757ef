"""What this CPU is, and whether bfloat16 matmuls pay on it.

bf16 autocast is a speed-up only where the CPU multiplies bf16 natively (AMX or AVX512-BF16);
without those instructions torch emulates bf16 and the same matmuls run several times slower
than in fp32 (the docs' performance page gives the measurements). So ``--bf16`` means
``auto``: bf16 where it is native, fp32 elsewhere. Hand-written: torch reports its kernels' ISA level
(``torch.backends.cpu.get_cpu_capability``) but not whether the CPU has bf16 instructions.
"""

from __future__ import annotations

import os
import platform
import warnings
from pathlib import Path

import torch

BF16_MODES = ("auto", "on", "off")
NATIVE_BF16_FLAGS = ("amx_bf16", "avx512_bf16")  # /proc/cpuinfo names of the instructions


def _cpuinfo(path: Path = Path("/proc/cpuinfo")) -> dict[str, str]:
    """The first processor's fields of ``/proc/cpuinfo`` (empty where there is none)."""
    try:
        text = path.read_text()
    except OSError:
        return {}
    fields: dict[str, str] = {}
    for line in text.split("\n\n")[0].splitlines():
        key, sep, value = line.partition(":")
        if sep:
            fields[key.strip()] = value.strip()
    return fields


def _flags(info: dict[str, str]) -> frozenset[str]:
    return frozenset(info.get("flags", "").split())


def cpu_flags(path: Path = Path("/proc/cpuinfo")) -> frozenset[str]:
    """The CPU's feature flags as Linux names them (empty off Linux)."""
    return _flags(_cpuinfo(path))


def native_bf16(flags: frozenset[str] | None = None) -> bool:
    """Whether the CPU has bf16 matmul instructions (AMX-BF16 or AVX512-BF16)."""
    flags = cpu_flags() if flags is None else flags
    return any(f in flags for f in NATIVE_BF16_FLAGS)


def check_bf16_mode(mode: str) -> str:
    """``mode`` if it is one of ``BF16_MODES``; else an error that names it."""
    if mode not in BF16_MODES:
        raise ValueError(f"bf16={mode!r} is not allowed; allowed: {', '.join(BF16_MODES)}")
    return mode


def resolve_bf16(mode: str, flags: frozenset[str] | None = None) -> bool:
    """``--bf16``'s mode as a yes or no: ``on``, ``off``, or ``auto`` (on where bf16 is native)."""
    check_bf16_mode(mode)
    return mode == "on" or (mode == "auto" and native_bf16(flags))


def warn_if_bf16_is_slow(bf16: bool, stacklevel: int = 3) -> None:
    """Warns when bf16 autocast is asked for on a CPU without bf16 instructions, where it is slower."""
    if bf16 and not native_bf16():
        warnings.warn("bf16=True on a CPU without bf16 instructions (no amx_bf16 or avx512_bf16): "
                      "bf16 autocast will be slower than fp32 here, since torch emulates it; "
                      "bf16 'auto' avoids it", stacklevel=stacklevel)


def usable_cores() -> int:
    """The cores this process may run on (its affinity, e.g. under ``taskset``; else all)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows: no affinity call
        return os.cpu_count() or 1


def cpu_record(path: Path = Path("/proc/cpuinfo")) -> dict[str, object]:
    """What a timing was measured on: model, cores, torch's kernel level and native bf16."""
    info = _cpuinfo(path)
    return {"model": info.get("model name") or platform.processor() or platform.machine(),
            "cores": os.cpu_count(), "torch_capability": torch.backends.cpu.get_cpu_capability(),
            "native_bf16": native_bf16(_flags(info))}
