"""An MCAP writer for whole batches of messages.

mcap's ``Writer`` builds every message record field by field, which costs more than a
co-simulation step; here a batch is one chunk whose records are laid out in bulk: ``add_batch``
packs given payloads, ``add_chunk`` takes records already laid out (``messages.ChunkEncoder``).
Everything else (header, schemas, channels, metadata, attachments, indexes, statistics, summary,
footer) is written with mcap's own record classes, so the files are plain MCAP that mcap's
readers and Foxglove read.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from typing import BinaryIO

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
_HEADER = np.dtype(
    [
        ("opcode", "u1"),
        ("length", "<u8"),
        ("channel", "<u2"),
        ("sequence", "<u4"),
        ("log_time", "<u8"),
        ("publish_time", "<u8"),
    ]
)  # a message record's 31-byte head
HEADER_SIZE = _HEADER.itemsize
_AT = np.arange(HEADER_SIZE, dtype=np.int64)
MESSAGE_OPCODE = int(Opcode.MESSAGE)
LEVEL = 1  # zstd's level 1: on our chunks faster than 3 and smaller (docs/performance.md)

__all__ = [
    "HEADER_SIZE",
    "LEVEL",
    "MAGIC",
    "MESSAGE_OPCODE",
    "BatchWriter",
    "compressor",
    "fill_headers",
    "fill_lengths",
    "head_template",
]


def compressor(level: int = LEVEL) -> zstandard.ZstdCompressor:
    """The chunks' zstd compressor. At level 1 with a 128 KiB window and a 4 Ki-entry hash table
    (instead of 512 KiB and 16 Ki), which on our chunks is faster and as small."""
    if level != LEVEL:
        return zstandard.ZstdCompressor(level=level)
    return zstandard.ZstdCompressor(
        compression_params=zstandard.ZstdCompressionParameters.from_level(level, window_log=17, hash_log=12)
    )


def fill_headers(raw: bytearray, lengths: np.ndarray, channels: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """Write the heads of message records laid out back to back in ``raw`` (each a 31-byte
    placeholder, then its payload of ``lengths[i]`` bytes): channel, log time = publish time =
    ``stamps[i]``, sequence 0. The records' offsets."""
    n = len(lengths)
    starts = np.zeros(n, dtype=np.int64)
    np.cumsum(HEADER_SIZE + lengths[:-1], out=starts[1:])
    heads = np.zeros(n, dtype=_HEADER)
    heads["opcode"] = Opcode.MESSAGE
    heads["length"] = 22 + lengths
    heads["channel"] = channels
    heads["log_time"] = heads["publish_time"] = stamps
    np.frombuffer(raw, dtype=np.uint8)[(starts[:, None] + _AT).ravel()] = np.frombuffer(heads.tobytes(), np.uint8)
    return starts


_VARYING = np.r_[1:9, 15:31]  # the bytes of a head that differ between a channel's messages


def head_template(channel: int) -> bytes:
    """A message record's head for ``channel`` with zeros where ``fill_lengths`` writes: the
    length, log time and publish time (sequence 0)."""
    return struct.pack("<BQHIQQ", Opcode.MESSAGE, 0, channel, 0, 0, 0)


def fill_lengths(raw: bytearray, lengths: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """``fill_headers`` for records whose heads are ``head_template``s: only their lengths and
    times are written. The records' offsets."""
    n = len(lengths)
    starts = np.zeros(n, dtype=np.int64)
    np.cumsum(HEADER_SIZE + lengths[:-1], out=starts[1:])
    varying = np.empty((n, 3), dtype="<u8")
    varying[:, 0] = 22 + lengths
    varying[:, 1] = varying[:, 2] = stamps
    np.frombuffer(raw, dtype=np.uint8)[(starts[:, None] + _VARYING).ravel()] = varying.view(np.uint8).ravel()
    return starts


class BatchWriter:
    """Write an MCAP file: ``start``, registrations, ``add_batch`` per chunk, ``finish``."""

    def __init__(self, stream: BinaryIO, level: int = LEVEL) -> None:
        self.stream = stream
        self.offset = 0
        self.schemas: list[Schema] = []
        self.channels: list[Channel] = []
        self.chunk_indexes: list[ChunkIndex] = []
        self.metadata_indexes: list[MetadataIndex] = []
        self.attachment_indexes: list[AttachmentIndex] = []
        self.stats = Statistics(
            attachment_count=0,
            channel_count=0,
            channel_message_counts=defaultdict(int),
            chunk_count=0,
            message_count=0,
            message_end_time=0,
            message_start_time=0,
            metadata_count=0,
            schema_count=0,
        )
        self.compressor = compressor(level)

    def _write(self, data: bytes) -> None:
        self.stream.write(data)
        self.offset += len(data)

    def _record(self, record) -> int:
        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        start = self.offset
        self._write(data)
        return start, len(data)

    def start(self, library: str, profile: str = "") -> None:
        self._write(MAGIC)
        self._record(Header(profile=profile, library=library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self.schemas) + 1, name=name, encoding=encoding, data=data)
        self.schemas.append(schema)
        self.stats.schema_count += 1
        self._record(schema)
        return schema.id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str] | None = None
    ) -> int:
        channel = Channel(
            id=len(self.channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=metadata or {},
        )
        self.channels.append(channel)
        self.stats.channel_count += 1
        self._record(channel)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        start, length = self._record(Metadata(name=name, metadata=data))
        self.metadata_indexes.append(MetadataIndex(offset=start, length=length, name=name))
        self.stats.metadata_count += 1

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int = 0, create_time: int = 0) -> None:
        start, length = self._record(
            Attachment(create_time=create_time, log_time=log_time, name=name, media_type=media_type, data=data)
        )
        self.attachment_indexes.append(
            AttachmentIndex(
                offset=start,
                length=length,
                log_time=log_time,
                create_time=create_time,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )
        self.stats.attachment_count += 1

    def add_batch(self, stamps: np.ndarray, channel_ids: list[int], payloads: list[list[bytes]]) -> None:
        """One chunk: for every stamp, one message per channel (payloads[channel][row]), in time
        order, log time = publish time; then its message indexes. Headers are packed in bulk."""
        rows, n = len(stamps), len(channel_ids)
        if rows == 0:
            return
        interleaved = [p for row in zip(*payloads, strict=True) for p in row]
        lengths = np.fromiter(map(len, interleaved), dtype=np.int64, count=rows * n)
        parts = [b"\0" * HEADER_SIZE] * (2 * rows * n)
        parts[1::2] = interleaved
        raw = bytearray(b"".join(parts))
        starts = fill_headers(
            raw,
            lengths,
            np.tile(np.asarray(channel_ids, dtype=np.uint16), rows),
            np.repeat(np.asarray(stamps, dtype=np.uint64), n),
        )
        self.add_chunk(stamps, channel_ids, raw, starts.reshape(rows, n))

    def add_chunk(self, stamps: np.ndarray, channel_ids: list[int], raw: bytes | bytearray, starts: np.ndarray) -> None:
        """One chunk of message records already laid out (``raw``: for every stamp one record per
        channel, ``starts[row, channel]`` their offsets, as ``fill_headers`` made them); then its
        message indexes."""
        rows, n = starts.shape
        if rows == 0:
            return
        first, last = int(stamps[0]), int(stamps[-1])
        compressed, crc, size = self.compressor.compress(raw), zlib.crc32(raw), len(raw)
        chunk_start, chunk_length = self._record(
            Chunk(
                compression="zstd",
                data=compressed,
                message_start_time=first,
                message_end_time=last,
                uncompressed_crc=crc,
                uncompressed_size=size,
            )
        )
        offsets, index_start = {}, self.offset
        pairs = np.empty((rows, 2), dtype="<u8")
        pairs[:, 0] = stamps
        for c, cid in enumerate(channel_ids):
            offsets[cid] = self.offset
            pairs[:, 1] = starts[:, c]
            body = struct.pack("<HI", cid, 16 * rows) + pairs.tobytes()
            self._write(struct.pack("<BQ", Opcode.MESSAGE_INDEX, len(body)) + body)
            self.stats.channel_message_counts[cid] += rows
        self.chunk_indexes.append(
            ChunkIndex(
                message_start_time=first,
                message_end_time=last,
                chunk_start_offset=chunk_start,
                chunk_length=chunk_length,
                message_index_offsets=offsets,
                message_index_length=self.offset - index_start,
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=size,
            )
        )
        st = self.stats
        st.message_start_time = first if st.message_count == 0 else min(st.message_start_time, first)
        st.message_end_time = max(st.message_end_time, last)
        st.message_count += rows * n
        st.chunk_count += 1

    def flush(self) -> None:
        self.stream.flush()

    def finish(self) -> None:
        """Data end, summary (schemas, channels, statistics, indexes), footer, magic."""
        self._record(DataEnd(data_section_crc=0))
        summary_start = self.offset
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []
        groups = [
            (Opcode.SCHEMA, self.schemas),
            (Opcode.CHANNEL, self.channels),
            (Opcode.STATISTICS, [self.stats]),
            (Opcode.CHUNK_INDEX, self.chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self.attachment_indexes),
            (Opcode.METADATA_INDEX, self.metadata_indexes),
        ]
        for opcode, records in groups:
            if not records:
                continue
            begin = builder.count
            for record in records:
                record.write(builder)
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode, group_start=summary_start + begin, group_length=builder.count - begin
                )
            )
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc)
        self._write(summary)
        self._record(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc))
        self._write(MAGIC)
        self.stream.flush()
