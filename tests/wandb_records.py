"""Reads an offline W&B run's records back (its ``run-*.wandb`` file), for tests.

wandb 0.32 keeps no Python reader of its own files, so this is written by hand: the file is a
7-byte header (``:W&B``, magic 0xBEE1, version 0) and then LevelDB's log format, 32 KiB blocks
of chunks each headed by a CRC (4 bytes), a length (2) and a type (1: full, 2: first,
3: middle, 4: last), holding ``wandb_internal_pb2.Record`` protobufs.
"""

from __future__ import annotations

import struct
from pathlib import Path

from wandb.proto import wandb_internal_pb2 as pb

BLOCK = 32 * 1024
HEADER = 7


def records(path: str | Path) -> list[pb.Record]:
    """Every record of an offline run file, in order."""
    data = Path(path).read_bytes()
    if data[:4] != b":W&B":
        raise ValueError(f"{path} is not a W&B run file")
    out, pending, pos = [], b"", HEADER
    while pos + HEADER <= len(data):
        left = BLOCK - pos % BLOCK
        if left < HEADER:  # a block's tail too short for a chunk header is padding
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos:pos + HEADER])
        chunk = data[pos + HEADER:pos + HEADER + length]
        pos += HEADER + length
        if kind == 0 and length == 0:
            continue
        pending = chunk if kind in (1, 2) else pending + chunk
        if kind in (1, 4):
            record = pb.Record()
            record.ParseFromString(pending)
            out.append(record)
            pending = b""
    return out


def run_of(run_dir: str | Path) -> tuple[pb.RunRecord, list[dict[str, str]]]:
    """An offline run's run record and its history rows (key -> JSON text) from ``run_dir/wandb``."""
    (path,) = Path(run_dir, "wandb").glob("offline-run-*/run-*.wandb")
    found = records(path)
    run = next(r.run for r in found if r.WhichOneof("record_type") == "run")
    history = [{item.key or "/".join(item.nested_key): item.value_json for item in r.history.item}
               for r in found if r.WhichOneof("record_type") == "history"]
    return run, history
