"""Logs for the log tests, written by the official mcap Python writer (``mcap.writer.Writer``),
not by frictwin: foreign files, typed payloads, other encodings, cut and damaged files."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

MS = 1_000_000


def number_schema(*fields: str) -> dict:
    props = {"t": {"type": "number"}} | {f: {"type": "number"} for f in fields}
    return {"type": "object", "properties": props}


def payload(i: int, topic: str) -> dict:
    """The default message i of a topic: x = i / 8, y = -i (numbers an independent reader checks)."""
    return {"t": i / 1000, "x": i / 8, "y": -float(i)}


def official(
    path: Path,
    n: int,
    topics: tuple[str, ...] = ("/a",),
    chunk_size: int = 1 << 20,
    schema: dict | None = None,
    message: Callable[[int, str], dict | bytes] = payload,
    encoding: str = "json",
    schema_encoding: str = "jsonschema",
    metadata: dict | None = None,
    attachment: bytes | None = None,
    stamp: Callable[[int], int] = lambda i: i * MS,
    compression: CompressionType = CompressionType.ZSTD,
) -> Path:
    """A finished log: n messages per topic (all topics at each stamp), one channel per topic."""
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=compression)
        w.start(library="test-writer")
        raw_schema = schema if schema is not None else number_schema("x", "y")
        data = raw_schema if isinstance(raw_schema, bytes) else json.dumps(raw_schema).encode()
        sid = w.register_schema("s", schema_encoding, data) if schema_encoding else 0
        cids = [w.register_channel(t, encoding, sid) for t in topics]
        for key, value in (metadata or {}).items():
            w.add_metadata(key, value)
        if attachment is not None:
            w.add_attachment(0, 0, "scenario.toml", "application/toml", attachment)
        for i in range(n):
            for topic, cid in zip(topics, cids, strict=True):
                body = message(i, topic)
                w.add_message(cid, stamp(i), body if isinstance(body, bytes) else json.dumps(body).encode(), stamp(i))
        w.finish()
    return path


def cut(path: Path, size: int, name: str | None = None) -> Path:
    """The first ``size`` bytes of a log, as a writer killed there leaves it."""
    target = path.with_name(name or path.name + ".part")
    target.write_bytes(path.read_bytes()[:size])
    return target


def chunks(path: Path) -> list:
    """The chunk indexes of a finished log, by mcap's own reader."""
    with open(path, "rb") as f:
        return make_reader(f).get_summary().chunk_indexes


def damage(path: Path, chunk_number: int, name: str) -> tuple[Path, object]:
    """A copy of a finished log with bytes flipped inside the compressed data of one chunk."""
    ci = chunks(path)[chunk_number]
    data = bytearray(path.read_bytes())
    middle = ci.chunk_start_offset + ci.chunk_length // 2
    for k in range(middle, middle + 16):
        data[k] ^= 0xFF
    target = path.with_name(name)
    target.write_bytes(bytes(data))
    return target, ci


def digest(root: Path) -> dict[str, str]:
    """Every file under ``root`` with the hash of its content."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def mcap_messages(path: Path) -> list[tuple[str, int, dict]]:
    """(topic, log time, decoded JSON) of every message, by mcap's reader and json alone."""
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, json.loads(m.data)) for _, c, m in make_reader(f).iter_messages()]
