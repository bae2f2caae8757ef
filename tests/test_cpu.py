"""What the CPU is, and whether bf16 is used (``--bf16 auto``): read from /proc/cpuinfo's fields."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from eps_torchrl.utils.cpu import cpu_flags, cpu_record, native_bf16, resolve_bf16, usable_cores

SKYLAKE = "fpu vme sse sse2 avx avx2 fma avx512f avx512dq avx512bw avx512vl"
SAPPHIRE = SKYLAKE + " avx512_bf16 amx_bf16 amx_tile amx_int8"


def cpuinfo(tmp_path: Path, flags: str, model: str = "Intel(R) Xeon(R) Processor @ 2.00GHz") -> Path:
    """Two processors, as /proc/cpuinfo lists them; only the first is read."""
    one = f"processor\t: 0\nmodel name\t: {model}\nflags\t\t: {flags}\n"
    path = tmp_path / "cpuinfo"
    path.write_text(one + "\n" + one.replace(": 0", ": 1").replace(flags, "other") + "\n")
    return path


def test_bf16_is_native_only_with_bf16_instructions(tmp_path: Path) -> None:
    assert not native_bf16(cpu_flags(cpuinfo(tmp_path, SKYLAKE)))
    assert native_bf16(cpu_flags(cpuinfo(tmp_path, SAPPHIRE)))
    assert native_bf16(frozenset({"avx512_bf16"})) and native_bf16(frozenset({"amx_bf16"}))
    assert cpu_flags(tmp_path / "missing") == frozenset()  # no /proc/cpuinfo (macOS, Windows)


def test_the_bf16_modes(tmp_path: Path) -> None:
    old, new = cpu_flags(cpuinfo(tmp_path, SKYLAKE)), frozenset(SAPPHIRE.split())
    assert [resolve_bf16(m, old) for m in ("auto", "on", "off")] == [False, True, False]
    assert [resolve_bf16(m, new) for m in ("auto", "on", "off")] == [True, True, False]
    with pytest.raises(ValueError, match=r"bf16='yes' is not allowed; allowed: auto, on, off"):
        resolve_bf16("yes", new)


def test_the_cpu_record_names_the_machine(tmp_path: Path) -> None:
    record = cpu_record(cpuinfo(tmp_path, SAPPHIRE, model="Xeon Platinum 8481C"))
    assert record["model"] == "Xeon Platinum 8481C" and record["native_bf16"] is True
    assert record["cores"] >= 1 and isinstance(record["torch_capability"], str)
    here = cpu_record()
    assert isinstance(here["model"], str) and here["model"]
    assert here["native_bf16"] is native_bf16()


def test_usable_cores_follow_the_affinity() -> None:
    assert 1 <= usable_cores() <= (os.cpu_count() or 1)
    if hasattr(os, "sched_setaffinity"):
        before = os.sched_getaffinity(0)
        try:
            os.sched_setaffinity(0, {min(before)})  # as under taskset -c
            assert usable_cores() == 1
        finally:
            os.sched_setaffinity(0, before)
