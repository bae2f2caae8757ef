"""keep_freed_memory: freed tensor memory stays mapped, so reallocating it does not page-fault;
peak_resident_mb: the peak a run reports in eval.json."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

from eps_torchrl.utils import keep_freed_memory, peak_resident_mb

# Ten 2.6 MB tensors freed together, 20 times; the minor page faults of those steps are printed.
# glibc's own thresholds move with the allocation history (a fresh process here faulted 126,000
# pages one time and none the next), so both arms first set the 128 KB thresholds glibc starts
# with, under which every chunk is unmapped on free and faulted in again; "keep" then calls
# keep_freed_memory(), which must undo that.
FAULTS = """
import ctypes, resource, sys
import torch
from eps_torchrl.utils.heap import M_MMAP_THRESHOLD, M_TRIM_THRESHOLD, keep_freed_memory
libc = ctypes.CDLL("libc.so.6")
libc.mallopt(M_TRIM_THRESHOLD, 128 * 1024)
libc.mallopt(M_MMAP_THRESHOLD, 128 * 1024)
applied = keep_freed_memory() if sys.argv[1] == "keep" else False
def step():
    held = [torch.empty(650_000).fill_(1.0) for _ in range(10)]
    del held
for _ in range(5):
    step()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    step()
print(applied, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""

glibc = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt only")


def faults(arm: str) -> tuple[str, int]:
    out = subprocess.run([sys.executable, "-c", FAULTS, arm], capture_output=True, text=True,
                         check=True).stdout.split()
    return out[0], int(out[1])


@glibc
def test_freed_tensors_are_reused_without_page_faults() -> None:
    default, kept = faults("default"), faults("keep")
    assert default[0] == "False" and kept[0] == "True"
    # 20 steps x 10 chunks of 2.6 MB: 127,000 faults here in 4 KB pages; at least one a chunk
    # even where transparent huge pages back them.
    assert default[1] >= 200
    assert kept[1] < 100 and kept[1] * 50 < default[1]


@glibc
def test_it_can_be_called_again() -> None:
    assert keep_freed_memory() and keep_freed_memory()


# The resident size now (Linux's VmRSS) and the peak after touching 1 GiB more (fill_ writes every
# page). The peak is a high-water mark, so importing torch may have set it above the resident size
# now; 1 GiB more is far above any such transient, and the peak must then be now + 1 GiB.
PEAK = """
import torch
from eps_torchrl.utils import peak_resident_mb
def resident_mb():
    line = next(x for x in open("/proc/self/status") if x.startswith("VmRSS:"))
    return int(line.split()[1]) / 1024
now = resident_mb()
held = torch.empty(256 * 2**20).fill_(1.0)
print(now, peak_resident_mb())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/status")
def test_peak_resident_counts_touched_memory_in_mib() -> None:
    now, peak = map(float, subprocess.run([sys.executable, "-c", PEAK], capture_output=True,
                                          text=True, check=True).stdout.split())
    assert now > 50  # MiB: torch alone holds tens of them
    assert peak - now == pytest.approx(1024, abs=64)  # MiB, not KiB or bytes
    assert peak_resident_mb() > 50  # this process has imported torch too
