"""The writer of a frictwin log (the layout of ``orchestrator.logs.layout``), for the recorder
and for imported results.

The file is written as ``OUT.mcap.part`` and renamed to ``OUT.mcap`` once finished, whatever the
run's outcome (which ``frictwin.result`` states); a ``.part`` file is one whose writer never
finished. Every ``write`` ends its chunk and flushes the file, so a killed process loses at most
the last batch.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestrator.logs import layout
from orchestrator.logs.mcap_writer import BatchWriter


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
        self.writer.start(library=layout.LIBRARY)
        self.channels = []
        for instance, model, signals, columns in channels:
            sid = self.writer.register_schema(layout.schema_name(model), layout.SCHEMA_ENCODING,
                                              layout.schema(instance, model, signals))
            cid = self.writer.register_channel(layout.topic(instance), layout.MESSAGE_ENCODING, sid)
            self.channels.append((cid, layout.message_template(signals), list(columns)))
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
        """Add the result metadata (``layout.result_metadata``), finish the file and give it its
        final name."""
        self.writer.add_metadata(layout.RESULT_METADATA, result)
        self.writer.finish()
        self.stream.close()
        self.part.replace(self.path)
