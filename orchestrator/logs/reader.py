"""Reading frictwin MCAP logs into arrays.

Reads the file record by record (messages of a chunk in bulk), so a log whose writer never
finished (killed process, ``.part`` file) still yields every message of its completed chunks.
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import numpy as np
import zstandard
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from orchestrator.errors import UserError
from orchestrator.logs import layout
from orchestrator.logs.mcap_writer import MAGIC

_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc
_SKIPPED = {Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX, Opcode.METADATA_INDEX,
            Opcode.SUMMARY_OFFSET, Opcode.STATISTICS, Opcode.DATA_END}


@dataclass
class Topic:
    name: str
    times_ns: np.ndarray
    fields: dict[str, np.ndarray]
    schema: dict = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return self.times_ns / 1e9

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]


@dataclass
class Log:
    path: Path
    topics: dict[str, Topic]
    metadata: dict[str, dict[str, str]]
    attachments: list[Attachment]
    finished: bool  # the file has its footer
    problem: str = ""  # why reading stopped early, if it did

    @property
    def run(self) -> dict[str, str]:
        return self.metadata.get(layout.RUN_METADATA, {})

    @property
    def result(self) -> dict[str, str]:
        """The ``frictwin.result`` record ({} while the writer did not finish)."""
        return self.metadata.get(layout.RESULT_METADATA, {})

    @property
    def status(self) -> str:
        if layout.RESULT_METADATA in self.metadata:
            return self.result.get("status", "unknown")
        return "incomplete (the writer did not finish)"

    def topic(self, instance: str) -> Topic:
        name = layout.topic(instance)
        if name not in self.topics:
            raise UserError(f"{self.path}: no topic {name} (topics: {', '.join(self.topics)})")
        return self.topics[name]

    def signal(self, spec: str) -> tuple[np.ndarray, np.ndarray]:
        """``instance.variable`` or ``/instance.variable`` -> (times_ns, values)."""
        inst, _, var = spec.lstrip("/").partition(".")
        topic = self.topic(inst)
        if var not in topic.fields:
            raise UserError(f"{self.path}: topic /{inst} has no field {var!r} "
                            f"(fields: {', '.join(topic.fields)})")
        return topic.times_ns, topic.fields[var]


def read_log(path: Path, topics: list[str] | None = None) -> Log:
    """Every message of every (or the given) topic as arrays; UserError if unreadable."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such log file")
    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise UserError(f"{path}: not an MCAP file")
    records = _Records(None if topics is None else {layout.topic(t) for t in topics})
    problem = _scan(data, records)
    if not records.channels and problem:
        raise UserError(f"{path}: not a readable MCAP log ({problem})")
    return Log(path, records.topics(), records.metadata, records.attachments, records.finished, problem)


class _Records:
    """What a log's records say, gathered in file order: channels, schemas, the wanted topics'
    messages, metadata, attachments, and whether the footer came."""

    def __init__(self, wanted: set[str] | None) -> None:
        self.wanted = wanted  # topics to keep the messages of (None: all)
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.payloads: dict[int, list[bytes]] = {}
        self.stamps: dict[int, list[int]] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[Attachment] = []
        self.finished = False

    def message(self, cid: int, log_time: int, data: bytes) -> None:
        if cid in self.payloads:
            self.payloads[cid].append(data)
            self.stamps[cid].append(log_time)

    def add(self, record) -> None:
        if isinstance(record, Channel) and record.id not in self.channels:
            self.channels[record.id] = record
            if self.wanted is None or record.topic in self.wanted:
                self.payloads[record.id], self.stamps[record.id] = [], []
        elif isinstance(record, Schema):
            self.schemas.setdefault(record.id, record)
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            self.attachments.append(record)
        elif isinstance(record, Message):
            self.message(record.channel_id, record.log_time, record.data)
        elif isinstance(record, Footer):
            self.finished = True

    def topics(self) -> dict[str, Topic]:
        """The kept messages decoded, one Topic per channel: a field per schema property."""
        result: dict[str, Topic] = {}
        for cid, data in self.payloads.items():
            channel = self.channels[cid]
            schema = json.loads(self.schemas[channel.schema_id].data) if channel.schema_id in self.schemas else {}
            names = list(schema.get("properties", {})) or (list(json.loads(data[0])) if data else [])
            rows = json.loads(b"[" + b",".join(data) + b"]") if data else []
            fields = {n: np.array([r.get(n, math.nan) for r in rows], dtype=float) for n in names if n != "t"}
            result[channel.topic] = Topic(channel.topic, np.array(self.stamps[cid], dtype=np.int64), fields, schema)
        return result


def _scan(data: bytes, records: _Records) -> str:
    """Hand the records after the magic to ``records`` up to the footer; why the scan stopped
    early ("" when it did not)."""
    pos, end = len(MAGIC), len(data)
    try:
        while pos + 9 <= end and not records.finished:
            opcode, length = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
            if pos + 9 + length > end:
                return f"the file ends inside a record at byte {pos}"
            if opcode == Opcode.CHUNK:
                for record in _chunk_records(data, pos + 9, records.message):
                    records.add(record)
            elif opcode not in _SKIPPED:
                records.add(_record(data[pos:pos + 9 + length]))
            pos += 9 + length
    except Exception as exc:  # corrupt content: keep what was read
        return f"{type(exc).__name__}: {exc}"
    return ""


def _record(data: bytes):
    """One record (opcode, length, body) parsed by mcap."""
    return next(iter(StreamReader(BytesIO(data), skip_magic=True).records))


def _decompress(compression: str, body: bytes, size: int) -> bytes:
    if compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(body, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(body)
    if compression == "":
        return body
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _chunk_records(data: bytes, at: int, message) -> list:
    """Messages of the chunk record whose body starts at ``at`` go to ``message(channel,
    log_time, data)``, parsed in bulk (mcap's reader builds objects per message and per index
    entry); schemas and channels inside the chunk are returned."""
    start, stop, size, crc = _CHUNK_HEAD.unpack_from(data, at)
    n = int.from_bytes(data[at + 28:at + 32], "little")
    compression = data[at + 32:at + 32 + n].decode()
    count = int.from_bytes(data[at + 32 + n:at + 40 + n], "little")
    raw = _decompress(compression, data[at + 40 + n:at + 40 + n + count], size)
    if crc and zlib.crc32(raw) != crc:
        raise ValueError(f"chunk CRC mismatch at byte {at - 9}")
    others, pos, end = [], 0, len(raw)
    unpack = _MESSAGE_HEAD.unpack_from
    while pos < end:
        opcode, length = raw[pos], int.from_bytes(raw[pos + 1:pos + 9], "little")
        if opcode == Opcode.MESSAGE:
            cid, _, log_time, _ = unpack(raw, pos + 9)
            message(cid, log_time, raw[pos + 31:pos + 9 + length])
        else:
            others.append(_record(raw[pos:pos + 9 + length]))
        pos += 9 + length
    return others
