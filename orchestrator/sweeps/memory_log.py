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

from orchestrator.cosim.interfaces import Observer, Result, RunInfo
from orchestrator.logs import layout
from orchestrator.logs.reader import Log, Topic


class MemoryLog(Observer):
    """Keeps a run's samples; ``log()`` is the run as a ``Log`` once it ended."""

    def __init__(self, path: Path | str = "<memory>") -> None:
        self.path = Path(path)
        self.info: RunInfo | None = None
        self.result: Result | None = None
        self.batches: list[tuple[np.ndarray, np.ndarray]] = []

    def begin(self, info: RunInfo) -> None:
        self.info, self.result, self.batches = info, None, []

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        self.batches.append((times_ns.copy(), values.copy()))  # the master reuses its buffers

    def end(self, result: Result) -> None:
        self.result = result

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(times_ns, rows of the bus) of every sample handed over."""
        if not self.batches:
            width = len(self.info.system.slot) if self.info else 0
            return np.empty(0, dtype=np.int64), np.empty((0, width))
        return (np.concatenate([t for t, _ in self.batches]), np.concatenate([v for _, v in self.batches]))

    def log(self) -> Log:
        """The run as ``read_log`` reads the recorder's file: topics, metadata, the attachment."""
        info, result = self.info, self.result
        if info is None or result is None:
            raise RuntimeError("MemoryLog.log() before the run ended")
        if self.batches:  # the bus's columns, each contiguous, in one pass (not a strided copy per field)
            times = np.concatenate([t for t, _ in self.batches])
            columns = np.concatenate([v.T for _, v in self.batches], axis=1, dtype=float)
        else:
            times, columns = np.empty(0, dtype=np.int64), np.empty((len(info.system.slot), 0))
        times = times.astype(np.int64, copy=False)
        times.flags.writeable = False  # one array for every topic (read_log gives each its own)
        signals = info.system.signals()
        topics = {}
        for inst, cols in info.columns.items():
            model = info.system.slaves[inst].model
            name = layout.topic(inst)
            fields = {var: columns[slot] for var, slot in cols}
            topics[name] = Topic(name, times, fields,
                                 json.loads(layout.schema(inst, model, signals[inst])))
        s = info.scenario
        attachment = Attachment(create_time=0, log_time=0, name=f"{s.path.stem if s.path else s.name}.toml",
                                media_type=layout.SCENARIO_MEDIA_TYPE, data=s.text.encode())
        metadata = {layout.RUN_METADATA: dict(info.metadata),
                    layout.RESULT_METADATA: layout.result_metadata(str(result.status), result.message, result.samples,
                                                                   repr(result.end_ns / 1e9), result.wall_seconds)}
        return Log(self.path, topics, metadata, [attachment], finished=True)

    def replay(self, observer: Observer) -> None:
        """Hand the kept run to another observer, as the master did."""
        observer.begin(self.info)
        for times, values in self.batches:
            observer.samples(times, values)
        observer.end(self.result)
