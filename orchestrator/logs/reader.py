"""Reading frictwin MCAP logs into arrays, summarising them, exporting and importing CSV.

Reads with mcap's sequential reader, so a log whose writer never finished (killed process,
``.part`` file) still yields every message of its completed chunks.
"""

from __future__ import annotations

import csv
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
from orchestrator.logs.recorder import RESULT_METADATA, RUN_METADATA

MAGIC = b"\x89MCAP0\r\n"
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
        return self.metadata.get(RUN_METADATA, {})

    @property
    def status(self) -> str:
        if RESULT_METADATA in self.metadata:
            return self.metadata[RESULT_METADATA].get("status", "unknown")
        return "incomplete (the writer did not finish)"

    def topic(self, instance: str) -> Topic:
        name = instance if instance.startswith("/") else f"/{instance}"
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
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    payloads: dict[int, list[bytes]] = {}
    stamps: dict[int, list[int]] = {}
    metadata: dict[str, dict[str, str]] = {}
    attachments: list[Attachment] = []
    finished, problem = False, ""
    wanted = None if topics is None else {t if t.startswith("/") else f"/{t}" for t in topics}
    def message(cid: int, log_time: int, data: bytes) -> None:
        if cid in payloads:
            payloads[cid].append(data)
            stamps[cid].append(log_time)

    def other(record) -> None:
        nonlocal finished
        if isinstance(record, Channel) and record.id not in channels:
            channels[record.id] = record
            if wanted is None or record.topic in wanted:
                payloads[record.id], stamps[record.id] = [], []
        elif isinstance(record, Schema):
            schemas.setdefault(record.id, record)
        elif isinstance(record, Metadata):
            metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            attachments.append(record)
        elif isinstance(record, Message):
            message(record.channel_id, record.log_time, record.data)
        elif isinstance(record, Footer):
            finished = True

    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise UserError(f"{path}: not an MCAP file")
    pos, end = len(MAGIC), len(data)
    try:
        while pos + 9 <= end and not finished:
            opcode, length = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
            if pos + 9 + length > end:
                problem = f"the file ends inside a record at byte {pos}"
                break
            if opcode == Opcode.CHUNK:
                for record in _chunk_records(data, pos + 9, message):
                    other(record)
            elif opcode not in _SKIPPED:
                other(_record(data[pos:pos + 9 + length]))
            pos += 9 + length
    except Exception as exc:  # corrupt content: keep what was read
        problem = f"{type(exc).__name__}: {exc}"
    if not channels and problem:
        raise UserError(f"{path}: not a readable MCAP log ({problem})")
    result: dict[str, Topic] = {}
    for cid, data in payloads.items():
        channel = channels[cid]
        schema = json.loads(schemas[channel.schema_id].data) if channel.schema_id in schemas else {}
        names = list(schema.get("properties", {})) or (list(json.loads(data[0])) if data else [])
        rows = json.loads(b"[" + b",".join(data) + b"]") if data else []
        fields = {n: np.array([r.get(n, math.nan) for r in rows], dtype=float) for n in names if n != "t"}
        result[channel.topic] = Topic(channel.topic, np.array(stamps[cid], dtype=np.int64), fields, schema)
    return Log(path, result, metadata, attachments, finished, problem)


def _record(data: bytes):
    """One record (opcode, length, body) parsed by mcap."""
    return next(iter(StreamReader(BytesIO(data), skip_magic=True).records))


def _chunk_records(data: bytes, at: int, message) -> list:
    """Messages of the chunk record whose body starts at ``at`` go to ``message(channel,
    log_time, data)``, parsed in bulk (mcap's reader builds objects per message and per index
    entry); schemas and channels inside the chunk are returned."""
    start, stop, size, crc = _CHUNK_HEAD.unpack_from(data, at)
    n = int.from_bytes(data[at + 28:at + 32], "little")
    compression = data[at + 32:at + 32 + n].decode()
    count = int.from_bytes(data[at + 32 + n:at + 40 + n], "little")
    body = data[at + 40 + n:at + 40 + n + count]
    if compression == "zstd":
        raw = zstandard.ZstdDecompressor().decompress(body, max_output_size=size)
    elif compression == "lz4":
        import lz4.frame

        raw = lz4.frame.decompress(body)
    elif compression == "":
        raw = body
    else:
        raise ValueError(f"unsupported chunk compression {compression!r}")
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


def info(log: Log) -> str:
    """A human-readable summary of a log."""
    run = log.run
    lines = [f"{log.path}", f"  status    {log.status}" + ("" if log.finished else " — file not finished"
                                                              + (f" ({log.problem})" if log.problem else ""))]
    if RESULT_METADATA in log.metadata and log.metadata[RESULT_METADATA].get("message"):
        lines.append(f"  message   {log.metadata[RESULT_METADATA]['message']}")
    if run:
        lines.append(f"  scenario  {run.get('scenario', '?')} ({run.get('scenario_file', '')})")
        lines.append(f"  run       step {run.get('step_size')} s, stop {run.get('stop_time')} s, "
                     f"coupling {run.get('coupling')}, seed {run.get('seed')}, "
                     f"frictwin {run.get('frictwin_version')}")
        for inst in filter(None, run.get("instances", "").split(",")):
            lines.append(f"  instance  {inst}: {run.get(f'{inst}.model')} "
                         f"(FMI {run.get(f'{inst}.fmi_version')}) {run.get(f'{inst}.path')}")
    for topic in log.topics.values():
        span = (f"{topic.times_ns[0] / 1e9:g} .. {topic.times_ns[-1] / 1e9:g} s" if len(topic.times_ns)
                else "empty")
        lines.append(f"  topic     {topic.name}: {len(topic.times_ns)} messages, {span}, "
                     f"fields {', '.join(topic.fields)}")
    for a in log.attachments:
        lines.append(f"  attached  {a.name} ({a.media_type}, {len(a.data)} bytes)")
    return "\n".join(lines)


def export_csv(log: Log, directory: Path) -> list[Path]:
    """One CSV per topic: time in seconds, then every field, full precision."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for topic in log.topics.values():
        target = directory / f"{topic.name.strip('/').replace('/', '_')}.csv"
        with open(target, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["t", *topic.fields])
            columns = [topic.t.tolist()] + [v.tolist() for v in topic.fields.values()]
            for row in zip(*columns, strict=True):
                writer.writerow([repr(x) for x in row])
        written.append(target)
    return written
