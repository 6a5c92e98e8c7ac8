"""``results.csv`` and ``results.parquet``: one row per run, appended as runs finish.

The CSV is the sweep's record: each row is written and flushed when its run finishes, so a
crash loses only the runs in flight, and ``--resume`` reads it back (a last line cut short by
a crash is dropped). Floats are written with ``repr``, so they read back exactly; an empty cell
is a missing value (a metric that does not apply to the arm, or a non-finite one). The parquet
file (pyarrow) holds the same rows with typed columns; it is rewritten whole, atomically, at
most every few seconds and when the sweep ends. At the end both are sorted in the sweep's order,
so they do not depend on the number of workers or the order runs finished in.
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections.abc import Iterable
from pathlib import Path

from orchestrator.errors import UserError

STRING, INTEGER, FLOAT = "string", "int64", "float64"
SNAPSHOT_SECONDS = 5.0


def columns(names: list[str], metrics: list[str]) -> dict[str, str]:
    """Column -> type: run, arm, seed, the swept names, status, message, the metrics, wall_s."""
    return {
        "run": STRING,
        "arm": STRING,
        "seed": INTEGER,
        **dict.fromkeys(names, FLOAT),
        "status": STRING,
        "message": STRING,
        **dict.fromkeys(metrics, FLOAT),
        "wall_s": FLOAT,
    }


def _cell(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return repr(float(value)) if isinstance(value, float) else str(value)


def _parse(text: str, kind: str):
    if kind == STRING:
        return text
    if text == "":
        return None
    return int(text) if kind == INTEGER else float(text)


class Results:
    """The rows of a sweep in ``directory``; ``resume`` keeps those already there."""

    def __init__(self, directory: Path, types: dict[str, str], resume: bool = False) -> None:
        self.directory = Path(directory)
        self.csv_path = self.directory / "results.csv"
        self.parquet_path = self.directory / "results.parquet"
        self.types = types
        self.rows: dict[str, dict] = {}
        self.rank: dict[str, int] = {}  # run -> its place in the sweep's order (``add``, ``locate``)
        self.dropped = 0  # lines of an earlier run that could not be read (a crash cut the last one)
        if self.csv_path.exists() and (resume or _has_rows(self.csv_path)):
            if not resume:
                raise UserError(
                    f"{self.csv_path}: holds the results of an earlier sweep; --resume continues it "
                    f"(or give another -o, or remove the folder)"
                )
            self._read()
        self.directory.mkdir(parents=True, exist_ok=True)
        self._write_csv(list(self.rows.values()))  # a clean file (no cut line) to append to
        self.stream = open(self.csv_path, "a", newline="")
        self.writer = csv.writer(self.stream, lineterminator="\n")
        self.snapshot_at = 0.0
        self.write_parquet()

    def _read(self) -> None:
        try:
            with open(self.csv_path, newline="") as f:
                lines = list(csv.reader(f))
        except (UnicodeDecodeError, csv.Error) as exc:  # binary junk, a NUL byte
            raise UserError(f"{self.csv_path}: not a results file of a sweep ({_reason(exc)})") from None
        header = list(self.types)
        if not lines or lines[0] != header:
            found = ", ".join(lines[0]) if lines else "nothing"
            raise UserError(
                f"{self.csv_path}: its columns are not this sweep's (found: {found}; expected: "
                f"{', '.join(header)}); resume only the sweep that wrote it"
            )
        for number, cells in enumerate(lines[1:], start=2):
            try:
                if len(cells) != len(header):
                    raise ValueError(f"{len(cells)} cells")
                row = {k: _parse(c, self.types[k]) for k, c in zip(header, cells, strict=True)}
            except ValueError as exc:
                if number == len(lines):  # the line a crash cut short
                    self.dropped += 1
                    continue
                raise UserError(f"{self.csv_path}: line {number}: not a row of this sweep ({exc})") from None
            self.rows[row["run"]] = row

    def locate(self, runs: Iterable[tuple[str, int]]) -> int:
        """Note the place in the sweep's order of the rows read back, from the sweep's (run, index)
        pairs; how many of them have a row."""
        found = 0
        for run, index in runs:
            if run in self.rows:
                self.rank[run] = index
                found += 1
        return found

    def add(self, row: dict, index: int | None = None) -> None:
        """Append one finished run's row (flushed at once), ``index`` its place in the sweep's order;
        the parquet file follows every few seconds."""
        self.rows[row["run"]] = row
        if index is not None:
            self.rank[row["run"]] = index
        self.writer.writerow([_cell(row.get(k)) for k in self.types])
        self.stream.flush()
        if time.monotonic() - self.snapshot_at > SNAPSHOT_SECONDS:
            self.write_parquet()

    def write_parquet(self, rows: list[dict] | None = None) -> None:
        """The rows as a typed parquet file, replaced atomically."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        rows = list(self.rows.values()) if rows is None else rows
        table = pa.table(
            {
                k: pa.array([_typed(r.get(k), kind) for r in rows], type=getattr(pa, kind)())
                for k, kind in self.types.items()
            }
        )
        part = self.parquet_path.with_name(self.parquet_path.name + ".part")
        pq.write_table(table, part)
        os.replace(part, self.parquet_path)
        self.snapshot_at = time.monotonic()

    def _write_csv(self, rows: list[dict]) -> None:
        part = self.csv_path.with_name(self.csv_path.name + ".part")
        with open(part, "w", newline="") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(list(self.types))
            writer.writerows([_cell(r.get(k)) for k in self.types] for r in rows)
        os.replace(part, self.csv_path)

    def finish(self) -> list[dict]:
        """Both files rewritten in the sweep's order (``rank``; rows of runs no longer in the sweep
        last); the rows in that order."""
        self.stream.close()
        last = len(self.rows) + max(self.rank.values(), default=0)
        rows = sorted(self.rows.values(), key=lambda r: (self.rank.get(r["run"], last), r["run"]))
        self._write_csv(rows)
        self.write_parquet(rows)
        return rows


def _has_rows(path: Path) -> bool:
    """More than a header line (a sweep that stopped before its first run left only that; any
    other content counts as rows)."""
    with open(path, "rb") as f:
        return sum(1 for line in f if line.strip()) > 1


def _reason(exc: Exception) -> str:
    if isinstance(exc, UnicodeDecodeError):
        return f"byte {exc.start} is not UTF-8 text"
    return str(exc)


def _typed(value, kind: str):
    if value is None or kind == STRING:
        return "" if value is None and kind == STRING else value
    if kind == FLOAT and isinstance(value, float) and math.isnan(value):
        return None
    return int(value) if kind == INTEGER else float(value)


def read_csv(path: Path, types: dict[str, str]) -> list[dict]:
    """The rows of a results.csv, typed (for the report and the tests)."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return [{k: _parse(row[k], types.get(k, STRING)) for k in reader.fieldnames} for row in reader]
