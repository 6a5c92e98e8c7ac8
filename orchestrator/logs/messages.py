"""The messages of a frictwin log, encoded in bulk from rows of values (docs/log-format.md).

A batch of rows (communication points x the bus) becomes one message per row and channel,
``{"t":<seconds>,"<name>":<value>,...}``, every float as ``repr`` writes it. Channels of floats
only take the fast path: orjson formats the batch's floats in one call and one %-format per row
fills in the keys; ``ChunkEncoder`` lays out a chunk's whole records around that text
(``native/records.c``, else a %-format), so no Python step runs per message or value. Other
channels are formatted per value (``decode``); with ``encoding="cdr"`` a channel of Float64
scalars is ROS 2 CDR (``CdrChunkEncoder``: one numpy structured array per chunk).
"""

from __future__ import annotations

import ctypes
import json
import math
from dataclasses import dataclass
from functools import cache

import numpy as np
import orjson

from orchestrator.cosim.fmi.variables import TYPES
from orchestrator.cosim.slaves.values import ObjectTable, decode
from orchestrator.cosim.timebase import NS
from orchestrator.logs import layout
from orchestrator.logs.mcap_writer import HEADER_SIZE, MESSAGE_OPCODE, fill_lengths, head_template
from orchestrator.native import RECORDS_LIBRARY, load

_TINY = 1e-4  # below this magnitude (and above 0) orjson's text differs from repr's, never its value


@dataclass(frozen=True)
class ChannelFormat:
    """How one channel's messages are made from value rows. ``floats``: every signal is a float
    (the fast path; ``columns`` then lists one bus column per value, ``template`` is bytes with
    ``%s`` per value after the time); else ``template`` is the str %-format of
    ``layout.message_template`` and ``decoders`` (type, first column, columns) per signal."""

    template: str | bytes
    columns: list[int]
    decoders: list[tuple[str, int, int]] | None
    floats: bool
    cdr: tuple[str, ...] = ()  # a CDR channel: its ros2msg fields ("t" first)
    pieces: tuple[bytes, ...] = ()  # floats: the template's literal text around its values


def float_pieces(signals) -> tuple[bytes, ...]:
    """The literal text of one message of float signals around its values: one piece before
    the time, one after it and after every element (arrays as lists)."""
    parts: list[bytes | None] = [b'{"t":', None]  # None: a value
    for sig in signals:
        _, shape = layout.signal_type(sig)
        parts.append(b"," + json.dumps(sig.name).encode() + b":")
        parts += [b"[", *([None, b","] * math.prod(shape))[:-1], b"]"] if shape else [None]
    pieces, run = [], b""
    for part in [*parts, b"}"]:
        if part is None:
            pieces.append(run)
            run = b""
        else:
            run += part
    return (*pieces, run)


def float_template(signals) -> bytes:
    """The bytes %-format of one message of float signals (no newline): ``%s`` for the time and
    for every element, arrays as lists."""
    return b"%s".join(p.replace(b"%", b"%%") for p in float_pieces(signals))


def channel_format(signals, columns: list[int], encoding: str = "json") -> ChannelFormat:
    """How a channel's messages are formatted from value rows (its signals start at ``columns``);
    ``encoding="cdr"``: as CDR when the channel can be (``layout.cdr_fields``), else JSON."""
    cdr = layout.cdr_fields(signals) if encoding == "cdr" else None
    if cdr is not None:
        return ChannelFormat(b"", list(columns), None, True, tuple(cdr))
    typed = [layout.signal_type(sig) for sig in signals]
    if all(TYPES[vtype].kind == "float" for vtype, _ in typed):
        cols = [c + i for (_, shape), c in zip(typed, columns, strict=True) for i in range(math.prod(shape))]
        return ChannelFormat(float_template(signals), cols, None, True, pieces=float_pieces(signals))
    decoders = [
        (vtype, col, math.prod(shape) * TYPES[vtype].width) for (vtype, shape), col in zip(typed, columns, strict=True)
    ]
    return ChannelFormat(layout.message_template(signals), list(columns), decoders, False)


def float_tokens(table: np.ndarray) -> tuple[list[bytes], np.ndarray]:
    """Every value of a 2-D float64 table, row by row, as the text ``repr`` gives it (a
    non-finite one as JSON's ``null``), and the texts' lengths (an int64 array of the table's
    shape)."""
    rows, cols = table.shape
    if rows * cols == 0:
        return [], np.zeros((rows, cols), dtype=np.int64)
    flat = np.ascontiguousarray(table, dtype=np.float64).ravel()
    body = orjson.dumps(flat, option=orjson.OPT_SERIALIZE_NUMPY)[1:-1]  # one list: no row brackets to cut out
    tokens = body.split(b",")
    lengths = np.diff(np.flatnonzero(np.frombuffer(body, dtype=np.uint8) == 44), prepend=-1, append=len(body)) - 1
    at, texts = repr_swaps(flat)
    for i, text in zip(at.tolist(), texts, strict=True):
        tokens[i] = text
        lengths[i] = len(text)
    return tokens, lengths.reshape(rows, cols)


def repr_swaps(flat: np.ndarray) -> tuple[np.ndarray, list[bytes]]:
    """Where orjson's text of a flat float64 array is not repr's (0 < |x| < 1e-4), and repr's
    text there."""
    magnitude = np.abs(flat)
    at = np.flatnonzero((magnitude < _TINY) & (magnitude > 0))
    return at, [repr(x).encode() for x in flat[at].tolist()]


def _seconds(times_ns: np.ndarray) -> np.ndarray:
    return np.asarray(times_ns) / NS


def _float_messages(fmt: ChannelFormat, seconds: np.ndarray, values: np.ndarray) -> list[bytes]:
    rows = len(seconds)
    table = np.empty((rows, 1 + len(fmt.columns)))
    table[:, 0] = seconds
    table[:, 1:] = values[:, fmt.columns]
    tokens, _ = float_tokens(table)
    return ((fmt.template + b"\n") * rows % tuple(tokens)).split(b"\n")[:-1]


def _typed_messages(
    fmt: ChannelFormat, seconds: np.ndarray, values: np.ndarray, objects: ObjectTable | None
) -> list[bytes]:
    rows = len(seconds)
    elements = [e for vtype, col, width in fmt.decoders for e in decode(vtype, values[:, col : col + width], objects)]
    table = np.empty((rows, 1 + len(elements)), dtype=object)
    table[:, 0] = list(map(repr, seconds.tolist()))
    for i, element in enumerate(elements):
        table[:, 1 + i] = element
    return ((fmt.template * rows) % tuple(table.ravel())).encode().split(b"\n")[:-1]


def cdr_table(fmt: ChannelFormat, seconds: np.ndarray, values: np.ndarray) -> np.ndarray:
    """A CDR channel's messages of a batch as one structured array (``layout.cdr_dtype``)."""
    table = np.empty(len(seconds), dtype=layout.cdr_dtype(list(fmt.cdr)))
    table["encapsulation"] = np.void(layout.CDR_LE)
    table["t"] = seconds
    for name, col in zip(fmt.cdr[1:], fmt.columns, strict=True):
        table[name] = values[:, col]
    return table


def cdr_messages(fmt: ChannelFormat, seconds: np.ndarray, values: np.ndarray) -> list[bytes]:
    """A CDR channel's messages of a batch, each its bytes."""
    raw, size = cdr_table(fmt, seconds, values).tobytes(), 4 + 8 * len(fmt.cdr)
    return [raw[i : i + size] for i in range(0, len(raw), size)]


def format_payloads(
    channels: list[ChannelFormat], times_ns: np.ndarray, values: np.ndarray, objects: ObjectTable | None = None
) -> list[list[bytes]]:
    """Every row's message per channel (``channel_format``s), each channel in one operation.
    The log and the live view (``orchestrator.live``) send these same bytes."""
    if len(times_ns) == 0:
        return [[] for _ in channels]
    seconds = _seconds(times_ns)
    return [
        cdr_messages(f, seconds, values)
        if f.cdr
        else _float_messages(f, seconds, values)
        if f.floats
        else _typed_messages(f, seconds, values, objects)
        for f in channels
    ]


@cache
def _records() -> ctypes.CDLL | None:
    """The native record layout (``native/records.c``), or None when it is not built."""
    lib = load(RECORDS_LIBRARY, 1)
    if lib is None:
        return None
    lib.frictwin_records_layout.restype = ctypes.c_int64
    lib.frictwin_records_layout.argtypes = [
        ctypes.c_void_p,
        ctypes.c_int64,
        ctypes.c_char_p,
        ctypes.c_int64,
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.c_char_p,
        ctypes.c_int64,
        ctypes.c_int64,
        ctypes.c_void_p,
        ctypes.c_int64,
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.c_char_p,
        ctypes.c_void_p,
        ctypes.c_void_p,
    ]
    return lib


class ChunkEncoder:
    """The message records of a log's channels (``formats``, ids ``channel_ids``) for a batch, as
    one buffer in chunk order (per row, each channel) when every channel holds floats only.
    orjson formats the batch's floats in one call; the records are laid out around them by
    ``native/records.c``, or, when that is not built, by a %-format of the whole chunk (the same
    bytes)."""

    def __init__(self, formats: list[ChannelFormat], channel_ids: list[int]) -> None:
        self.formats, self.ids = formats, np.asarray(channel_ids, dtype=np.uint16)
        self.bulk = bool(formats) and all(f.floats and not f.cdr for f in formats)
        if not self.bulk:
            return
        slots = [(-1, *f.columns) for f in formats]  # per message: the time (-1), then its values
        gather = np.array([c for s in slots for c in s], dtype=np.int64)
        self.time_slots, self.value_slots = np.flatnonzero(gather < 0), np.flatnonzero(gather >= 0)
        self.value_columns = gather[self.value_slots]
        # the sum of a row's token lengths per message: a 0/1 matrix (slots x channels)
        self.per_message = np.zeros((len(gather), len(formats)), dtype=np.int64)
        self.per_message[np.arange(len(gather)), np.repeat(np.arange(len(formats)), [len(s) for s in slots])] = 1
        self.literal = np.array([len(f.template % ((b"",) * len(s))) for f, s in zip(formats, slots, strict=True)])
        self.row_template = b"".join(
            head_template(int(cid)).replace(b"%", b"%%") + f.template
            for cid, f in zip(channel_ids, formats, strict=True)
        )
        pieces = [p for f in formats for p in f.pieces]
        self.literals = b"".join(pieces)
        self.at = np.cumsum([0, *map(len, pieces)], dtype=np.int64)
        self.tokens = np.array([len(s) for s in slots], dtype=np.int64)
        self.per_row = HEADER_SIZE * len(formats) + len(self.literals)

    def encode(self, times_ns: np.ndarray, values: np.ndarray) -> tuple[bytearray, np.ndarray]:
        """The chunk's records (headers filled: log time = publish time = the row's time) and each
        message's offset in it, per row and channel (rows x channels, int64)."""
        rows, n = len(times_ns), len(self.ids)
        table = np.empty((rows, len(self.time_slots) + len(self.value_slots)))
        table[:, self.value_slots] = values[:, self.value_columns]
        table[:, self.time_slots] = _seconds(times_ns)[:, None]
        lib = _records()
        if lib is None or rows == 0:
            tokens, lengths = float_tokens(table)
            payload = (lengths @ self.per_message + self.literal).ravel()  # per row, each channel
            raw = bytearray(self.row_template * rows % tuple(tokens))
            starts = fill_lengths(raw, payload, np.repeat(np.asarray(times_ns, dtype=np.uint64), n))
            return raw, starts.reshape(rows, n)
        flat = table.ravel()
        body = orjson.dumps(flat, option=orjson.OPT_SERIALIZE_NUMPY)
        tiny, swaps = repr_swaps(flat)
        swap_text, swap_start = b"".join(swaps), np.cumsum([0, *map(len, swaps)], dtype=np.int64)
        capacity = len(body) + len(swap_text) + rows * self.per_row
        raw, starts = bytearray(capacity), np.empty((rows, n), dtype=np.int64)
        stamps = np.ascontiguousarray(times_ns, dtype=np.uint64)
        used = lib.frictwin_records_layout(
            np.frombuffer(raw, dtype=np.uint8).ctypes.data,
            capacity,
            body,
            len(body),
            tiny.ctypes.data,
            swap_start.ctypes.data,
            swap_text,
            len(swaps),
            rows,
            stamps.ctypes.data,
            n,
            self.ids.ctypes.data,
            self.tokens.ctypes.data,
            self.literals,
            self.at.ctypes.data,
            starts.ctypes.data,
        )
        if used < 0:
            raise RuntimeError("the record layout did not fit its buffer")  # a bug, not the user's
        del raw[used:]
        return raw, starts


class CdrChunkEncoder:
    """``ChunkEncoder`` for a log whose channels are all CDR: a batch's chunk is one structured
    array, per row each channel's message record (head, encapsulation, time, values), filled
    column by column and written out as it lies in memory."""

    def __init__(self, formats: list[ChannelFormat], channel_ids: list[int]) -> None:
        self.formats, self.ids = formats, list(channel_ids)
        self.bulk = bool(formats) and all(f.cdr for f in formats)
        if not self.bulk:
            return
        fields: list = []
        for c, f in enumerate(formats):
            fields += [
                (f"op{c}", "u1"),
                (f"len{c}", "<u8"),
                (f"ch{c}", "<u2"),
                (f"seq{c}", "<u4"),
                (f"log{c}", "<u8"),
                (f"pub{c}", "<u8"),
                (f"enc{c}", "V4"),
                (f"t{c}", "<f8"),
            ]
            fields += [(f"v{c}_{i}", "<f8") for i in range(len(f.columns))]
        self.row = np.dtype(fields)
        self.template = np.zeros(1, dtype=self.row)
        for c, (f, cid) in enumerate(zip(formats, channel_ids, strict=True)):
            self.template[f"op{c}"], self.template[f"ch{c}"] = MESSAGE_OPCODE, cid
            self.template[f"len{c}"] = 22 + 4 + 8 * len(f.cdr)
            self.template[f"enc{c}"] = np.void(layout.CDR_LE)
        self.offsets = np.array([self.row.fields[f"op{c}"][1] for c in range(len(formats))], dtype=np.int64)

    def encode(self, times_ns: np.ndarray, values: np.ndarray) -> tuple[bytes, np.ndarray]:
        """The chunk's records and each message's offset in it (rows x channels, int64)."""
        rows = len(times_ns)
        table = np.repeat(self.template, rows)
        stamps, seconds = np.asarray(times_ns, dtype=np.uint64), _seconds(times_ns)
        for c, f in enumerate(self.formats):
            table[f"log{c}"] = table[f"pub{c}"] = stamps
            table[f"t{c}"] = seconds
            for i, col in enumerate(f.columns):
                table[f"v{c}_{i}"] = values[:, col]
        starts = np.arange(rows, dtype=np.int64)[:, None] * self.row.itemsize + self.offsets
        return table.tobytes(), starts
