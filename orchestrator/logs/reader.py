"""Reading MCAP logs into arrays: frictwin's own and any other writer's.

``read_log`` gives every message of every (or the given) topic as a ``Topic`` of columns: the
file read by ``source`` (summary or record scan, a damaged chunk reported and skipped), JSON
payloads typed by ``payloads``, signals named as ``signal_names`` says, CDR channels of float64
fields read by one ``numpy.frombuffer`` per block. Channels of other encodings are listed with
their log times but no fields. ``ChannelDecoder`` streams one channel block by block.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.records import Attachment, Channel, Schema

from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError
from orchestrator.logs import layout, payloads, signal_names
from orchestrator.logs.payloads import FieldSpec
from orchestrator.logs.source import LogSource, Problem, seconds

READABLE_ENCODING = "json"
READS = "json, and cdr of float64 fields"  # what frictwin reads, in words
_EMPTY = {"number": np.float64, "integer": np.int64, "boolean": np.bool_}


@dataclass
class Topic:
    name: str
    times_ns: np.ndarray
    fields: dict[str, np.ndarray]
    schema: dict = field(default_factory=dict)
    specs: dict[str, FieldSpec] = field(default_factory=dict)
    encoding: str = READABLE_ENCODING  # the channel's message encoding
    decodable: bool | None = None  # whether frictwin read its fields (None: when it is JSON)

    @property
    def t(self) -> np.ndarray:
        return self.times_ns / NS

    @property
    def readable(self) -> bool:
        return self.encoding == READABLE_ENCODING if self.decodable is None else self.decodable

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]


@dataclass
class Log:
    path: Path
    topics: dict[str, Topic]
    metadata: dict[str, dict[str, str]]
    attachments: list[Attachment]
    finished: bool  # the file has its footer
    problem: str = ""  # what could not be read, if anything ("; "-joined ``problems``)
    problems: list[Problem] = field(default_factory=list)

    @property
    def run(self) -> dict[str, str]:
        return self.metadata.get(layout.RUN_METADATA, {})

    @property
    def result(self) -> dict[str, str]:
        """The ``frictwin.result`` record ({} while the writer did not finish)."""
        return self.metadata.get(layout.RESULT_METADATA, {})

    @property
    def status(self) -> str:
        return status(self.metadata, self.finished)

    def topic(self, instance: str) -> Topic:
        name = layout.topic(instance)
        if name not in self.topics:
            raise UserError(f"{self.path}: no topic {name} (topics: {', '.join(self.topics)})")
        return self.topics[name]

    def signal(self, spec: str) -> tuple[np.ndarray, np.ndarray]:
        """A signal (``instance.variable``, see ``signal_names``) -> (times_ns, values)."""
        where = signal_names.split(spec, self.topics)
        if where is None:
            inst = spec.lstrip("/").partition(".")[0]
            self.topic(inst)  # no such topic: says so
            raise UserError(f"{self.path}: no signal {spec!r} (topics: {', '.join(self.topics)})")
        topic = self.topics[where[0]]
        return topic.times_ns, field_values(topic, where[1], self.path)


def status(metadata: dict[str, dict[str, str]], finished: bool) -> str:
    """A log's status: its ``frictwin.result`` status, else whether the writer finished."""
    if layout.RESULT_METADATA in metadata:
        return metadata[layout.RESULT_METADATA].get("status", "unknown")
    return "unknown (a finished log without frictwin.result)" if finished else "incomplete (the writer did not finish)"


def unreadable(topic: str, encoding: str, path: Path) -> UserError:
    return UserError(
        f"{path}: topic {topic} has message encoding {encoding!r}, which frictwin cannot read (it reads {READS})"
    )


def field_values(topic: Topic, name: str, path: Path) -> np.ndarray:
    """A field's column, or one element of an array field (``x[2]``, 1-based)."""
    if not topic.readable:
        raise unreadable(topic.name, topic.encoding, path)
    if name in topic.fields:
        return topic.fields[name]
    parts = signal_names.element(name)
    spec = topic.specs.get(parts[0]) if parts else None
    if spec is not None and spec.kind == "array":
        flat = signal_names.flat_index(parts[1], spec.shape)
        if flat is None:
            raise UserError(
                f"{path}: {name} is out of range: {topic.name} field {spec.name!r} has shape "
                f"{'x'.join(map(str, spec.shape))}"
            )
        return topic.fields[spec.name][:, flat]
    raise UserError(f"{path}: topic {topic.name} has no field {name!r} (fields: {', '.join(topic.fields)})")


def topic_names(channels: dict[int, Channel]) -> dict[int, str]:
    """A topic name per channel; a topic that several channels share gets ``#<id>`` after the first."""
    names, seen = {}, set()
    for cid, channel in channels.items():
        names[cid] = channel.topic if channel.topic not in seen else f"{channel.topic}#{cid}"
        seen.add(channel.topic)
    return names


class ChannelDecoder:
    """One channel's messages into typed columns, block after block (the fields are fixed by
    the schema and the first messages; problems are kept in ``problems``)."""

    def __init__(self, topic: str, channel: Channel, schema: Schema | None) -> None:
        self.topic, self.encoding = topic, channel.message_encoding
        self.schema: dict = {}
        self.problems: dict[str, Problem] = {}
        if schema is not None and schema.encoding == layout.SCHEMA_ENCODING:
            try:
                self.schema = json.loads(schema.data)
                if payloads.deeper(self.schema, payloads.MAX_DEPTH):
                    raise ValueError("too deep")
            except (ValueError, RecursionError):
                self.schema = {}
                self.problems["schema"] = Problem(
                    f"{topic}: its jsonschema is not JSON of at most {payloads.MAX_DEPTH} levels; "
                    "fields taken from the data"
                )
        self.declared = payloads.specs_from_schema(self.schema) if isinstance(self.schema, dict) else {}
        self.numbers = bool(self.declared) and all(  # every field a float (frictwin's): orjson parses it
            s.kind == "number" or (s.kind == "array" and s.element == "number") for s in self.declared.values()
        )
        self.specs: dict[str, FieldSpec] | None = None
        self.top: set[str] = set()
        self.cdr: np.dtype | None = None  # a CDR channel of float64 fields: its messages' layout
        if (
            self.encoding == layout.CDR_MESSAGE_ENCODING
            and schema is not None
            and schema.encoding == layout.CDR_SCHEMA_ENCODING
        ):
            names = layout.ros2msg_fields(schema.data)
            if names is not None:
                self.cdr = layout.cdr_dtype(names)
                self.specs = {n: FieldSpec(n, (n,), "number") for n in names if n != "t"}

    @property
    def readable(self) -> bool:
        return self.encoding == READABLE_ENCODING or self.cdr is not None

    def fields(self) -> dict[str, FieldSpec]:
        return (
            self.specs
            if self.specs is not None
            else {n: s if s.kind else FieldSpec(n, s.path, "number") for n, s in self.declared.items()}
        )

    def _note(self, key: str, text: str, at: int | None) -> None:
        if key not in self.problems:
            self.problems[key] = Problem(text, at, at)

    def decode(self, times: np.ndarray, data: list[bytes]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(times, columns) of a block's messages; messages that are not JSON objects (or nest deeper
        than ``payloads.MAX_DEPTH``) are left out."""
        if not self.readable or not len(times):
            return times, {}
        if self.cdr is not None:
            return self._decode_cdr(times, data)
        rows, bad = payloads.parse_rows(data, self.numbers)
        if bad:
            self._note(
                "json",
                f"{self.topic}: messages that are not JSON objects of at most {payloads.MAX_DEPTH} levels are left "
                f"out (the first at t={seconds(int(times[bad[0]]))} s)",
                int(times[bad[0]]),
            )
            times = np.delete(times, bad)
        if self.specs is None and rows:
            self.specs = payloads.infer_specs(rows, self.declared)
            self.top = {s.path[0] for s in self.specs.values()} | {"t"}
        elif rows:
            extra = set().union(*rows) - self.top
            if extra:
                self._note(
                    "extra",
                    f"{self.topic}: fields {', '.join(sorted(extra))} appear only after "
                    f"t={seconds(int(times[0]))} s and are left out",
                    int(times[0]),
                )
        cols, misfits = payloads.columns(rows, self.fields())
        for name in misfits:
            self._note(
                f"misfit {name}",
                f"{self.topic}: values of {name!r} that are not {self.fields()[name].kind} read as NaN or None",
                int(times[0]),
            )
        return times, cols

    def _decode_cdr(self, times: np.ndarray, data: list[bytes]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """A block of CDR messages of float64 fields: one frombuffer over their bytes; messages
        of another size or encapsulation (big-endian, ...) are left out and noted."""
        size = self.cdr.itemsize
        table = np.frombuffer(b"".join(data), dtype=self.cdr) if len(data) * size == sum(map(len, data)) else None
        good = None if table is None else table["encapsulation"] == np.void(layout.CDR_LE)
        if table is None or not good.all():
            fits = np.fromiter((len(p) == size and p[:4] == layout.CDR_LE for p in data), bool, len(data))
            first = int(times[np.flatnonzero(~fits)[0]])
            self._note(
                "cdr",
                f"{self.topic}: CDR messages that are not little-endian {size}-byte records of its "
                f"float64 fields are left out (the first at t={seconds(first)} s)",
                first,
            )
            times = times[fits]
            table = np.frombuffer(b"".join(p for p, ok in zip(data, fits, strict=True) if ok), dtype=self.cdr)
        return times, {name: table[name].astype(np.float64) for name in self.specs}

    def empty(self) -> dict[str, np.ndarray]:
        out = {}
        for name, spec in self.fields().items():
            dtype = _EMPTY.get(spec.element if spec.kind == "array" else spec.kind, object)
            out[name] = np.empty((0, spec.count) if spec.kind == "array" else 0, dtype=dtype)
        return out


def decoders(source: LogSource) -> dict[int, ChannelDecoder]:
    names = topic_names(source.channels)
    return {
        cid: ChannelDecoder(names[cid], ch, source.schemas.get(ch.schema_id)) for cid, ch in source.channels.items()
    }


def read_log(path: Path, topics: list[str] | None = None) -> Log:
    """Every message of every (or the given) topic as arrays; UserError if unreadable."""
    path = Path(path)
    wanted = None if topics is None else {layout.topic(t) for t in topics}
    with LogSource(path) as source:
        ids = None
        if wanted is not None and source.indexed:
            ids = {cid for cid, ch in source.channels.items() if ch.topic in wanted}
        pieces: dict[int, tuple[list, dict[str, list]]] = {}
        decs: dict[int, ChannelDecoder] = decoders(source)
        for block in source.blocks(ids):
            for cid, (times, data) in block.messages.items():
                if cid not in decs:
                    decs.update({k: v for k, v in decoders(source).items() if k not in decs})
                if wanted is not None and source.channels[cid].topic not in wanted:
                    continue
                times, cols = decs[cid].decode(times, data)
                stamps, fields = pieces.setdefault(cid, ([], {}))
                stamps.append(times)
                for name, col in cols.items():
                    fields.setdefault(name, []).append(col)
        if not source.channels and source.problems:
            raise UserError(f"{path}: not a readable MCAP log ({source.problems[-1].text})")
        result = {}
        for cid, dec in decs.items():
            if wanted is not None and source.channels[cid].topic not in wanted:
                continue
            stamps, fields = pieces.get(cid, ([], {}))
            columns = {n: payloads.concat(fields[n]) if n in fields else None for n in dec.fields()}
            empty = dec.empty()
            columns = {n: c if c is not None else empty[n] for n, c in columns.items()} if stamps else empty
            times = np.concatenate(stamps) if stamps else np.empty(0, np.int64)
            result[dec.topic] = Topic(
                dec.topic, times, columns if dec.readable else {}, dec.schema, dec.fields(), dec.encoding, dec.readable
            )
        problems = source.problems + [p for d in decs.values() for p in d.problems.values()]
        return Log(
            path,
            result,
            source.metadata,
            source.attachments(),
            source.finished,
            "; ".join(p.text for p in problems),
            problems,
        )
