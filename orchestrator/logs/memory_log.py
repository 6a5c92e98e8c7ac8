"""A run's samples kept in memory as the ``Log`` the reader would give for its MCAP file.

``MemoryLog`` is an observer of the master (``cosim.interfaces.Observer``) that keeps the
batches, and builds from them the same topics, fields, schemas and metadata the recorder
(``logs.recorder.McapRecorder``) writes and ``logs.reader.read_log`` reads back: the recorder
writes every value with ``repr`` and the reader parses it back, so the arrays are equal bit for
bit, and so are the study metrics computed from them. ``replay`` hands the kept run to another
observer, e.g. a recorder, to write the log after all (``--logs failed``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
from mcap.records import Attachment, Channel, Schema

from orchestrator.cosim.run.observers import Observer, Result, RunInfo
from orchestrator.cosim.timebase import NS
from orchestrator.logs import layout
from orchestrator.logs.messages import channel_format, format_payloads
from orchestrator.logs.reader import ChannelDecoder, Log, Topic


class MemoryLog(Observer):
    """Keeps a run's samples; ``log()`` is the run as a ``Log`` once it ended.

    The samples go straight into one array of the bus's columns (a row per slot, as long as the
    run has points), so ``log()`` hands out views of it, one contiguous row per field, with no
    further copy."""

    def __init__(self, path: Path | str = "<memory>") -> None:
        self.path = Path(path)
        self.info: RunInfo | None = None
        self.result: Result | None = None
        self._columns = np.empty((0, 0))
        self._times = np.empty(0, dtype=np.int64)
        self._batches: list[int] = []  # the length of every batch handed over, for ``replay``
        self._n = 0

    def begin(self, info: RunInfo) -> None:
        self.info, self.result, self._batches, self._n = info, None, [], 0
        self._columns, self._times = np.empty((0, 0)), np.empty(0, dtype=np.int64)  # an earlier log() keeps its own
        signals = info.system.signals()
        self._formats = {
            inst: channel_format(signals[inst], [slot for _, slot in cols]) for inst, cols in info.columns.items()
        }
        # channels of other values than floats (integers, strings, ...): their messages, made per
        # batch (strings are read from the run's object table while they are current)
        self._messages: dict[str, list[bytes]] = {inst: [] for inst, f in self._formats.items() if not f.floats}

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        if self._messages:
            objects = getattr(self.info.system, "objects", None)
            insts = list(self._messages)
            made = format_payloads([self._formats[i] for i in insts], times_ns, values, objects)
            for inst, payloads in zip(insts, made, strict=True):
                self._messages[inst] += payloads
        n, m = self._n, len(times_ns)
        if n + m > self._columns.shape[1] or values.shape[1] != self._columns.shape[0]:
            self._grow(values.shape[1], n + m)  # the first batch, or more points than the run has
        self._columns[:, n : n + m] = values.T  # the master reuses its buffers: copied here
        self._times[n : n + m] = times_ns
        self._batches.append(m)
        self._n = n + m

    def _grow(self, width: int, needed: int) -> None:
        """Room for ``needed`` points (at least every point of the run) of ``width`` slots."""
        size = max(needed, self.info.scenario.n_steps + 1 if self.info else 0, 2 * self._columns.shape[1])
        columns, times = np.empty((width, size)), np.empty(size, dtype=np.int64)
        if self._n:
            columns[:, : self._n], times[: self._n] = self._columns[:, : self._n], self._times[: self._n]
        self._columns, self._times = columns, times

    def end(self, result: Result) -> None:
        self.result = result

    @property
    def nbytes(self) -> int:
        """The memory its samples hold."""
        return self._columns.nbytes + self._times.nbytes

    def log(self) -> Log:
        """The run as ``read_log`` reads the recorder's file: topics, metadata, the attachment."""
        info, result = self.info, self.result
        if info is None or result is None:
            raise RuntimeError("MemoryLog.log() before the run ended")
        times = self._times[: self._n]
        times.flags.writeable = False  # one array for every topic (read_log gives each its own)
        columns = self._columns[:, : self._n]
        signals = info.system.signals()
        topics = {}
        for inst, cols in info.columns.items():
            model = info.system.slaves[inst].model
            name = layout.topic(inst)
            schema = _schema(inst, model, signals[inst])
            if inst in self._messages:
                topics[name] = _decoded(name, model, schema, times, self._messages[inst])
                continue
            fields = {}
            for sig, (var, slot) in zip(signals[inst], cols, strict=True):
                count = math.prod(layout.signal_type(sig)[1])
                fields[var] = columns[slot] if not layout.signal_type(sig)[1] else columns[slot : slot + count].T
            topics[name] = Topic(name, times, fields, schema)
        s = info.scenario
        attachment = Attachment(
            create_time=0,
            log_time=0,
            name=f"{s.path.stem if s.path else s.name}.toml",
            media_type=layout.SCENARIO_MEDIA_TYPE,
            data=s.text.encode(),
        )
        metadata = {
            layout.RUN_METADATA: dict(info.metadata),
            layout.RESULT_METADATA: layout.result_metadata(
                str(result.status), result.message, result.samples, repr(result.end_ns / NS), result.wall_seconds
            ),
        }
        return Log(self.path, topics, metadata, [attachment], finished=True)

    def replay(self, observer: Observer) -> None:
        """Hand the kept run to another observer, in the master's batches."""
        observer.begin(self.info)
        at = 0
        for m in self._batches:
            observer.samples(self._times[at : at + m], np.ascontiguousarray(self._columns[:, at : at + m].T))
            at += m
        observer.end(self.result)


@dataclass
class RunResult(Result):
    """How a run ended (``Result``) and its log (``run_scenario``): ``log`` is the run's ``Log``,
    kept in memory when nothing was recorded, else read from ``path`` when first asked for."""

    path: Path | None = None  # the log file the run was recorded to
    memory: Log | None = field(default=None, repr=False)

    @classmethod
    def of(cls, result: Result, path: Path | None = None, memory: Log | None = None) -> RunResult:
        return cls(**{f.name: getattr(result, f.name) for f in fields(Result)}, path=path, memory=memory)

    @property
    def log(self) -> Log | None:
        """The run's log (None: the run recorded nothing, e.g. it failed before its first step)."""
        if self.memory is None and self.path is not None and self.path.exists():
            from orchestrator.logs.reader import read_log

            self.memory = read_log(self.path)
        return self.memory


def _decoded(name: str, model: str, schema: dict, times: np.ndarray, messages: list[bytes]) -> Topic:
    """A channel of typed values from its messages, as the reader decodes them."""
    channel = Channel(id=1, topic=name, message_encoding=layout.MESSAGE_ENCODING, metadata={}, schema_id=1)
    data = json.dumps(schema).encode()
    record = Schema(id=1, name=layout.schema_name(model), encoding=layout.SCHEMA_ENCODING, data=data)
    decoder = ChannelDecoder(name, channel, record)
    stamps, fields = decoder.decode(np.array(times), messages)
    return Topic(
        name,
        stamps,
        fields or decoder.empty(),
        decoder.schema,
        decoder.fields(),
        units=decoder.units,
        descriptions=decoder.descriptions,
    )


_SCHEMAS: dict[tuple, dict] = {}  # an instance's channel -> its parsed jsonschema, the same every run


def _schema(inst: str, model: str, signals: list) -> dict:
    """``layout.schema`` parsed, as the reader gives it (parsed once per channel and process)."""
    key = (inst, model, *((s.name, s.unit, s.description, s.type, s.shape) for s in signals))
    schema = _SCHEMAS.get(key)
    if schema is None:
        if len(_SCHEMAS) > 1000:
            _SCHEMAS.clear()
        schema = _SCHEMAS[key] = json.loads(layout.schema(inst, model, signals))
    return schema
