"""``frictwin logs recover``: a log whose writer never finished (``X.mcap.part``) made whole.

Every message that can still be read is written again, byte for byte with its log time, with the
schemas, channels, metadata and attachments, into a finished MCAP file (``mcap_writer``) that any
reader reads; its ``frictwin.result`` says ``recovered``, what was lost and the times kept. The
output appears under its name only when complete; an existing file is never replaced.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError
from orchestrator.logs import layout
from orchestrator.logs.log_file import holder
from orchestrator.logs.mcap_writer import BatchWriter
from orchestrator.logs.source import LogSource, seconds

RECOVERED = "recovered"  # the frictwin.result status of a recovered log


def default_output(part: Path) -> Path:
    """``X.mcap.part`` -> ``X.mcap`` (anything else -> ``X.recovered.mcap``)."""
    if part.name.endswith(".mcap.part"):
        return part.with_name(part.name[: -len(".part")])
    return part.with_name(f"{part.stem}.recovered.mcap")


def _copy(source: LogSource, writer: BatchWriter) -> tuple[int, int | None, int | None, int]:
    """Schemas, channels, metadata, attachments and messages into ``writer``; (samples per
    channel at most, first and last log time, messages)."""
    schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in source.schemas.items()}
    channel_ids: dict[int, int] = {}

    def channel(cid: int) -> int | None:
        if cid not in channel_ids and cid in source.channels:
            ch = source.channels[cid]
            if ch.schema_id and ch.schema_id not in schema_ids and ch.schema_id in source.schemas:
                s = source.schemas[ch.schema_id]
                schema_ids[ch.schema_id] = writer.register_schema(s.name, s.encoding, s.data)
            channel_ids[cid] = writer.register_channel(
                ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0), dict(ch.metadata)
            )
        return channel_ids.get(cid)

    for cid in source.channels:
        channel(cid)
    for name, data in source.metadata.items():
        if name != layout.RESULT_METADATA:
            writer.add_metadata(name, data)
    for a in source.attachments():
        writer.add_attachment(
            name=a.name, media_type=a.media_type, data=a.data, log_time=a.log_time, create_time=a.create_time
        )
    counts: dict[int, int] = {}
    first = last = None
    for block in source.blocks():
        kept = {channel(cid): m for cid, m in block.messages.items() if channel(cid) is not None}
        if not kept:
            continue
        for cid, (times, _) in kept.items():
            counts[cid] = counts.get(cid, 0) + len(times)
            first = int(times[0]) if first is None else min(first, int(times[0]))
            last = int(times[-1]) if last is None else max(last, int(times[-1]))
        stamps = [times for times, _ in kept.values()]
        if all(len(s) == len(stamps[0]) and (s == stamps[0]).all() for s in stamps):  # rows, as frictwin writes
            writer.add_batch(stamps[0], list(kept), [data for _, data in kept.values()])
        else:
            for cid, (times, data) in kept.items():
                writer.add_batch(times, [cid], [data])
    return max(counts.values(), default=0), first, last, sum(counts.values())


def _publish(tmp: Path, out: Path) -> None:
    """Give the finished file its name, never replacing one that appeared meanwhile."""
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o666 & ~umask)
    try:
        os.link(tmp, out)  # atomic, and fails if ``out`` exists
    except FileExistsError:
        raise
    except OSError:  # a file system without hard links
        if out.exists():
            raise FileExistsError(out) from None
        os.replace(tmp, out)


@contextmanager
def _not_being_written(part: Path) -> Iterator[None]:
    """Holds a shared lock on ``part`` while it is read; UserError when its writer, a run still
    going, holds its exclusive lock (the recovered log would be a copy of a log still growing)."""
    try:
        fd = os.open(part, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        yield  # LogSource says why it cannot be read
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserError(
                f"{part}: a run is still writing this log ({holder(fd)}); it finishes the log itself, "
                "recover it only if that run ends without doing so"
            ) from None
        except OSError:
            pass  # a file system without flock: nothing to tell
        yield
    finally:
        os.close(fd)


def recover(part: Path, out: Path | None = None) -> tuple[Path, str]:
    """Write the readable content of ``part`` as a finished log ``out``; (out, what was kept)."""
    part = Path(part)
    out = Path(out) if out is not None else default_output(part)
    if out.suffix != ".mcap":
        raise UserError(f"-o {out}: the log must be an .mcap file")
    if out.exists() or out.is_symlink():
        raise UserError(f"{out}: already exists; recover into another file with -o")
    with _not_being_written(part), LogSource(part) as source:
        source.ensure_channels()
        if not source.channels:
            raise UserError(f"{part}: nothing to recover (no channel; {'; '.join(p.text for p in source.problems)})")
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as stream:
                writer = BatchWriter(stream)
                header = source.header
                writer.start(
                    library=header.library if header else layout.LIBRARY, profile=header.profile if header else ""
                )
                samples, first, last, messages = _copy(source, writer)
                lost = "; ".join(p.text for p in source.problems) or "nothing"
                before = source.metadata.get(layout.RESULT_METADATA)
                earlier = (
                    f"; the writer had recorded: {before.get('status')} {before.get('message', '')}".rstrip()
                    if before
                    else ""
                )
                kept = (
                    f"{messages} messages, log times {seconds(first)} .. {seconds(last)} s"
                    if messages
                    else "no message"
                )
                message = f"recovered from {part.name}: {kept}; lost: {lost}{earlier}"
                writer.add_metadata(
                    layout.RESULT_METADATA,
                    layout.result_metadata(RECOVERED, message, samples, repr(last / NS) if last is not None else "nan"),
                )
                writer.finish()
            _publish(Path(tmp), out)
        except FileExistsError:
            raise UserError(f"{out}: already exists; recover into another file with -o") from None
        finally:
            Path(tmp).unlink(missing_ok=True)
    return out, message
