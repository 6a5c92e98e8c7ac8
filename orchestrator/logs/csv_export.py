"""A log as CSV files: what ``frictwin logs export`` writes.

One CSV per readable topic: ``t`` (seconds), then every field at full precision, an array field
one column per element (``x[1]``, ...), booleans ``true``/``false``, binary values base64, a
missing value empty; streamed chunk by chunk, each file written as ``NAME.csv.part`` and renamed
at the end. File names are one-to-one with topics (``csv_name``: ``/a/b`` -> ``a%2Fb.csv``).
"""

from __future__ import annotations

import base64
import csv
import io
from pathlib import Path
from urllib.parse import quote

import numpy as np

from orchestrator.cosim.timebase import NS
from orchestrator.logs.alignment import Side
from orchestrator.logs.messages import float_tokens
from orchestrator.logs.payloads import FieldSpec
from orchestrator.logs.reader import Log
from orchestrator.logs.source import Problem

MAX_OPEN = 64  # CSV files open at once (``_Target``): far below any open-files limit


def csv_name(topic: str) -> str:
    """The file a topic exports to (one-to-one, see the module's docstring)."""
    if topic.startswith("/") and len(topic) > 1:
        return f"{quote(topic[1:], safe='')}.csv"
    return f"+{quote(topic, safe='')}.csv"


def _header(specs: dict[str, FieldSpec]) -> list[str]:
    out = ["t"]
    for name, spec in specs.items():
        out += spec.element_names() if spec.kind == "array" else [name]
    return out


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, bytes):
        return base64.b64encode(value).decode()
    return str(value)


def _rows(times: np.ndarray, columns: list[np.ndarray]) -> str:
    """The CSV text of a block: floats as repr writes them, formatted in bulk (``float_tokens``:
    orjson, repr where its text differs; repr for NaN and infinities too, which JSON has not) and
    laid out by one %-format; anything else by csv.writer."""
    matrix = [(times / NS)[:, None]] + [c.reshape(len(times), -1) for c in columns]
    if all(m.dtype == np.float64 for m in matrix):
        table = np.hstack(matrix)
        tokens, _ = float_tokens(table)
        flat = table.ravel()
        for i in np.flatnonzero(~np.isfinite(flat)).tolist():
            tokens[i] = repr(float(flat[i])).encode()
        line = b",".join([b"%s"] * table.shape[1]) + b"\n"
        return ((line * len(times)) % tuple(tokens)).decode("ascii")
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    lists = [m.tolist() for m in matrix]
    for i in range(len(times)):
        writer.writerow([_cell(v) for m in lists for v in m[i]])
    return out.getvalue()


class _Target:
    """One topic's CSV, open only while written to: at most ``MAX_OPEN`` of them are (``opened``,
    least recently written first), so a log of thousands of topics stays under the open-files
    limit; a file closed meanwhile is opened again to append."""

    def __init__(self, path: Path, opened: dict[_Target, None]) -> None:
        self.path = path
        self.part = path.with_name(path.name + ".part")
        self.opened = opened
        self.file = None
        self.started = False
        self.header: list[str] | None = None
        self.names: list[str] = []

    def _open(self):
        if self.file is None:
            while len(self.opened) >= MAX_OPEN:
                oldest = next(iter(self.opened))
                oldest.close()
            self.file = open(self.part, "a" if self.started else "w", newline="")
            self.started = True
        else:
            del self.opened[self]
        self.opened[self] = None  # the most recent
        return self.file

    def close(self) -> None:
        if self.file is not None:
            self.opened.pop(self, None)
            self.file.close()
            self.file = None

    def write(self, times: np.ndarray, columns: dict[str, np.ndarray], specs: dict[str, FieldSpec]) -> None:
        if self.header is None:
            self.names = list(specs)
            self.header = _header(specs)
            self._open().write(",".join(_quote(h) for h in self.header) + "\n")
        if len(times):
            self._open().write(_rows(times, [columns[n] for n in self.names]))

    def finish(self, specs: dict[str, FieldSpec]) -> None:
        """Its header (for a topic without messages), closed, renamed into place."""
        self.write(np.empty(0, np.int64), {}, specs)
        if not self.started:
            self._open()
        self.close()
        self.part.replace(self.path)


def _quote(text: str) -> str:
    out = io.StringIO()
    csv.writer(out, lineterminator="").writerow([text])
    return out.getvalue()


def export_csv(log: Log | Path | str, directory: Path) -> tuple[list[Path], list[Problem], list[str]]:
    """Write one CSV per readable topic; (files written, what could not be read, topics left
    out because frictwin cannot read their encoding)."""
    directory = Path(directory)
    side = Side(log)
    targets: dict[str, _Target] = {}
    opened: dict[_Target, None] = {}
    try:
        encodings = side.encodings()
        readable = {t for t, e in encodings.items() if e == "json"}
        skipped = [f"{t} (message encoding {e!r})" for t, e in encodings.items() if e != "json"]
        directory.mkdir(parents=True, exist_ok=True)
        for topic in readable:
            targets[topic] = _Target(directory / csv_name(topic), opened)
        for block, _ in side.blocks(readable):
            for topic, (times, columns) in block.items():
                targets[topic].write(times, columns, side.specs(topic) or {})
        for topic, target in targets.items():
            target.finish(side.specs(topic) or {})
        return [targets[t].path for t in encodings if t in targets], side.problems(), skipped
    except BaseException:
        for target in targets.values():
            target.close()
            target.part.unlink(missing_ok=True)
        raise
    finally:
        side.close()
