"""The measured signals of a calibration, checked and put on the simulation grid.

A CSV file has a time column [s] first, then named columns (``nan`` or an empty cell is a missing
sample); an MCAP log gives its fields as ``topic.field`` columns (``sensor.y``), at their messages'
log times. Each column used must exist, its times must increase, the window must lie inside its
times and it must have no NaN there. The grid is ``window start + k·step`` (integer
nanoseconds, as the master's, at most ``MAX_GRID`` points); columns are interpolated linearly
onto it, which leaves a sample exactly on a grid time unchanged. The data is a regular file of at
most ``MAX_DATA`` bytes, a CSV read as a stream keeping only the columns used.
"""

from __future__ import annotations

import csv
import io
import math
from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orchestrator.calibration.definition import Calibration
from orchestrator.cosim.timebase import MAX_NS, NS
from orchestrator.errors import UserError
from orchestrator.files import open_input

LOG_SUFFIXES = (".mcap", ".part")
MAX_DATA = 1 << 30  # the largest data file read (bytes)
MAX_GRID = 10_000_000  # grid points at most: each simulation and its Jacobian hold several floats per point


class _Rows:
    """How to name sample i in a message: ``{word} {numbers[i]}`` ("line 12", "message 3")."""

    def __init__(self, word: str, numbers) -> None:
        self.word, self.numbers = word, numbers

    def __getitem__(self, i: int) -> str:
        return f"{self.word} {self.numbers[i]}"

    def __len__(self) -> int:
        return len(self.numbers)


@dataclass
class Series:
    times_ns: np.ndarray  # int64
    values: np.ndarray  # float64
    rows: _Rows  # how to name sample i in a message ("line 12", "message 3")
    clock: str  # where its times come from, for messages ("time column 't'", "topic /sensor")


@dataclass
class Measured:
    """The data on the grid: ``inputs`` (n+1, number of inputs), ``outputs`` (n+1, number of outputs)."""

    times_ns: np.ndarray
    inputs: np.ndarray
    outputs: np.ndarray
    initial: dict[str, float]  # state -> value at the window start (or the file's number)
    source: str  # the data file, for messages

    @property
    def t(self) -> np.ndarray:
        return self.times_ns / NS


def read(cal: Calibration) -> Measured:
    """The calibration's data on its grid; UserError (one line, naming the calibration file, the
    field, the data file and the column) if unusable."""
    try:
        return _read(cal)
    except UserError as exc:
        raise UserError(f"{cal.path}: {exc}") from None


def _read(cal: Calibration) -> Measured:
    columns = cal.columns()
    series = _read_columns(cal.data, columns)
    label = str(cal.data)
    for clock, s in {s.clock: s for s in series.values()}.items():
        _check_times(s, f"data: {label}: {clock}")
    start_ns, step_ns = round(cal.window[0] * NS), round(cal.step * NS)
    first = max(int(s.times_ns[0]) for s in series.values())
    last = min(int(s.times_ns[-1]) for s in series.values())
    end_ns = last if math.isinf(cal.window[1]) else round(cal.window[1] * NS)
    if start_ns < first or end_ns > last or start_ns >= end_ns:
        raise UserError(
            f"window: [{cal.window[0]:g}, {cal.window[1]:g}] s is outside the data ({label} covers "
            f"{first / NS:g} .. {last / NS:g} s in every column used)"
        )
    if step_ns < 1:
        raise UserError(f"step: {cal.step:g} s is less than the time base's 1 ns")
    n = (end_ns - start_ns) // step_ns
    if n + 1 > MAX_GRID:
        raise UserError(
            f"step: {cal.step:g} s over the window [{start_ns / NS:g}, {end_ns / NS:g}] s makes {n + 1:,} grid "
            f"points, more than the {MAX_GRID:,} a calibration holds; take a longer step or a shorter window"
        )
    if n < 1:
        raise UserError(f"window: [{cal.window[0]:g}, {cal.window[1]:g}] s is shorter than one step ({cal.step:g} s)")
    grid = start_ns + step_ns * np.arange(n + 1, dtype=np.int64)
    on_grid = {
        c: _interpolate(s, grid, start_ns, int(grid[-1]), f"{columns[c]}: {label}: column {c!r}")
        for c, s in series.items()
    }
    initial = {k: float(on_grid[v][0]) if isinstance(v, str) else v for k, v in cal.initial.items()}
    return Measured(
        grid,
        np.column_stack([on_grid[c] for c in cal.inputs.values()]) if cal.inputs else np.zeros((n + 1, 0)),
        np.column_stack([on_grid[o.column] for o in cal.outputs]),
        initial,
        label,
    )


def _check_times(s: Series, here: str) -> None:
    back = np.flatnonzero(np.diff(s.times_ns) <= 0)
    if len(back):
        k = int(back[0]) + 1
        raise UserError(
            f"{here}: {s.rows[k]}: time {s.times_ns[k] / NS:g} s does not come after the previous "
            f"{s.times_ns[k - 1] / NS:g} s (the time column must increase)"
        )


def _interpolate(s: Series, grid: np.ndarray, start_ns: int, end_ns: int, here: str) -> np.ndarray:
    """Linear interpolation onto the grid; UserError for a NaN sample the window uses."""
    lo = max(int(np.searchsorted(s.times_ns, start_ns, side="right")) - 1, 0)
    hi = int(np.searchsorted(s.times_ns, end_ns, side="left")) + 1
    bad = np.flatnonzero(~np.isfinite(s.values[lo:hi]))
    if len(bad):
        k = lo + int(bad[0])
        raise UserError(
            f"{here}: {s.rows[k]}: NaN at t = {s.times_ns[k] / NS:g} s, inside the window "
            f"[{start_ns / NS:g}, {end_ns / NS:g}] s"
        )
    return np.interp(grid.astype(np.float64), s.times_ns[lo:hi].astype(np.float64), s.values[lo:hi])


def _read_columns(path: Path, columns: dict[str, str]) -> dict[str, Series]:
    with open_input(path, "calibration data", MAX_DATA, "data") as f:
        if path.suffix in LOG_SUFFIXES or f.peek(5)[:5] == b"\x89MCAP":
            is_log = True
        else:
            is_log = False
            out = _from_csv(path, f, columns)
    return _from_log(path, columns) if is_log else out


def _from_csv(path: Path, f, columns: dict[str, str]) -> dict[str, Series]:
    """The columns used of the CSV stream ``f``, read row by row (the others are not kept)."""
    reader = csv.reader(io.TextIOWrapper(f, encoding="utf-8-sig", newline=""))
    try:
        header = [h.strip() for h in next(reader, [])]
        if not header:
            raise UserError(f"data: {path}: expected a header (time, then column names) and data rows")
        missing = [(c, where) for c, where in columns.items() if c not in header[1:]]
        if missing:
            column, where = missing[0]
            raise UserError(f"{where}: {path} has no column {column!r} (columns: {', '.join(header[1:])})")
        keys = [(column, header.index(column)) for column in columns]
        lines, times = array("q"), array("q")
        values = {column: array("d") for column in columns}
        for row in reader:
            if not row:
                continue
            n = reader.line_num
            if len(row) != len(header):
                raise UserError(f"data: {path}: line {n}: {len(row)} cells, the header has {len(header)}")
            lines.append(n)
            times.append(_time(row[0], path, n, header[0]))
            for column, k in keys:
                values[column].append(_cell(row[k], path, n, column))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"data: {path}: not a CSV file ({exc})") from None
    if not lines:
        raise UserError(f"data: {path}: expected a header (time, then column names) and data rows")
    times_ns = np.frombuffer(times, dtype=np.int64)
    rows = _Rows("line", lines)
    clock = f"time column {header[0]!r}"
    return {c: Series(times_ns, np.frombuffer(values[c], dtype=np.float64), rows, clock) for c in columns}


def _time(text: str, path: Path, line: int, column: str) -> int:
    """A time cell in integer ns; UserError for what is not a finite time of the time base."""
    seconds = _cell(text, path, line, column, missing_ok=False)
    if abs(seconds) > MAX_NS / NS:
        raise UserError(
            f"data: {path}: line {line}: time {text.strip()!r} is beyond the {MAX_NS / NS:,.0f} s (2^53 ns) "
            f"frictwin's time base holds"
        )
    return round(seconds * NS)


def _cell(text: str, path: Path, line: int, column: str, missing_ok: bool = True) -> float:
    text = text.strip()
    if missing_ok and text.lower() in ("", "nan"):
        return math.nan
    try:
        value = float(text)
    except ValueError:
        raise UserError(f"data: {path}: line {line}: column {column!r}: {text!r} is not a number") from None
    if not math.isfinite(value) and not missing_ok:
        raise UserError(f"data: {path}: line {line}: time {text!r} is not a finite number")
    return value


def _from_log(path: Path, columns: dict[str, str]) -> dict[str, Series]:
    from orchestrator.logs.reader import read_log

    log = read_log(path, sorted({c.partition(".")[0] for c in columns}))
    if log.problem:
        raise UserError(f"data: {path}: {log.problem}")
    out = {}
    for column, where in columns.items():
        topic, _, name = column.partition(".")
        found = log.topics.get(f"/{topic}")
        if found is None or name not in found.fields:
            every = read_log(path).topics
            available = [f"{t.lstrip('/')}.{f}" for t, tp in every.items() for f in tp.fields]
            raise UserError(
                f"{where}: {path} has no column {column!r} (an MCAP log's columns are topic.field: "
                f"{', '.join(available)})"
            )
        times = np.asarray(found.times_ns, dtype=np.int64)
        out[column] = Series(
            times,
            np.asarray(found.fields[name], dtype=np.float64),
            _Rows("message", range(1, len(times) + 1)),
            f"topic /{topic}",
        )
    return out
