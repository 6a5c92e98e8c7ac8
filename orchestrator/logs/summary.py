"""A log summarised for people: what ``frictwin logs info`` prints.

Everything comes from the file's summary and indexes (statistics, chunk and message indexes,
metadata and attachment indexes): no message is decoded, so a log of any length is summarised
in about the time its summary takes to read. A file without a summary (a ``.part``) is scanned
for its record heads and message indexes instead; only chunks without a message index are
decompressed to count their messages.
"""

from __future__ import annotations

from pathlib import Path

from orchestrator.errors import UserError
from orchestrator.logs import reader
from orchestrator.logs.source import LogSource, seconds


def _spans(source: LogSource) -> dict[int, list]:
    """Channel id -> [messages, first log time, last log time], from the indexes (a chunk
    without one is read for its message heads)."""
    if source.indexed and source.counts is not None:
        return {cid: [n, *_span(source, cid)] for cid, n in source.counts.items()}
    out: dict[int, list] = {}
    for segment in source.segments:
        if segment.spans:
            spans = segment.spans
        else:
            try:
                spans = {cid: (len(v[0]), min(v[0]), max(v[0])) for cid, v in source.load(segment).items() if v[0]}
            except Exception:  # noqa: BLE001 - a damaged chunk: counted as unreadable below
                continue
        for cid, (n, low, high) in spans.items():
            if n:
                entry = out.setdefault(cid, [0, low, high])
                entry[0] += n
                entry[1], entry[2] = min(entry[1], low), max(entry[2], high)
    return out


def _span(source: LogSource, cid: int) -> tuple[int | None, int | None]:
    """First and last log time of a channel: the message indexes of its first and last chunks."""
    chosen = [s for s in source.segments if s.channels is None or cid in s.channels]
    first = last = None
    for s in sorted(chosen, key=lambda x: x.start_ns):
        if first is not None and s.start_ns >= first:
            break
        index = source.message_index(s, cid)
        times = None if index is None else index[0]
        low = int(times.min()) if times is not None and len(times) else (s.start_ns if times is None else None)
        if low is not None:
            first = low if first is None else min(first, low)
    for s in sorted(chosen, key=lambda x: -x.end_ns):
        if last is not None and s.end_ns <= last:
            break
        index = source.message_index(s, cid)
        times = None if index is None else index[0]
        high = int(times.max()) if times is not None and len(times) else (s.end_ns if times is None else None)
        if high is not None:
            last = high if last is None else max(last, high)
    return first, last


def _run_lines(metadata: dict) -> list[str]:
    run = metadata.get("frictwin.run", {})
    if not run:
        return []
    lines = [
        f"  scenario  {run.get('scenario', '?')} ({run.get('scenario_file', '')})",
        f"  run       step {run.get('step_size')} s, stop {run.get('stop_time')} s, "
        f"coupling {run.get('coupling')}, seed {run.get('seed')}, frictwin {run.get('frictwin_version')}",
    ]
    for inst in filter(None, run.get("instances", "").split(",")):
        lines.append(
            f"  instance  {inst}: {run.get(f'{inst}.model')} "
            f"(FMI {run.get(f'{inst}.fmi_version')}) {run.get(f'{inst}.path')}"
        )
    return lines


def info(path: Path) -> str:
    """A human-readable summary of a log."""
    with LogSource(Path(path)) as source:
        source.ensure_channels()
        damage = [p.text for p in source.problems if p.damage]
        if not source.channels and not source.metadata and damage:
            raise UserError(f"{source.path}: not a readable MCAP log ({damage[0]})")
        status = reader.status(source.metadata, source.finished)
        problems = [p.text for p in source.problems]
        lines = [f"{source.path}", f"  status    {status}" + ("" if source.finished else " — file not finished")]
        if source.header is not None and source.header.library:
            lines.append(f"  written   by {source.header.library}")
        result = source.metadata.get("frictwin.result", {})
        if result.get("message"):
            lines.append(f"  message   {result['message']}")
        lines += _run_lines(source.metadata)
        spans = _spans(source)
        problems += [p.text for p in source.problems[len(problems) :]]
        for cid, dec in reader.decoders(source).items():
            n, first, last = spans.get(cid, [0, None, None])
            span = f"{seconds(first)} .. {seconds(last)} s" if n else "empty"
            text = f"  topic     {dec.topic}: {n} messages, {span}, "
            if dec.readable:
                fields = dec.fields()
                text += (
                    f"fields {', '.join(s.describe() for s in fields.values())}" if fields else "fields not declared"
                )
            else:
                schema = source.schemas.get(source.channels[cid].schema_id)
                what = f" (schema {schema.name}, {schema.encoding})" if schema is not None else ""
                text += f"message encoding {dec.encoding}{what}: not readable by frictwin (it reads json)"
            lines.append(text)
        for name, media_type, size in source.attachment_list:
            lines.append(f"  attached  {name} ({media_type}, {size} bytes)")
        lines += [f"  problem   {p}" for p in problems]
        return "\n".join(lines)
