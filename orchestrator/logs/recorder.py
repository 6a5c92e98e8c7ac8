"""MCAP recording of a run: an observer of the master (INTERFACES.md, "MCAP logs").

One JSON channel per instance (topic ``/<instance>``, jsonschema object schema), one message
per communication point with log_time = publish_time = simulated time in integer ns,
metadata ``frictwin.run`` (and ``frictwin.result`` at the end), the scenario as an
attachment. Every batch (one simulated second) ends its chunk and flushes the file, so a
killed process loses at most the last second. The file is written as ``OUT.mcap.part`` and
renamed to ``OUT.mcap`` once finished, whatever the run's outcome (which ``frictwin.result``
states); a ``.part`` file is one whose writer never finished.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from orchestrator.cosim.master import Observer, Result, RunInfo
from orchestrator.logs.mcap_writer import BatchWriter

RUN_METADATA, RESULT_METADATA = "frictwin.run", "frictwin.result"


def schema(instance: str, model: str, signals) -> bytes:
    props = {"t": {"type": "number", "description": "simulation time [s]"}}
    for sig in signals:
        unit = f" [{sig.unit}]" if sig.unit else ""
        props[sig.name] = {"type": "number", "description": f"{sig.description}{unit}"}
    return json.dumps({"title": f"{instance} ({model})", "type": "object", "properties": props,
                       "required": list(props)}).encode()


class LogFile:
    """A frictwin log being written: ``OUT.mcap.part`` until ``close`` renames it.

    ``channels`` are (instance, model, signals, columns): one topic per instance whose fields
    are the signals, taken from those columns of the value rows handed to ``write``.
    """

    def __init__(self, path: Path, channels: list[tuple[str, str, list, list[int]]],
                 metadata: dict[str, dict[str, str]], attachments: list[tuple[str, str, bytes]] = ()) -> None:
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.part.parent.mkdir(parents=True, exist_ok=True)
        self.stream = open(self.part, "wb")
        self.writer = BatchWriter(self.stream)
        self.writer.start(library="frictwin")
        self.channels = []
        for instance, model, signals, columns in channels:
            sid = self.writer.register_schema(f"frictwin.{model}", "jsonschema", schema(instance, model, signals))
            cid = self.writer.register_channel(f"/{instance}", "json", sid)
            template = "{\"t\":%s," + ",".join(f"\"{sig.name}\":%r" for sig in signals) + "}\n"
            self.channels.append((cid, template, list(columns)))
        for name, data in metadata.items():
            self.writer.add_metadata(name, data)
        for name, media_type, data in attachments:
            self.writer.add_attachment(name=name, media_type=media_type, data=data)
        self.writer.flush()

    def write(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        """One chunk: the rows' messages in time order, then flushed to the file. Each channel's
        JSON is formatted in one operation; the time is formatted once per row."""
        rows = len(times_ns)
        if rows == 0:
            return
        seconds = list(map(repr, (times_ns / 1e9).tolist()))
        payloads = []
        for _, template, columns in self.channels:
            table = np.empty((rows, 1 + len(columns)), dtype=object)
            table[:, 0] = seconds
            table[:, 1:] = values[:, columns]
            text = (template * rows) % tuple(table.ravel())
            payloads.append(text.encode().split(b"\n")[:-1])
        self.writer.add_batch(times_ns, [cid for cid, _, _ in self.channels], payloads)
        self.writer.flush()

    def close(self, result: dict[str, str]) -> None:
        """Add the result metadata, finish the file and give it its final name."""
        self.writer.add_metadata(RESULT_METADATA, result)
        self.writer.finish()
        self.stream.close()
        self.part.replace(self.path)


class McapRecorder(Observer):
    """Records a run of the master (an observer)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def begin(self, info: RunInfo) -> None:
        signals = info.system.signals()
        channels = [(inst, info.system.slaves[inst].model, signals[inst], [slot for _, slot in cols])
                    for inst, cols in info.columns.items()]
        s = info.scenario
        name = s.path.name if s.path else f"{s.name}.toml"
        self.log = LogFile(self.path, channels, {RUN_METADATA: info.metadata},
                           [(name, "application/toml", s.text.encode())])

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        self.log.write(times_ns, values)

    def end(self, result: Result) -> None:
        self.log.close({"status": result.status, "message": result.message, "samples": str(result.samples),
                        "end_time": repr(result.end_ns / 1e9), "wall_seconds": f"{result.wall_seconds:.3f}"})
