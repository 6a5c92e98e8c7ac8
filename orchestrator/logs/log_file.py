"""The writer of a frictwin log (the layout of ``orchestrator.logs.layout``), for the recorder
and for imported results.

It writes ``OUT.mcap.part`` and renames it once finished, so a ``.part`` is a log whose writer
never finished. One writer per file (created with ``O_EXCL``, locked with ``flock``); every
``write`` is one chunk straight to the file, undone if it fails, so a killed process loses at
most the last batch; a deleted folder is made again. A run that did not complete never replaces
an existing ``OUT.mcap`` (``OUT-<status>.mcap`` beside it). Errors are ``OutputError``.
"""

from __future__ import annotations

import copy
import fcntl
import os
import threading
from pathlib import Path

import numpy as np

from orchestrator.cosim.slaves.values import ObjectTable
from orchestrator.errors import UserError
from orchestrator.files import output_file
from orchestrator.logs import layout
from orchestrator.logs.mcap_writer import BatchWriter
from orchestrator.logs.messages import CdrChunkEncoder, ChunkEncoder, channel_format, format_payloads

__all__ = ["LogFile", "OutputError", "beside", "channel_format", "format_payloads"]


class OutputError(UserError):
    """A log that cannot be written (busy, a folder, a full disk, its folder deleted): one line
    naming the file."""


def beside(path: Path, status: str) -> Path:
    """Where a log that did not complete goes when ``path`` holds a finished one: ``OUT-<status>.mcap``."""
    return path.with_name(f"{path.stem}-{status}{path.suffix}")


def holder(fd: int) -> str:
    """The process holding the flock of the open file ``fd`` (from /proc/locks, on Linux)."""
    st = os.fstat(fd)
    key = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    try:
        with open("/proc/locks") as locks:
            for line in locks:
                parts = line.split()
                if len(parts) >= 6 and parts[1] == "FLOCK" and parts[5] == key:
                    pid = parts[4]
                    try:
                        command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
                    except OSError:
                        command = ""
                    return f"process {pid}" + (f" ({command[:120]})" if command else "")
    except OSError:
        pass
    return "another process"


def _exclusive(part: Path, stale: str) -> int:
    """The new ``.part``, created exclusively and locked; OutputError when it cannot be."""
    try:
        part.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{exc.filename or part.parent}: cannot make the log's folder ({exc.strerror})") from None
    if not os.access(part.parent, os.W_OK | os.X_OK):
        raise OutputError(f"{part.parent}: the log's folder is not writable")
    for _ in range(2):
        try:
            fd = os.open(part, os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666)
        except FileExistsError:
            _refuse_existing(part, stale)
            continue
        except OSError as exc:
            raise OutputError(f"{part}: cannot write ({exc.strerror})") from None
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # new and ours: cannot be held
        return fd
    raise OutputError(f"{part}: another writer keeps making this file")


def _refuse_existing(part: Path, stale: str) -> None:
    """An existing ``.part``: refused when a live writer holds it (naming it) or, unless
    ``stale == "replace"``, when it was left by one that died; else removed."""
    try:
        fd = os.open(part, os.O_RDONLY)
    except FileNotFoundError:
        return  # gone meanwhile: try again
    except OSError as exc:
        raise OutputError(f"{part}: exists and cannot be opened ({exc.strerror})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputError(
                f"{part}: another run is writing this log ({holder(fd)}); choose another -o or wait for it"
            ) from None
        if stale != "replace":
            raise OutputError(
                f"{part}: left by a run that did not finish; recover its samples with "
                f"'frictwin logs recover {part}' or delete it"
            )
        part.unlink(missing_ok=True)
    finally:
        os.close(fd)


class _Stream:
    """A file descriptor as the BatchWriter's stream: every write goes to the file at once."""

    def __init__(self, fd: int) -> None:
        self.fd = fd

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self.fd, view) :]

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class LogFile:
    """A frictwin log being written: ``OUT.mcap.part`` until ``close`` renames it.

    ``channels`` are (instance, model, signals, columns): one topic per instance whose fields
    are the signals, taken from those columns of the value rows handed to ``write``: one column
    per Float64 signal; a signal with an FMI ``type`` and ``shape`` (``system.Signal``) starts at
    its column and is decoded as ``cosim.values`` encodes it, strings and binary values through
    ``objects`` (the run's ``ObjectTable``). ``encoding="cdr"``: the channels of Float64 scalars
    are ROS 2 CDR (``layout.cdr_fields``), the others JSON. ``rows`` and ``last_ns`` count what
    was written.
    """

    def __init__(
        self,
        path: Path,
        channels: list[tuple[str, str, list, list[int]]],
        metadata: dict[str, dict[str, str]],
        attachments: list[tuple[str, str, bytes]] = (),
        objects: ObjectTable | None = None,
        stale: str = "replace",
        encoding: str = "json",
    ) -> None:
        if encoding not in layout.ENCODINGS:
            raise OutputError(f"{path}: unknown encoding {encoding!r} (expected {' or '.join(layout.ENCODINGS)})")
        self.encoding = encoding
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.lock = threading.RLock()
        self.closed = False
        self.where: Path | None = None  # the finished file, once closed
        self.rows, self.last_ns = 0, None
        if self.path.is_dir():
            raise OutputError(f"{self.path}: is a folder, not a log file")
        output_file(self.path, "", "log file"), output_file(self.part, "", "log file")  # never over a FIFO, a device
        self.stream = _Stream(_exclusive(self.part, stale))
        try:
            self.writer = BatchWriter(self.stream)
            self.channels = []
            self._guarded(lambda: self._start(channels, metadata, attachments))
        except BaseException:
            self.discard()
            raise
        self.objects = objects

    def _start(self, channels, metadata, attachments) -> None:
        self.writer.start(library=layout.LIBRARY)
        for instance, model, signals, columns in channels:
            fmt = channel_format(signals, columns, self.encoding)
            name, schema_encoding, data, message_encoding = layout.channel_schema(instance, model, signals, fmt.cdr)
            sid = self.writer.register_schema(name, schema_encoding, data)
            cid = self.writer.register_channel(layout.topic(instance), message_encoding, sid)
            self.channels.append((cid, fmt))
        formats, ids = [f for _, f in self.channels], [cid for cid, _ in self.channels]
        self.encoder = (
            CdrChunkEncoder(formats, ids) if formats and all(f.cdr for f in formats) else ChunkEncoder(formats, ids)
        )
        for name, data in metadata.items():
            self.writer.add_metadata(name, data)
        for name, media_type, data in attachments:
            self.writer.add_attachment(name=name, media_type=media_type, data=data)

    def _chunk(self, times_ns: np.ndarray, values: np.ndarray):
        """A function writing the rows' chunk: laid out in bulk (``ChunkEncoder``), or from each
        channel's messages (``format_payloads``) when a channel holds other values than floats."""
        ids = [cid for cid, _ in self.channels]
        if self.encoder.bulk:
            raw, starts = self.encoder.encode(times_ns, values)
            return lambda: self.writer.add_chunk(times_ns, ids, raw, starts)
        payloads = format_payloads([f for _, f in self.channels], times_ns, values, self.objects)
        return lambda: self.writer.add_batch(times_ns, ids, payloads)

    def add_channel(self, topic: str, schema_name: str, schema: bytes) -> int:
        """Another JSON channel (``/frictwin/events``), written with ``write_messages``; its id."""
        with self.lock:
            ids: list[int] = []
            self._guarded(
                lambda: ids.append(
                    self.writer.register_channel(
                        topic,
                        layout.MESSAGE_ENCODING,
                        self.writer.register_schema(schema_name, layout.SCHEMA_ENCODING, schema),
                    )
                )
            )
            return ids[0]

    def write_messages(self, channel: int, times_ns: list[int], payloads: list[bytes]) -> None:
        """One chunk of messages of a channel of ``add_channel`` (nothing once closed)."""
        with self.lock:
            if payloads and not self.closed:
                stamps = np.asarray(times_ns, dtype=np.int64)
                self._guarded(lambda: self.writer.add_batch(stamps, [channel], [payloads]))

    def write(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        """One chunk: the rows' messages in time order, written to the file at once (nothing
        once closed). OutputError if it cannot be written, or after it was written into a
        folder made again because the old one was deleted."""
        rows = len(times_ns)
        if rows == 0:
            return
        chunk = self._chunk(times_ns, values) if self.channels else None
        with self.lock:
            if self.closed:
                return
            rescued = self._rescue_if_deleted()
            if chunk is not None:
                self._guarded(chunk)
            self.rows, self.last_ns = self.rows + rows, int(times_ns[-1])
            if rescued:
                raise OutputError(f"{self.part}: {rescued}")

    def close(self, result: dict[str, str], complete: bool = True) -> Path:
        """Add the result metadata (``layout.result_metadata``), finish the file, fsync it and
        give it its final name (``complete=False`` and an existing log: ``beside`` it); the
        file's path. Once closed, the path it was given."""
        with self.lock:
            if self.closed:
                return self.where
            try:
                self._rescue_if_deleted()
                self._guarded(lambda: (self.writer.add_metadata(layout.RESULT_METADATA, result), self.writer.finish()))
                target = self.path if complete or not self.path.exists() else beside(self.path, result["status"])
                try:
                    os.fsync(self.stream.fd)
                    os.replace(self.part, target)
                except OSError as exc:
                    raise OutputError(f"{self.part}: cannot finish the log ({exc.strerror})") from None
                self.where = target
            except OutputError:
                self.where = self.part
                raise
            finally:
                self.closed = True
                self.stream.close()
            return target

    def discard(self) -> None:
        """Give up an unfinished log: the ``.part`` is removed."""
        with self.lock:
            self.closed = True
            self.stream.close()
            self.part.unlink(missing_ok=True)

    # -- failures -------------------------------------------------------------------------

    def _guarded(self, write) -> None:
        """Run ``write`` on the BatchWriter; if the file refuses it, cut the file back to where it
        was, restore the writer's indexes and statistics, and raise OutputError."""
        w = self.writer
        saved = (
            w.offset,
            len(w.chunk_indexes),
            len(w.metadata_indexes),
            len(w.attachment_indexes),
            len(w.schemas),
            len(w.channels),
            copy.deepcopy(w.stats),
        )
        try:
            write()
        except OSError as exc:
            w.offset = saved[0]
            del w.chunk_indexes[saved[1] :], w.metadata_indexes[saved[2] :], w.attachment_indexes[saved[3] :]
            del w.schemas[saved[4] :], w.channels[saved[5] :]
            w.stats = saved[6]
            try:
                os.ftruncate(self.stream.fd, w.offset)
                os.lseek(self.stream.fd, w.offset, os.SEEK_SET)
            except OSError:
                pass
            raise OutputError(f"{self.part}: {exc.strerror or exc}") from None

    def _rescue_if_deleted(self) -> str:
        """'' while the ``.part`` is in its folder; else (deleted, with its folder or alone) the
        folder is made again and what was written copied into a new ``.part``: what happened."""
        if os.fstat(self.stream.fd).st_nlink > 0:
            return ""
        what = f"its folder {self.part.parent} was deleted" if not self.part.parent.exists() else "it was deleted"
        try:
            fd = _exclusive(self.part, "refuse")
        except OutputError as exc:
            raise OutputError(
                f"{self.part}: {what} during the run and cannot be made again ({exc}): the log is lost"
            ) from None
        try:
            offset = 0
            while offset < self.writer.offset:
                data = os.pread(self.stream.fd, min(1 << 20, self.writer.offset - offset), offset)
                if not data:
                    break
                os.write(fd, data)
                offset += len(data)
        except OSError as exc:
            os.close(fd)
            raise OutputError(
                f"{self.part}: {what} during the run and could not be copied again ({exc.strerror}): the log is lost"
            ) from None
        self.stream.close()
        self.stream.fd = fd
        return f"{what} during the run; it was made again with everything written so far"
