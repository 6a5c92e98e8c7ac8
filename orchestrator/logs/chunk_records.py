"""The records inside a decompressed MCAP chunk (or a run of records outside chunks), taken
apart in bulk.

``walk`` keeps each message as (channel, log time, payload bytes) rather than the ``Message``
object mcap's ``breakup_chunk`` builds, and hands schema and channel records to mcap's classes,
so channels declared inside a chunk are registered where they are met. ``indexed`` serves a chunk
whose message indexes account for every record: the heads are read with numpy at the indexed
offsets, checked against each other, and only the payloads are sliced one by one.
"""

from __future__ import annotations

import struct
from collections.abc import Callable

import numpy as np
from mcap.opcode import Opcode

_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel, sequence, log time, publish time
Messages = dict[int, tuple[list[int], list[bytes]]]  # channel id -> (log times, payloads)


def walk(raw: bytes, register: Callable[[bytes], None], register_only: bool = False) -> Messages:
    """Every message of ``raw`` per channel, in file order; each schema or channel record (its
    bytes) goes to ``register`` as it is met. Raises ValueError on a broken record."""
    out: Messages = {}
    pos, end, unpack = 0, len(raw), _MESSAGE_HEAD.unpack_from
    while pos < end:
        if pos + 9 > end:
            raise ValueError(f"a record head is cut at byte {pos} of the chunk")
        op, length = raw[pos], int.from_bytes(raw[pos + 1 : pos + 9], "little")
        stop = pos + 9 + length
        if stop > end:
            raise ValueError(f"a record at byte {pos} of the chunk runs past its end")
        if op == Opcode.MESSAGE and not register_only:
            if length < 22:
                raise ValueError(f"a message record at byte {pos} of the chunk is too short")
            cid, _, stamp, _ = unpack(raw, pos + 9)
            entry = out.get(cid)
            if entry is None:
                entry = out[cid] = ([], [])
            entry[0].append(stamp)
            entry[1].append(raw[pos + 31 : stop])
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
            register(raw[pos:stop])
        pos = stop
    return out


def _u(head: np.ndarray, start: int, stop: int, dtype: str) -> np.ndarray:
    return head[:, start:stop].copy().view(dtype).ravel().astype(np.int64)


def indexed(raw: bytes, positions: dict[int, np.ndarray]) -> Messages | None:
    """The messages of a chunk at the offsets its message indexes give (channel -> offsets);
    None unless those records are all the chunk holds, end to end, each a message of its channel."""
    channels = sorted(positions)
    at = np.concatenate([positions[c] for c in channels]) if channels else np.empty(0, np.int64)
    owner = np.repeat(channels, [len(positions[c]) for c in channels])
    order = np.argsort(at, kind="stable")
    at, owner = at[order], owner[order]
    if not len(at) or at[0] != 0 or at[-1] + 31 > len(raw):
        return None
    head = np.frombuffer(raw, dtype=np.uint8)[at[:, None] + np.arange(31)]
    lengths = _u(head, 1, 9, "<u8")
    ends = at + 9 + lengths
    if (
        np.any(head[:, 0] != Opcode.MESSAGE)
        or np.any(lengths < 22)
        or np.any(ends[:-1] != at[1:])
        or ends[-1] != len(raw)
        or np.any(_u(head, 9, 11, "<u2") != owner)
    ):
        return None
    stamps = _u(head, 15, 23, "<u8")
    out: Messages = {}
    for cid in channels:
        mine = owner == cid
        starts, stops = (at[mine] + 31).tolist(), ends[mine].tolist()
        out[cid] = (stamps[mine].tolist(), [raw[a:b] for a, b in zip(starts, stops, strict=True)])
    return out
