"""``human=web`` / ``human=web_async``: a preference recipe's queries go to people.

:class:`WebLabeler` has the labeler interface of
:class:`~eps_torchrl.humans.SyntheticHuman` (``answer(pairs) -> PreferenceDataset``).
It stores each round's pairs in the label database the service shows, then returns every
answer that arrived since the last call: after waiting for the round (``wait=True``, up to
``timeout_s``) or at once (``wait=False``: training goes on and late answers join the next
round). Pairs left unanswered at a timeout stay open and are collected when answered.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tensordict import TensorDictBase

from eps_torchrl.labelling.server import LabellingServer
from eps_torchrl.labelling.store import LabelStore
from eps_torchrl.preferences.dataset import PreferenceDataset
from eps_torchrl.utils.atomic import atomic_write


class WebLabeler:
    """Asks the people behind a labelling service.

    Args:
        store: the label database the service reads.
        clips: turns pairs ``[n, 2, k]`` into the clip descriptions the page shows.
        wait: block each round until its pairs are answered (or ``timeout_s`` passes).
        timeout_s: the longest wait for one round.
        server: the service this labeler started (stopped by :meth:`close`), if any.
        poll_s: how often to look for new answers while waiting.
        announce: where the "please label at URL" lines go.
    """

    name = "web"

    def __init__(self, store: LabelStore, clips: Callable[[TensorDictBase], list[dict[str, Any]]],
                 wait: bool = True, timeout_s: float = 600.0, server: LabellingServer | None = None,
                 poll_s: float = 0.5, announce: Callable[[str], None] | None = None) -> None:
        if timeout_s < 0:
            raise ValueError(f"timeout_s={timeout_s} must be >= 0")
        self.store, self.clips, self.wait, self.timeout_s = store, clips, wait, timeout_s
        self.server, self.poll_s = server, poll_s
        self.announce = announce or (lambda line: print(line, file=sys.stderr, flush=True))
        self.cursor = 0  # id of the last answer already handed to the recipe

    def answer(self, pairs: TensorDictBase) -> PreferenceDataset:
        """Queues ``pairs`` for the people, then returns the answers that arrived since last time."""
        ids = self.store.add_pairs(pairs, self.clips(pairs))
        if self.wait:
            self._wait_for(ids)
        new = self.store.answers(after=self.cursor)
        if new:
            self.cursor = new[-1].id
        return self.store.to_dataset(new)

    def _wait_for(self, ids: list[int]) -> None:
        where = self.server.url if self.server is not None else f"the service on {self.store.path}"
        self.announce(f"waiting for answers to {len(ids)} pairs at {where} "
                      f"(timeout {self.timeout_s:.0f} s)")
        deadline = time.monotonic() + self.timeout_s
        while True:
            answered = {a.pair_id for a in self.store.answers(after=self.cursor, pair_ids=ids)}
            if len(answered) == len(ids):
                return
            if time.monotonic() >= deadline:
                self.announce(f"timeout: {len(answered)} of {len(ids)} pairs answered; training on "
                              "with those (the rest stay open and join a later round)")
                return
            time.sleep(self.poll_s)

    def state_dict(self) -> dict[str, Any]:
        return {"cursor": self.cursor}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.cursor = int(state["cursor"])

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None


def start_web_labeler(db: str | Path, background: bytes | None,
                      clips: Callable[[TensorDictBase], list[dict[str, Any]]], *, wait: bool,
                      timeout_s: float, host: str = "127.0.0.1", port: int = 8765,
                      token: str | None = None, answers_per_pair: int = 1, domain: str | None = None,
                      info_path: str | Path | None = None) -> WebLabeler:
    """Opens the database, starts the service in a thread and prints (and saves) its URL."""
    store = LabelStore(db, answers_per_pair=answers_per_pair)
    if domain is not None:
        store.set_meta("domain", domain)
    server = LabellingServer(store, background, host=host, port=port, token=token).start()
    labeler = WebLabeler(store, clips, wait=wait, timeout_s=timeout_s, server=server)
    labeler.announce(f"labelling service: open {server.url}")
    if info_path is not None:  # lets scripts and tests find a service started on port 0
        text = json.dumps({"url": server.url, "token": server.token, "db": str(db)}).encode()
        atomic_write(info_path, lambda f: f.write(text))
    return labeler
