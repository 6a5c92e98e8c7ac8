"""A log as Parquet files: what ``frictwin logs export --parquet`` writes.

One file per readable topic, named as its CSV (``a%2Fb.parquet``), the columns of ``logs.tables``
(``t_ns``, then the fields with their units as field metadata), streamed block by block into row
groups of 65,536 rows (zstd), each file written as ``NAME.parquet.part`` and renamed when done.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestrator.errors import UserError
from orchestrator.logs.alignment import Side
from orchestrator.logs.csv_export import csv_name
from orchestrator.logs.reader import Log
from orchestrator.logs.source import Problem
from orchestrator.logs.tables import arrow_table, require

ROWS_PER_GROUP = 1 << 16  # rows of a row group (a log's blocks are far smaller: too small for one)


def parquet_name(topic: str) -> str:
    """The file a topic exports to: as ``csv_name``, with ``.parquet``."""
    return csv_name(topic).removesuffix(".csv") + ".parquet"


class _Target:
    """One topic's Parquet file, written as ``NAME.parquet.part``, a row group per 65,536 rows."""

    def __init__(self, path: Path) -> None:
        self.path, self.part = path, path.with_name(path.name + ".part")
        self.writer = None
        self.pending: list = []
        self.rows = 0

    def add(self, table) -> None:
        if self.writer is not None and table.schema != self.writer.schema:
            table = table.cast(self.writer.schema)  # a later block's nulls or narrower integers
        self.pending.append(table)
        self.rows += table.num_rows
        if self.rows >= ROWS_PER_GROUP:
            self.flush()

    def flush(self) -> None:
        pq = require("pyarrow.parquet")
        pa = require("pyarrow")
        if not self.pending:
            return
        table = pa.concat_tables(self.pending)
        if self.writer is None:
            self.writer = pq.ParquetWriter(self.part, table.schema, compression="zstd")
        self.writer.write_table(table, row_group_size=max(table.num_rows, 1))
        self.pending, self.rows = [], 0

    def close(self) -> None:
        self.flush()
        if self.writer is not None:
            self.writer.close()
            self.part.replace(self.path)

    def drop(self) -> None:
        if self.writer is not None:
            self.writer.close()
        self.part.unlink(missing_ok=True)


def _meta(side: Side, topic: str) -> tuple[dict[str, str], dict[str, str]]:
    """(units, descriptions) of a topic of the log."""
    if side.log is not None:
        t = side.log.topics[topic]
        return t.units, t.descriptions
    d = next(d for d in side.decoders.values() if d.topic == topic)
    return d.units, d.descriptions


def _empty(side: Side, topic: str) -> dict[str, np.ndarray]:
    """The columns of a topic without messages, typed."""
    if side.log is not None:
        return side.log.topics[topic].fields
    return next(d for d in side.decoders.values() if d.topic == topic).empty()


def export_parquet(log: Log | Path | str, directory: Path) -> tuple[list[Path], list[Problem], list[str]]:
    """One Parquet file per readable topic (``parquet_name``), streamed block by block; (files
    written, what could not be read, topics left out because frictwin cannot read them)."""
    pa = require("pyarrow")
    require("pyarrow.parquet")
    directory = Path(directory)
    side = Side(log)
    targets: dict[str, _Target] = {}
    try:
        encodings = side.encodings()
        readable = [t for t, e in encodings.items() if e == "json"]
        skipped = [f"{t} (message encoding {e!r})" for t, e in encodings.items() if e != "json"]
        directory.mkdir(parents=True, exist_ok=True)
        meta = {t: _meta(side, t) for t in readable}
        targets = {t: _Target(directory / parquet_name(t)) for t in readable}
        for block, _ in side.blocks(set(readable)):
            for topic, (times, columns) in block.items():
                if len(times):
                    targets[topic].add(arrow_table(topic, times, columns, side.specs(topic) or {}, *meta[topic]))
        for topic, target in targets.items():
            if target.writer is None and not target.pending:  # no message: its columns, no row
                empty = _empty(side, topic)
                target.add(arrow_table(topic, np.empty(0, np.int64), empty, side.specs(topic) or {}, *meta[topic]))
            target.close()
        return [targets[t].path for t in readable], side.problems(), skipped
    except pa.ArrowInvalid as exc:
        for target in targets.values():
            target.drop()
        raise UserError(f"{side.path}: cannot be written as Parquet: {exc}") from None
    except BaseException:
        for target in targets.values():
            target.drop()
        raise
    finally:
        side.close()
