"""The measured signals of a calibration, checked and put on the simulation grid.

A CSV file has a time column [s] first, then named columns (``nan`` or an empty cell is a missing
sample); an MCAP log gives its fields as ``topic.field`` columns (``sensor.y``), at their messages'
log times. Each column used must exist, its times must increase, the window must lie inside its
times and it must have no NaN there. The grid is ``window start + k·step`` (integer
nanoseconds, as the master's); columns are interpolated linearly onto it, which leaves a
sample exactly on a grid time unchanged.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orchestrator.calibration.definition import Calibration
from orchestrator.cosim.tables.table import column_name
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError

LOG_SUFFIXES = (".mcap", ".part")


@dataclass
class Series:
    times_ns: np.ndarray  # int64
    values: np.ndarray  # float64
    rows: list[str]  # how to name sample i in a message ("line 12", "message at t=0.5 s")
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
    n = (end_ns - start_ns) // step_ns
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
    if not path.is_file():
        raise UserError(f"data: {path}: no such file")
    with open(path, "rb") as f:
        is_log = path.suffix in LOG_SUFFIXES or f.read(5) == b"\x89MCAP"
    return _from_log(path, columns) if is_log else _from_csv(path, columns)


def _from_csv(path: Path, columns: dict[str, str]) -> dict[str, Series]:
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
        rows = list(csv.reader(lines))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"data: {path}: not a CSV file ({exc})") from None
    if len(rows) < 2:
        raise UserError(f"data: {path}: expected a header (time, then column names) and data rows")
    header = [column_name(h) for h in rows[0]]  # "y [rad]" is the column y
    missing = [(c, f) for c, f in columns.items() if c not in header[1:]]
    if missing:
        column, where = missing[0]
        raise UserError(f"{where}: {path} has no column {column!r} (columns: {', '.join(header[1:])})")
    body = [(n, r) for n, r in enumerate(rows[1:], start=2) if r]
    names = [f"line {n}" for n, _ in body]
    width = len(header)
    for n, r in body:
        if len(r) != width:
            raise UserError(f"data: {path}: line {n}: {len(r)} cells, the header has {width}")
    times = np.array([_cell(r[0], path, n, header[0], missing_ok=False) for n, r in body])
    times_ns = np.round(times * NS).astype(np.int64)
    out = {}
    for column in columns:
        k = header.index(column)
        values = np.array([_cell(r[k], path, n, column) for n, r in body])
        out[column] = Series(times_ns, values, names, f"time column {header[0]!r}")
    return out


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
            [f"message {k + 1}" for k in range(len(times))],
            f"topic /{topic}",
        )
    return out
