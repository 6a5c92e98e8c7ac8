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
from pathlib import Path

import numpy as np
from mcap.records import Attachment

from orchestrator.cosim.run.observers import Observer, Result, RunInfo
from orchestrator.cosim.timebase import NS
from orchestrator.logs import layout
from orchestrator.logs.reader import Log, Topic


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

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None:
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
            fields = {var: columns[slot] for var, slot in cols}
            topics[name] = Topic(name, times, fields, _schema(inst, model, signals[inst]))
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
