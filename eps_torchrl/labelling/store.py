"""The label database: pending segment pairs, their clips, and every answer people give.

SQLite in WAL mode with ``synchronous=FULL``: each answer is one transaction committed
before the service acknowledges it, so a killed service loses nothing it acknowledged, and
several labellers (threads or processes) can read and write at once. A pair handed to a
person is leased to her for ``lease_s`` seconds, so others are given other pairs meanwhile,
and no pair ever gets more than ``answers_per_pair`` answers: the count is checked in the
transaction that records the answer. Pair tensors are kept
as ``.npz`` bytes read without pickle, so the database round-trips a
:class:`~eps_torchrl.preferences.PreferenceDataset` exactly.
"""

from __future__ import annotations

import io
import json
import math
import sqlite3
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from itertools import groupby
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from eps_torchrl.preferences.dataset import (
    PAIR_KEYS,
    PreferenceDataError,
    PreferenceDataset,
    check_pairs,
    key_name,
)

FORMAT_VERSION = 1
# What a person can answer and the label mu(1) each becomes (NaN: "can't tell", kept as skipped).
CHOICES = {"left": 1.0, "right": 0.0, "equal": 0.5, "cant_tell": math.nan}
MAX_ANNOTATOR_LENGTH = 64
MAX_ID = 2**63 - 1  # SQLite's INTEGER
LEASE_S = 300.0  # how long a pair handed to someone is kept from others (she is watching its clips)

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS pairs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    created REAL NOT NULL,
    source TEXT NOT NULL,
    clips TEXT NOT NULL,
    tensors BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS answers (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    pair_id INTEGER NOT NULL REFERENCES pairs(id),
    annotator TEXT NOT NULL,
    choice TEXT NOT NULL,
    created REAL NOT NULL,
    UNIQUE (pair_id, annotator)
);
CREATE TABLE IF NOT EXISTS leases (
    pair_id INTEGER NOT NULL REFERENCES pairs(id),
    annotator TEXT NOT NULL,
    expires REAL NOT NULL,
    PRIMARY KEY (pair_id, annotator)
);
"""


class LabelError(ValueError):
    """A request the store refuses; ``status`` is the HTTP code the service answers with."""

    def __init__(self, message: str, status: int = 400) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class Answer:
    """One stored answer (``id`` grows with every answer, so it is a cursor)."""

    id: int
    pair_id: int
    annotator: str
    choice: str
    created: float

    @property
    def label(self) -> float:
        return CHOICES[self.choice]


def _pair_to_bytes(pair: TensorDictBase) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **{key_name(k): pair.get(k).detach().cpu().to(torch.float32).numpy()
                     for k in PAIR_KEYS})
    return buf.getvalue()


def _pair_from_bytes(blob: bytes) -> dict[Any, torch.Tensor]:
    with np.load(io.BytesIO(blob), allow_pickle=False) as data:
        return {tuple(n.split(".")) if "." in n else n: torch.from_numpy(data[n]) for n in data.files}


def check_annotator(annotator: Any) -> str:
    """A labeller's name: a non-empty string of at most 64 printable characters."""
    if not isinstance(annotator, str) or not annotator.strip():
        raise LabelError(f"annotator={annotator!r} is not allowed; allowed: a non-empty name")
    if len(annotator) > MAX_ANNOTATOR_LENGTH or not annotator.isprintable():
        raise LabelError(f"annotator={annotator[:80]!r} is not allowed; allowed: up to "
                         f"{MAX_ANNOTATOR_LENGTH} printable characters")
    return annotator.strip()


class LabelStore:
    """Pending pairs and answers in one SQLite file (created on first use).

    Args:
        path: the database file.
        answers_per_pair: how many different people answer each pair (1: share the work;
            more: measure agreement); a further answer is refused.
        lease_s: seconds a pair handed to someone is held for her answer before it may go
            to another person.
    """

    def __init__(self, path: str | Path, answers_per_pair: int = 1, lease_s: float = LEASE_S) -> None:
        if isinstance(answers_per_pair, bool) or not isinstance(answers_per_pair, int) or answers_per_pair < 1:
            raise ValueError(f"answers_per_pair={answers_per_pair!r} is not allowed; allowed: an integer >= 1")
        if not (isinstance(lease_s, (int, float)) and math.isfinite(lease_s) and lease_s > 0):
            raise ValueError(f"lease_s={lease_s!r} is not allowed; allowed: a number of seconds > 0")
        self.path = Path(path)
        self.answers_per_pair = answers_per_pair
        self.lease_s = float(lease_s)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._connect() as db:
            db.executescript(SCHEMA)
            found = db.execute("SELECT value FROM meta WHERE key='format_version'").fetchone()
            if found is None:
                db.execute("INSERT INTO meta VALUES ('format_version', ?)", (str(FORMAT_VERSION),))
            elif int(found[0]) > FORMAT_VERSION:
                raise LabelError(f"label database {str(self.path)!r} has format version {found[0]}, "
                                 f"newer than this library's {FORMAT_VERSION}; upgrade eps_torchrl")

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        # One short-lived connection per operation: safe across the server's threads and
        # across processes; WAL lets readers and one writer proceed together.
        db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=FULL")
            db.execute("PRAGMA foreign_keys=ON")
            yield db
        finally:
            db.close()

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        """One write transaction (``BEGIN IMMEDIATE``): committed at the end, rolled back on error."""
        with self._connect() as db:
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
            except BaseException:
                db.execute("ROLLBACK")
                raise
            db.execute("COMMIT")

    # ------------------------------------------------------------------ metadata
    def set_meta(self, key: str, value: Any) -> None:
        with self._connect() as db:
            db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value)))

    def meta(self, key: str, default: Any = None) -> Any:
        with self._connect() as db:
            row = db.execute("SELECT value FROM meta WHERE key=?", (key,)).fetchone()
        return default if row is None else json.loads(row[0])

    # ------------------------------------------------------------------ pairs
    def add_pairs(self, pairs: TensorDictBase, clips: Sequence[dict[str, Any]],
                  source: str = "recipe") -> list[int]:
        """Stores pairs ``[n, 2, k]`` with one clip description per pair; returns their ids."""
        rows = self._pair_rows(pairs, clips, source)
        with self._transaction() as db:
            return self._insert_pairs(db, rows, int(pairs.shape[2]))

    def _pair_rows(self, pairs: TensorDictBase, clips: Sequence[dict[str, Any]], source: str) -> list[tuple]:
        """The rows of ``pairs`` for the pairs table, after checking them against the database."""
        check_pairs(pairs)
        if len(clips) != pairs.shape[0]:
            raise PreferenceDataError(f"{len(clips)} clips for {pairs.shape[0]} pairs")
        length = self.meta("segment_length")
        if length is not None and pairs.shape[2] != length:
            raise PreferenceDataError(
                f"segments of length {pairs.shape[2]} cannot join a database of length {length}")
        now = time.time()
        return [(now, source, json.dumps(clip), _pair_to_bytes(pairs[i])) for i, clip in enumerate(clips)]

    @staticmethod
    def _insert_pairs(db: sqlite3.Connection, rows: list[tuple], segment_length: int) -> list[int]:
        """Inserts pair rows inside the caller's transaction; their ids."""
        db.execute("INSERT OR IGNORE INTO meta VALUES ('segment_length', ?)", (json.dumps(segment_length),))
        first = db.execute("SELECT COALESCE(MAX(id), 0) FROM pairs").fetchone()[0] + 1
        db.executemany("INSERT INTO pairs (created, source, clips, tensors) VALUES (?, ?, ?, ?)", rows)
        return list(range(first, first + len(rows)))

    def pair_tensors(self, ids: Sequence[int]) -> TensorDict:
        """The stored pairs ``[len(ids), 2, k]`` in the order of ``ids``."""
        with self._connect() as db:
            found = {i: blob for i, blob in db.execute(
                f"SELECT id, tensors FROM pairs WHERE id IN ({','.join('?' * len(ids))})", list(ids))}
        missing = [i for i in ids if i not in found]
        if missing:
            raise LabelError(f"unknown pair id(s) {missing[:5]}", status=404)
        items = [_pair_from_bytes(found[i]) for i in ids]
        k = int(self.meta("segment_length"))
        out = TensorDict({}, batch_size=[len(ids), 2, k])
        for key in PAIR_KEYS:
            out.set(key, torch.stack([item[key] for item in items]))
        return out

    def next_pair(self, annotator: str) -> dict[str, Any] | None:
        """The pair to show this person, leased to her: the one she already holds, else the
        oldest she has not answered whose answers and others' live leases leave room."""
        annotator = check_annotator(annotator)
        now = time.time()
        with self._transaction() as db:
            db.execute("DELETE FROM leases WHERE expires <= ?", (now,))
            db.execute("""DELETE FROM leases WHERE pair_id IN (SELECT pair_id FROM answers
                          GROUP BY pair_id HAVING COUNT(*) >= ?)""", (self.answers_per_pair,))
            row = db.execute(
                """SELECT p.id, p.clips FROM leases l JOIN pairs p ON p.id = l.pair_id
                   WHERE l.annotator = ? ORDER BY p.id LIMIT 1""", (annotator,)).fetchone()
            if row is None:
                row = db.execute(
                    """SELECT p.id, p.clips FROM pairs p
                       WHERE NOT EXISTS (SELECT 1 FROM answers a WHERE a.pair_id = p.id AND a.annotator = ?)
                         AND (SELECT COUNT(*) FROM answers a WHERE a.pair_id = p.id)
                           + (SELECT COUNT(*) FROM leases l WHERE l.pair_id = p.id) < ?
                       ORDER BY p.id LIMIT 1""", (annotator, self.answers_per_pair)).fetchone()
            if row is not None:
                db.execute("INSERT OR REPLACE INTO leases VALUES (?, ?, ?)",
                           (row[0], annotator, now + self.lease_s))
        if row is None:
            return None
        return {"id": row[0], **json.loads(row[1])}

    def progress(self, annotator: str | None = None) -> dict[str, int]:
        """Pairs in all, pairs that still need answers, and answers in all / by ``annotator``."""
        with self._connect() as db:
            total = db.execute("SELECT COUNT(*) FROM pairs").fetchone()[0]
            open_pairs = db.execute(
                """SELECT COUNT(*) FROM pairs p WHERE
                   (SELECT COUNT(*) FROM answers a WHERE a.pair_id = p.id) < ?""",
                (self.answers_per_pair,)).fetchone()[0]
            answers = db.execute("SELECT COUNT(*) FROM answers").fetchone()[0]
            mine = 0 if annotator is None else db.execute(
                "SELECT COUNT(*) FROM answers WHERE annotator = ?", (annotator,)).fetchone()[0]
        return {"pairs": total, "open": open_pairs, "answers": answers, "mine": mine}

    # ------------------------------------------------------------------ answers
    def answer(self, pair_id: Any, annotator: Any, choice: Any) -> Answer:
        """Records one answer in its own transaction; refuses anything invalid, writing nothing."""
        if not isinstance(choice, str) or choice not in CHOICES:
            raise LabelError(f"choice={str(choice)[:40]!r} is not allowed; allowed: {list(CHOICES)}")
        annotator = check_annotator(annotator)
        if isinstance(pair_id, bool) or not isinstance(pair_id, int) or not 0 < pair_id <= MAX_ID:
            raise LabelError(f"pair_id={str(pair_id)[:40]!r} is not allowed; allowed: a positive integer "
                             "pair id")
        now = time.time()
        with self._transaction() as db:
            if db.execute("SELECT 1 FROM pairs WHERE id=?", (pair_id,)).fetchone() is None:
                raise LabelError(f"pair {pair_id} does not exist", status=404)
            given = db.execute("SELECT COUNT(*) FROM answers WHERE pair_id=? AND annotator<>?",
                               (pair_id, annotator)).fetchone()[0]
            if given >= self.answers_per_pair:
                raise LabelError(f"pair {pair_id} already has its {self.answers_per_pair} answer(s); "
                                 "ask /api/next for another", status=409)
            db.execute("DELETE FROM leases WHERE pair_id=? AND annotator=?", (pair_id, annotator))
            try:
                cur = db.execute(
                    "INSERT INTO answers (pair_id, annotator, choice, created) VALUES (?, ?, ?, ?)",
                    (pair_id, annotator, choice, now))
            except sqlite3.IntegrityError as err:
                raise LabelError(f"{annotator!r} has already answered pair {pair_id}",
                                 status=409) from err
        return Answer(int(cur.lastrowid), pair_id, annotator, choice, now)

    def answers(self, after: int = 0, pair_ids: Sequence[int] | None = None) -> list[Answer]:
        """Answers with ``id > after`` (optionally only for ``pair_ids``), oldest first."""
        query, args = "SELECT id, pair_id, annotator, choice, created FROM answers WHERE id > ?", [after]
        if pair_ids is not None:
            query += f" AND pair_id IN ({','.join('?' * len(pair_ids))})"
            args += list(pair_ids)
        with self._connect() as db:
            rows = db.execute(query + " ORDER BY id", args).fetchall()
        return [Answer(*row) for row in rows]

    # ------------------------------------------------------------------ datasets
    def to_dataset(self, answers: Sequence[Answer] | None = None) -> PreferenceDataset:
        """A PreferenceDataset of ``answers`` (default: all), one row per answer, in answer order."""
        answers = self.answers() if answers is None else list(answers)
        dataset = PreferenceDataset(self.meta("segment_length"))
        append_answers(dataset, self.pair_tensors([a.pair_id for a in answers]) if answers else None,
                       answers)
        return dataset

    def import_dataset(self, dataset: PreferenceDataset, clips: Sequence[dict[str, Any]],
                       with_answers: bool = True, source: str = "import",
                       meta: dict[str, Any] | None = None) -> list[int]:
        """Adds a dataset's pairs (and, by default, its answers with their annotators and times)
        and ``meta`` entries in one transaction: every row is checked first, so a refused
        dataset adds nothing and a retry does not duplicate pairs."""
        if dataset.pairs is None:
            raise PreferenceDataError("the dataset is empty")
        rows = self._pair_rows(dataset.pairs, clips, source)
        answers = []
        if with_answers:
            for row in range(len(dataset)):
                annotator = check_annotator(dataset.annotator_of(row))
                when = float(dataset.times[row])
                if not math.isfinite(when):
                    raise PreferenceDataError(f"row {row}: time {when} is not a finite number")
                answers.append((annotator, _choice_of(float(dataset.labels[row]), bool(dataset.skipped[row])),
                                when))
        with self._transaction() as db:
            ids = self._insert_pairs(db, rows, int(dataset.pairs.shape[2]))
            db.executemany("INSERT INTO answers (pair_id, annotator, choice, created) VALUES (?, ?, ?, ?)",
                           [(i, *answer) for i, answer in zip(ids, answers, strict=False)])  # none: pairs only
            for key, value in (meta or {}).items():
                db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value)))
        return ids


def _choice_of(label: float, skipped: bool) -> str:
    if skipped:
        return "cant_tell"
    for choice, value in CHOICES.items():
        if value == label:
            return choice
    raise PreferenceDataError(f"label {label} has no button; allowed: 1, 0, 0.5 or skipped")


def append_answers(dataset: PreferenceDataset, pairs: TensorDictBase | None,
                   answers: Sequence[Answer]) -> None:
    """Appends ``answers`` (row ``i`` answers ``pairs[i]``) keeping each one's annotator and time."""
    for who, group in groupby(range(len(answers)), key=lambda i: answers[i].annotator):
        run = list(group)  # one append per run of answers from the same person
        start, end = run[0], run[-1] + 1
        label = torch.tensor([answers[i].label for i in run])
        when = torch.tensor([answers[i].created for i in run], dtype=torch.float64)
        dataset.append(pairs[start:end], label, who, skipped=torch.isnan(label), when=when)
