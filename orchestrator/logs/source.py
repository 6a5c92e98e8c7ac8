"""Where a log's records are and how to get its messages, with mcap's reader and record classes.

A finished file is located through its summary; one without a readable summary (a ``.part``, a
cut or damaged file) is scanned record by record, reading only heads and small records, so no
chunk is decompressed to be found. The data becomes *segments* (a chunk, or a run of messages
outside chunks) that ``blocks`` decodes in log-time order, overlapping ones together, in memory
bounded by the largest chunk. A segment that cannot be read is reported with its bytes and log
times, and reading goes on; chunks are taken apart by ``orchestrator.logs.chunk_records``.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import numpy as np
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Footer, Header, Metadata, Schema
from mcap.stream_reader import StreamReader, get_chunk_data_stream

from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError
from orchestrator.logs import chunk_records

MAGIC = b"\x89MCAP0\r\n"
_RUN_LIMIT = 4 << 20  # messages outside chunks are decoded in runs of at most this many bytes
_SMALL = {Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA, Opcode.ATTACHMENT, Opcode.HEADER, Opcode.FOOTER}
_SUMMARY = {
    Opcode.DATA_END,
    Opcode.CHUNK_INDEX,
    Opcode.ATTACHMENT_INDEX,
    Opcode.METADATA_INDEX,
    Opcode.STATISTICS,
    Opcode.SUMMARY_OFFSET,
}


def seconds(ns: int | None) -> str:
    return "?" if ns is None else f"{ns / NS:.9g}"


@dataclass
class Problem:
    """Something in the file that could not be read: what, and which log times it hides."""

    text: str
    start_ns: int | None = None
    end_ns: int | None = None
    damage: bool = True  # False: only the end of a file whose writer did not finish


@dataclass
class Segment:
    offset: int  # where its (first) record starts
    length: int  # bytes, record heads included
    start_ns: int
    end_ns: int
    chunk: bool  # a chunk record, else a run of records outside chunks
    channels: set[int] | None = None  # channels with messages in it, when an index says
    index_offsets: dict[int, int] = field(default_factory=dict)  # channel -> where its message index is
    spans: dict[int, tuple[int, int, int]] = field(default_factory=dict)  # channel -> (messages, first, last)


@dataclass
class Block:
    """The messages of a group of segments: channel id -> (log times, payloads), time-ordered;
    every later block holds only log times >= ``horizon``."""

    messages: dict[int, tuple[np.ndarray, list[bytes]]]
    horizon: int


def _parse(data: bytes):
    """One record (opcode, length, body) by mcap's record classes (chunks not broken up)."""
    return next(iter(StreamReader(BytesIO(data), skip_magic=True, emit_chunks=True).records))


class LogSource:
    """An open MCAP file: its records located, its messages readable block by block."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise UserError(f"{self.path}: no such log file")
        if not self.path.is_file():
            raise UserError(f"{self.path}: not a regular file")
        try:
            self.file = open(self.path, "rb")
        except OSError as exc:
            raise UserError(f"{self.path}: cannot read ({exc.strerror})") from None
        self.size = self.path.stat().st_size
        if self.file.read(8) != MAGIC:
            self.file.close()
            raise UserError(f"{self.path}: not an MCAP file")
        self.header: Header | None = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachment_list: list[tuple[str, str, int]] = []  # name, media type, bytes
        self._attachments: list[Attachment] | None = None
        self.segments: list[Segment] = []
        self.counts: dict[int, int] | None = None  # messages per channel, when the file says
        self.problems: list[Problem] = []
        self.finished = False  # the file has its footer
        self.indexed = False  # located through the summary
        self._discovered = False
        if not self._from_summary():
            self._scan()

    def __enter__(self) -> LogSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.file.close()

    # -- locating ------------------------------------------------------------------------------

    def _has_footer(self) -> bool:
        if self.size < 8 + 29 + 8:
            return False
        self.file.seek(self.size - 8)
        return self.file.read(8) == MAGIC

    def _from_summary(self) -> bool:
        """Locate everything from the summary; False when there is none to use."""
        if not self._has_footer():
            return False
        try:
            self.file.seek(0)
            reader = SeekingReader(self.file, record_size_limit=self.size)
            summary = reader.get_summary()
            self.header = reader.get_header()
        except Exception:  # noqa: BLE001 - any damage: scan the file instead
            return False
        if summary is None or not summary.chunk_indexes:
            return False
        self.finished = self.indexed = True
        self.schemas, self.channels = dict(summary.schemas), dict(summary.channels)
        if summary.statistics is not None:
            self.counts = dict(summary.statistics.channel_message_counts)
        for ci in summary.chunk_indexes:
            self.segments.append(
                Segment(
                    ci.chunk_start_offset,
                    ci.chunk_length,
                    ci.message_start_time,
                    ci.message_end_time,
                    True,
                    set(ci.message_index_offsets) or None,
                    index_offsets=dict(ci.message_index_offsets),
                )
            )
        self.attachment_list = [(a.name, a.media_type, a.data_size) for a in summary.attachment_indexes]
        for index in summary.metadata_indexes:
            record = self._record_at(index.offset, index.length)
            if isinstance(record, Metadata):
                self.metadata[record.name] = dict(record.metadata)
        self._attachment_offsets = [(a.offset, a.length) for a in summary.attachment_indexes]
        return True

    def _record_at(self, offset: int, length: int):
        try:
            self.file.seek(offset)
            return _parse(self.file.read(length))
        except Exception as exc:  # noqa: BLE001 - a damaged record is reported, not raised
            self.problems.append(Problem(f"the record at byte {offset} is unreadable ({type(exc).__name__}: {exc})"))
            return None

    def _scan(self) -> None:
        """Every record from the start: segments located, small records parsed, up to the
        footer or the first record the file cuts off."""
        f, pos, run = self.file, 8, None
        self._attachment_offsets = []
        while pos < self.size:
            f.seek(pos)
            head = f.read(9)
            if len(head) < 9:
                self.problems.append(Problem(f"the file ends inside a record head at byte {pos}", damage=False))
                break
            op, length = head[0], int.from_bytes(head[1:], "little")
            end = pos + 9 + length
            if end > self.size:
                self.problems.append(
                    Problem(
                        f"the file ends inside a record at byte {pos} ({_name(op)}, "
                        f"{length} bytes, {self.size - pos - 9} of them present)",
                        damage=False,
                    )
                )
                break
            if op == 0 or 0x10 <= op < 0x80:
                self.problems.append(Problem(f"unreadable record at byte {pos} (opcode {op:#04x})"))
                break
            if op == Opcode.MESSAGE and length >= 22:
                stamp = int.from_bytes(f.read(22)[6:14], "little")
                if run is None or run.length + 9 + length > _RUN_LIMIT:
                    run = Segment(pos, 0, stamp, stamp, False, None)
                    self.segments.append(run)
                run.length = end - run.offset
                run.start_ns, run.end_ns = min(run.start_ns, stamp), max(run.end_ns, stamp)
                pos = end
                continue
            if op not in (Opcode.SCHEMA, Opcode.CHANNEL):
                run = None
            if op == Opcode.CHUNK and length >= 16:
                start, stop = struct.unpack("<QQ", f.read(16))
                self.segments.append(Segment(pos, end - pos, start, stop, True))
            elif op == Opcode.MESSAGE_INDEX and self.segments and self.segments[-1].chunk:
                self._index_seen(self.segments[-1], f.read(length), pos)
            elif op in _SMALL:
                if op == Opcode.ATTACHMENT:
                    self._attachment_offsets.append((pos, 9 + length))
                if self._small(head + f.read(length), pos):
                    break
            pos = end
        if self.finished is False:
            self.problems.insert(0, Problem("the writer did not finish (no footer)", damage=False))
        self._count_from_indexes()

    def _small(self, data: bytes, pos: int) -> bool:
        """Register a small record; True at the footer."""
        try:
            record = _parse(data)
        except Exception as exc:  # noqa: BLE001
            self.problems.append(Problem(f"the record at byte {pos} is unreadable ({type(exc).__name__}: {exc})"))
            return False
        if isinstance(record, Footer):
            self.finished = True
            return True
        self._register(record)
        if isinstance(record, Header):
            self.header = record
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            self.attachment_list.append((record.name, record.media_type, len(record.data)))
        return False

    def _register(self, record) -> None:
        if isinstance(record, Schema):
            self.schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            self.channels.setdefault(record.id, record)

    @staticmethod
    def _pairs(body: bytes) -> tuple[int, np.ndarray] | None:
        """(channel, [[log time, offset], ...]) of a message index record's body."""
        if len(body) < 6 or (len(body) - 6) % 16:
            return None
        return int.from_bytes(body[:2], "little"), np.frombuffer(body, dtype="<u8", offset=6).reshape(-1, 2)

    def _index_seen(self, segment: Segment, body: bytes, pos: int) -> None:
        """A message index met by the scan: where it is, and its channel's count and span."""
        parsed = self._pairs(body)
        if parsed is None:
            self.problems.append(Problem(f"the message index at byte {pos} is unreadable"))
            return
        cid, pairs = parsed
        segment.index_offsets[cid] = pos
        times = pairs[:, 0].astype(np.int64)
        segment.spans[cid] = (len(times), int(times.min()), int(times.max())) if len(times) else (0, 0, 0)
        segment.channels = set(segment.index_offsets)

    def _count_from_indexes(self) -> None:
        if self.segments and all(s.chunk and s.spans for s in self.segments):
            self.counts = {}
            for s in self.segments:
                for cid, (n, _, _) in s.spans.items():
                    self.counts[cid] = self.counts.get(cid, 0) + n

    def message_index(self, segment: Segment, cid: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(log times, offsets in the chunk) of a channel's messages in a segment, read from its
        message index (not kept: a long log has millions)."""
        offset = segment.index_offsets.get(cid)
        if offset is None:
            return None
        self.file.seek(offset)
        head = self.file.read(9)
        if len(head) < 9 or head[0] != Opcode.MESSAGE_INDEX:
            return None
        parsed = self._pairs(self.file.read(int.from_bytes(head[1:], "little")))
        if parsed is None or parsed[0] != cid:
            return None
        pairs = parsed[1].astype(np.int64)
        return pairs[:, 0], pairs[:, 1]

    def attachments(self) -> list[Attachment]:
        """The attachment records (read when first asked for)."""
        if self._attachments is None:
            records = [self._record_at(offset, length) for offset, length in self._attachment_offsets]
            self._attachments = [r for r in records if isinstance(r, Attachment)]
        return self._attachments

    # -- reading messages ------------------------------------------------------------------------

    def load(self, segment: Segment, register_only: bool = False) -> dict[int, tuple[list[int], list[bytes]]]:
        """The messages of a segment per channel (raises on damage)."""
        self.file.seek(segment.offset)
        data = self.file.read(segment.length)
        if len(data) < segment.length:
            raise ValueError("the file ends inside it")
        if segment.chunk:
            chunk = _parse(data)
            if not isinstance(chunk, Chunk):
                raise ValueError("not a chunk record")
            if chunk.uncompressed_size > max(256 << 20, 2000 * len(chunk.data)):
                raise ValueError(f"implausible uncompressed size {chunk.uncompressed_size}")
            stream, size = get_chunk_data_stream(chunk, validate_crc=True)
            data = stream.read(size)
            if len(data) != chunk.uncompressed_size:
                raise ValueError(f"{len(data)} bytes uncompressed, the chunk says {chunk.uncompressed_size}")
            indexes = {c: self.message_index(segment, c) for c in sorted(segment.channels or ())}
            if not register_only and indexes and all(i is not None for i in indexes.values()):
                fast = chunk_records.indexed(data, {c: i[1] for c, i in indexes.items()})
                if fast is not None:
                    return fast
        return chunk_records.walk(data, lambda raw: self._register(_parse(raw)), register_only)

    def ensure_channels(self) -> None:
        """Register the channels declared only inside chunks (as the official mcap writer does)
        when the scan found none or the message indexes name channels not yet declared."""
        indexed = set().union(*(s.channels or set() for s in self.segments))
        if not self._discovered and (not self.channels or not indexed <= set(self.channels)):
            self._discover()

    def _discover(self) -> None:
        """Register every channel declared anywhere (for messages met before their channel in
        log-time order)."""
        self._discovered = True
        for segment in self.segments:
            try:
                self.load(segment, register_only=True)
            except Exception:  # noqa: BLE001 - reported when the segment is read
                pass

    def _groups(self) -> Iterator[list[Segment]]:
        group: list[Segment] = []
        top = -1
        for s in sorted(self.segments, key=lambda s: (s.start_ns, s.offset)):
            if group and s.start_ns >= top:
                yield group
                group = []
            group.append(s)
            top = max(top, s.end_ns)
        if group:
            yield group

    def blocks(self, channel_ids: set[int] | None = None) -> Iterator[Block]:
        """The messages (of the given channels) group by group in log-time order."""
        for group in self._groups():
            horizon = max(s.end_ns for s in group)
            wanted = [s for s in group if channel_ids is None or s.channels is None or s.channels & channel_ids]
            merged: dict[int, tuple[list[int], list[bytes]]] = {}
            for segment in sorted(wanted, key=lambda s: s.offset):
                try:
                    loaded = self.load(segment)
                except Exception as exc:  # noqa: BLE001 - damage is reported, reading goes on
                    kind = "chunk" if segment.chunk else "records"
                    self.problems.append(
                        Problem(
                            f"the {kind} at bytes {segment.offset}-{segment.offset + segment.length} (log times "
                            f"{seconds(segment.start_ns)} .. {seconds(segment.end_ns)} s) is unreadable "
                            f"({type(exc).__name__}: {exc}); its messages are missing",
                            segment.start_ns,
                            segment.end_ns,
                        )
                    )
                    continue
                for cid, (stamps, payloads) in loaded.items():
                    entry = merged.setdefault(cid, ([], []))
                    entry[0].extend(stamps)
                    entry[1].extend(payloads)
            yield Block(self._ordered(merged, channel_ids, group), horizon)

    def _ordered(self, merged, channel_ids, group) -> dict[int, tuple[np.ndarray, list[bytes]]]:
        out = {}
        unknown = [cid for cid in merged if cid not in self.channels]
        if unknown and not self._discovered:
            self._discover()
        for cid, (stamps, payloads) in merged.items():
            if cid not in self.channels:
                self.problems.append(
                    Problem(
                        f"{len(stamps)} messages of channel id {cid}, which no channel record declares, are left out",
                        min(stamps),
                        max(stamps),
                    )
                )
                continue
            if channel_ids is not None and cid not in channel_ids:
                continue
            times = np.array(stamps, dtype=np.int64)
            if len(times) > 1 and np.any(times[1:] < times[:-1]):
                order = np.argsort(times, kind="stable")
                times, payloads = times[order], [payloads[i] for i in order]
            low, high = min(s.start_ns for s in group), max(s.end_ns for s in group)
            if len(times) and (times[0] < low or times[-1] > high):
                self.problems.append(
                    Problem(
                        f"{self.channels[cid].topic}: messages outside the log times their chunk "
                        f"declares ({seconds(int(times[0]))} .. {seconds(int(times[-1]))} s)"
                    )
                )
            out[cid] = (times, payloads)
        return out


def _name(op: int) -> str:
    try:
        return Opcode(op).name.lower().replace("_", " ")
    except ValueError:
        return f"opcode {op:#04x}"
