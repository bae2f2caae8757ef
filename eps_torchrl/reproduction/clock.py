"""The grid's own clock: how long a reproduction took over all its calls, stops included.

A grid that is stopped and rerun spends its time over several calls; the time of the last
call alone understates it, and a call that was killed never reports its own. ``GridClock``
keeps ``<out>/grid_clock.json`` with one entry per call (when it started and when it was last
seen alive, refreshed every ``every`` seconds from a daemon thread and written atomically),
so the total is the sum of the calls' spans, the work a stop threw away included (up to one
refresh interval of it). Hand-written: it is a few lines of bookkeeping no library keeps.
"""

from __future__ import annotations

import json
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from eps_torchrl.utils.atomic import atomic_write


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


class GridClock:
    """Times one call of the grid into ``path`` beside the earlier calls' entries.

    ``start()`` adds this call's entry and starts refreshing it; ``stop()`` writes it a last
    time. ``total_seconds`` sums every call's span.
    """

    def __init__(self, path: str | Path, every: float = 30.0, note: dict[str, Any] | None = None) -> None:
        if not every > 0:
            raise ValueError(f"every={every} is not allowed; allowed: a number of seconds > 0")
        self.path, self.every, self.note = Path(path), float(every), note or {}
        self.calls: list[dict[str, Any]] = self._read()
        self._t0 = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _read(self) -> list[dict[str, Any]]:
        if not self.path.is_file():
            return []
        try:
            calls = json.loads(self.path.read_text())["calls"]
        except (ValueError, KeyError, TypeError) as err:
            raise ValueError(f"{str(self.path)!r} is not a grid clock ({err}); move it away to start "
                             "a new one") from err
        return list(calls)

    @property
    def total_seconds(self) -> float:
        return round(sum(c["seconds"] for c in self.calls), 1)

    @property
    def cores(self) -> int | None:
        """The tasks the grid ran at once (:func:`calls_cores` of its calls)."""
        return calls_cores(self.calls)

    def start(self) -> GridClock:
        self._t0 = time.monotonic()
        self.calls.append({"started": _now(), "last_seen": _now(), "seconds": 0.0, **self.note})
        self._write()
        self._thread = threading.Thread(target=self._tick, daemon=True, name="grid-clock")
        self._thread.start()
        return self

    def _tick(self) -> None:
        while not self._stop.wait(self.every):
            self._write()

    def _write(self) -> None:
        # one writer at a time: start() writes before the thread starts, stop() after it joins
        self.calls[-1].update(last_seen=_now(), seconds=round(time.monotonic() - self._t0, 1))
        text = json.dumps({"calls": self.calls, "total_seconds": self.total_seconds}, indent=1) + "\n"
        atomic_write(self.path, lambda f: f.write(text.encode()))

    def stop(self) -> float:
        """Stops refreshing, writes this call's span and returns the grid's total seconds."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self._write()
        return self.total_seconds


def calls_cores(calls: list[dict[str, Any]]) -> int | None:
    """The tasks the grid ran at once, where every call of its clock ran as many (else None: the
    clock cannot be set against one floor; a clock from before calls recorded it gives None too)."""
    seen = {c.get("cores") for c in calls}
    return seen.pop() if len(seen) == 1 else None
