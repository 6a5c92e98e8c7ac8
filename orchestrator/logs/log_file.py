"""The writer of a frictwin log (the layout of ``orchestrator.logs.layout``), for the recorder
and for imported results.

The file is written as ``OUT.mcap.part`` and renamed to ``OUT.mcap`` once finished, whatever the
run's outcome (which ``frictwin.result`` states); a ``.part`` file is one whose writer never
finished. Every ``write`` ends its chunk and flushes the file, so a killed process loses at most
the last batch.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from orchestrator.cosim.values import ObjectTable, decode
from orchestrator.cosim.variables import TYPES
from orchestrator.logs import layout
from orchestrator.logs.mcap_writer import BatchWriter


def _decoders(signals, columns: list[int]) -> list[tuple[str, int, int]] | None:
    """(type, first column, columns) per typed signal; None when every signal is a Float64
    scalar in one column (the fast path: values taken as they are)."""
    typed = [layout.signal_type(sig) for sig in signals]
    if all(t == ("Float64", ()) for t in typed):
        return None
    return [(vtype, col, math.prod(shape) * TYPES[vtype].width) for (vtype, shape), col in zip(typed, columns,
                                                                                                strict=True)]


class LogFile:
    """A frictwin log being written: ``OUT.mcap.part`` until ``close`` renames it.

    ``channels`` are (instance, model, signals, columns): one topic per instance whose fields
    are the signals, taken from those columns of the value rows handed to ``write``: one column
    per Float64 signal; a signal with an FMI ``type`` and ``shape`` (``system.Signal``) starts at
    its column and is decoded as ``cosim.values`` encodes it, strings and binary values through
    ``objects`` (the run's ``ObjectTable``).
    """

    def __init__(self, path: Path, channels: list[tuple[str, str, list, list[int]]],
                 metadata: dict[str, dict[str, str]], attachments: list[tuple[str, str, bytes]] = (),
                 objects: ObjectTable | None = None) -> None:
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.part.parent.mkdir(parents=True, exist_ok=True)
        self.stream = open(self.part, "wb")
        self.writer = BatchWriter(self.stream)
        self.writer.start(library=layout.LIBRARY)
        self.channels = []
        for instance, model, signals, columns in channels:
            sid = self.writer.register_schema(layout.schema_name(model), layout.SCHEMA_ENCODING,
                                              layout.schema(instance, model, signals))
            cid = self.writer.register_channel(layout.topic(instance), layout.MESSAGE_ENCODING, sid)
            self.channels.append((cid, layout.message_template(signals), list(columns), _decoders(signals, columns)))
        self.objects = objects
        for name, data in metadata.items():
            self.writer.add_metadata(name, data)
        for name, media_type, data in attachments:
            self.writer.add_attachment(name=name, media_type=media_type, data=data)
        self.writer.flush()

    def write(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        """One chunk: the rows' messages in time order, then flushed to the file. Each channel's
        JSON is formatted in one operation; the time is formatted once per row."""
        rows = len(times_ns)
        if rows == 0 or not self.channels:
            return
        seconds = list(map(repr, (times_ns / 1e9).tolist()))
        payloads = []
        for _, template, columns, decoders in self.channels:
            if decoders is None:
                table = np.empty((rows, 1 + len(columns)), dtype=object)
                table[:, 1:] = values[:, columns]
            else:
                elements = [e for vtype, col, width in decoders
                            for e in decode(vtype, values[:, col:col + width], self.objects)]
                table = np.empty((rows, 1 + len(elements)), dtype=object)
                for i, element in enumerate(elements):
                    table[:, 1 + i] = element
            table[:, 0] = seconds
            text = (template * rows) % tuple(table.ravel())
            payloads.append(text.encode().split(b"\n")[:-1])
        self.writer.add_batch(times_ns, [c[0] for c in self.channels], payloads)
        self.writer.flush()

    def close(self, result: dict[str, str]) -> None:
        """Add the result metadata (``layout.result_metadata``), finish the file and give it its
        final name."""
        self.writer.add_metadata(layout.RESULT_METADATA, result)
        self.writer.finish()
        self.stream.close()
        self.part.replace(self.path)
