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

from orchestrator.master import Observer, Result, RunInfo
from orchestrator.mcap_writer import BatchWriter

RUN_METADATA, RESULT_METADATA = "frictwin.run", "frictwin.result"


def schema(instance: str, model: str, signals) -> bytes:
    props = {"t": {"type": "number", "description": "simulation time [s]"}}
    for sig in signals:
        unit = f" [{sig.unit}]" if sig.unit else ""
        props[sig.name] = {"type": "number", "description": f"{sig.description}{unit}"}
    return json.dumps({"title": f"{instance} ({model})", "type": "object", "properties": props,
                       "required": list(props)}).encode()


class McapRecorder(Observer):
    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")

    def begin(self, info: RunInfo) -> None:
        self.part.parent.mkdir(parents=True, exist_ok=True)
        self.stream = open(self.part, "wb")
        self.writer = BatchWriter(self.stream)
        self.writer.start(library="frictwin")
        signals = info.system.signals()
        self.channels = []
        for instance, cols in info.columns.items():
            model = info.system.slaves[instance].model
            sid = self.writer.register_schema(f"frictwin.{model}", "jsonschema",
                                              schema(instance, model, signals[instance]))
            cid = self.writer.register_channel(f"/{instance}", "json", sid)
            template = "{\"t\":%s," + ",".join(f"\"{name}\":%r" for name, _ in cols) + "}\n"
            self.channels.append((cid, template, [slot for _, slot in cols]))
        self.writer.add_metadata(RUN_METADATA, info.metadata)
        s = info.scenario
        name = s.path.name if s.path else f"{s.name}.toml"
        self.writer.add_attachment(name=name, media_type="application/toml", data=s.text.encode())
        self.writer.flush()

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        """One chunk per batch, messages in time order, then flushed to the file.
        Each channel's JSON is formatted in one operation; the time is formatted once per row."""
        rows = len(times_ns)
        seconds = list(map(repr, (times_ns / 1e9).tolist()))
        payloads = []
        for _, template, slots in self.channels:
            table = np.empty((rows, 1 + len(slots)), dtype=object)
            table[:, 0] = seconds
            table[:, 1:] = values[:, slots]
            text = (template * rows) % tuple(table.ravel())
            payloads.append(text.encode().split(b"\n")[:-1])
        self.writer.add_batch(times_ns, [cid for cid, _, _ in self.channels], payloads)
        self.writer.flush()

    def end(self, result: Result) -> None:
        self.writer.add_metadata(RESULT_METADATA, {
            "status": result.status, "message": result.message, "samples": str(result.samples),
            "end_time": repr(result.end_ns / 1e9), "wall_seconds": f"{result.wall_seconds:.3f}"})
        self.writer.finish()
        self.stream.close()
        self.part.replace(self.path)
