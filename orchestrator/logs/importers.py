"""Other tools' results as frictwin MCAP logs (the layout of ``orchestrator.logs.layout``).

``write_log`` turns arrays (``{"instance.variable": values}`` on integer-nanosecond stamps) into
a log; ``read_results`` reads them from a tool's files:

- ``columns``: a CSV or .npz with a ``time`` (or ``t``) column and ``instance.variable`` (or
  Ecos' ``instance::variable``) columns, values at their stamps (fmpy's ``write_csv`` of a
  ``simulate_fmu`` result, arrays saved with ``numpy.savez``);
- ``fmpy-ssp``: the same columns from ``fmpy.ssp.simulate_ssp``, whose rows are stamped with the
  step's start but hold the values after the step: stamped here at the step's end;
- ``libcosim``: the CSV files libcosim's ``create_to_dir`` observer writes, one per instance
  (``<instance>_<date>_<time>.csv``: Time, StepCount, variables);
- ``ecos``: the CSV of Ecos' ``add_csv_writer`` (iterations, time, ``instance::variable[REAL]``).

libcosim's and Ecos' CSV files hold 6 digits only; read their values in code for comparisons at
full precision (arrays: ``columns``).
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError
from orchestrator.logs.layout import IMPORT_METADATA, result_metadata
from orchestrator.logs.log_file import LogFile

FORMATS = ("columns", "fmpy-ssp", "libcosim", "ecos")
_ROWS_PER_CHUNK = 1000


@dataclass
class _Signal:  # what layout.schema() needs
    name: str
    unit: str = ""
    description: str = ""


@dataclass
class Results:
    """Values of one run: stamps in integer ns and ``instance.variable`` columns."""

    times_ns: np.ndarray
    values: dict[str, np.ndarray]
    metadata: dict[str, str] = field(default_factory=dict)
    status: str = RunStatus.COMPLETED
    message: str = ""

    @classmethod
    def failed(cls, metadata: dict[str, str], message: str) -> Results:
        """No values: a run that ended in an error before its first sample (``message`` says why)."""
        return cls(np.empty(0, np.int64), {}, metadata, RunStatus.ERROR, message)


def write_log(path: Path, results: Results, models: dict[str, str] | None = None,
              units: dict[str, tuple[str, str]] | None = None) -> Path:
    """Write ``results`` as an MCAP log: one topic per instance, one message per stamp. Rows from
    the first non-finite value on are dropped (JSON has no NaN), and the status says so."""
    times = np.asarray(results.times_ns, dtype=np.int64)
    columns = {k: np.asarray(v, dtype=float) for k, v in results.values.items()}
    if any(len(v) != len(times) for v in columns.values()):
        raise UserError(f"{path}: every column needs one value per time stamp ({len(times)})")
    finite = np.all([np.isfinite(v) for v in columns.values()], axis=0) if columns else np.ones(len(times), bool)
    status, message = results.status, results.message
    if not finite.all():
        bad = int(np.argmin(finite))
        name = next(k for k, v in columns.items() if not np.isfinite(v[bad]))
        times, columns = times[:bad], {k: v[:bad] for k, v in columns.items()}
        message = (message + "; " if message else "") + f"{name} is not finite at t={results.times_ns[bad] / NS:.9g} s"
        status = RunStatus.DIVERGED if status == RunStatus.COMPLETED else status
    topics: dict[str, list[str]] = {}
    for key in columns:
        inst, dot, var = key.partition(".")
        if not dot or not inst or not var:
            raise UserError(f"{path}: column {key!r} is not instance.variable")
        topics.setdefault(inst, []).append(var)
    units = units or {}
    names = list(columns)
    channels = [(inst, (models or {}).get(inst, inst),
                 [_Signal(n, *units.get(f"{inst}.{n}", ("", ""))) for n in fields],
                 [names.index(f"{inst}.{n}") for n in fields]) for inst, fields in topics.items()]
    table = np.column_stack([columns[n] for n in names]) if names else np.empty((len(times), 0))
    log = LogFile(Path(path), channels, {IMPORT_METADATA: results.metadata})
    for start in range(0, len(times), _ROWS_PER_CHUNK):
        log.write(times[start:start + _ROWS_PER_CHUNK], table[start:start + _ROWS_PER_CHUNK])
    end = repr(float(times[-1] / NS)) if len(times) else "nan"
    log.close(result_metadata(status, message, len(times), end))
    return Path(path)


def _stamps(seconds: np.ndarray, where: str) -> np.ndarray:
    if len(seconds) == 0:
        raise UserError(f"{where}: no rows")
    ns = np.round(np.asarray(seconds, dtype=float) * NS).astype(np.int64)
    if np.any(np.diff(ns) <= 0):
        raise UserError(f"{where}: the time column is not increasing")
    return ns


def _read_table(path: Path) -> tuple[list[str], np.ndarray]:
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f, skipinitialspace=True))
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror})") from None
    if len(rows) < 2:
        raise UserError(f"{path}: expected a header and at least one row")
    header = [h.strip() for h in rows[0]]
    try:
        data = np.array([[float(x) for x in r] for r in rows[1:] if r], dtype=float)
    except ValueError as exc:
        raise UserError(f"{path}: not a table of numbers ({exc})") from None
    if data.shape[1] != len(header):
        raise UserError(f"{path}: {data.shape[1]} values per row for {len(header)} columns")
    return header, data


def _signal_name(column: str) -> str:
    """``instance.variable`` of a column header (also Ecos' ``instance::variable[REAL]``)."""
    return re.sub(r"\[\w+\]$", "", column).replace("::", ".")


def _columns(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(time column, {instance.variable: values}) of a CSV or .npz file."""
    if path.suffix == ".npz":
        try:
            with np.load(path) as z:
                table = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise UserError(f"{path}: not a readable .npz file ({exc})") from None
    else:
        header, data = _read_table(path)
        table = {h: data[:, i] for i, h in enumerate(header)}
    key = next((k for k in ("time", "t") if k in table), None)
    if key is None:
        raise UserError(f"{path}: no 'time' column (columns: {', '.join(list(table)[:8])})")
    values = {_signal_name(k): np.asarray(v, dtype=float) for k, v in table.items() if k != key}
    return np.asarray(table[key], dtype=float), values


def _libcosim(paths: list[Path]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(stamps, values) of libcosim's observer files, one per instance, on the same time stamps."""
    times, values = None, {}
    for p in paths:
        match = re.match(r"(.+?)_\d{8}_\d{6}_\d+$", p.stem)
        if not match:
            raise UserError(f"{p}: not a libcosim observer file (<instance>_<date>_<time>.csv)")
        header, data = _read_table(p)
        if header[:2] != ["Time", "StepCount"]:
            raise UserError(f"{p}: expected the columns Time, StepCount, ... (got {', '.join(header[:2])})")
        stamps = _stamps(data[:, 0], str(p))
        if times is not None and not np.array_equal(times, stamps):
            raise UserError(f"{p}: its time stamps differ from {paths[0]}'s")
        times = stamps
        values.update({f"{match.group(1)}.{h}": data[:, i] for i, h in enumerate(header) if i >= 2})
    return times, values


def _ecos(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(stamps, values) of the CSV file of Ecos' add_csv_writer."""
    header, data = _read_table(path)
    if header[:2] != ["iterations", "time"]:
        raise UserError(f"{path}: expected the columns iterations, time, ... (got {', '.join(header[:2])})")
    values = {_signal_name(h): data[:, i] for i, h in enumerate(header) if i >= 2}
    return _stamps(data[:, 1], str(path)), values


def _step_ends(times: np.ndarray, step: float | None, path: Path) -> tuple[np.ndarray, int]:
    """fmpy-ssp rows, stamped with the step's start, moved to the step's end: (stamps, step in ns)."""
    step_ns = round(step * NS) if step else (int(times[1] - times[0]) if len(times) > 1 else 0)
    if step_ns <= 0:
        raise UserError(f"{path}: cannot tell the step from one row; give --step")
    return times + step_ns, step_ns


def read_results(paths: list[Path], fmt: str, step: float | None = None) -> Results:
    """Read a tool's result files in one of ``FORMATS``."""
    paths = [Path(p) for p in paths]
    for p in paths:
        if not p.exists():
            raise UserError(f"{p}: no such file")
    if fmt not in FORMATS:
        raise UserError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    if fmt != "libcosim" and len(paths) != 1:
        raise UserError(f"--format {fmt}: expected one file, got {len(paths)}")
    meta = {"format": fmt, "sources": json.dumps([str(p) for p in paths])}
    if fmt == "libcosim":
        return Results(*_libcosim(paths), meta)
    if fmt == "ecos":
        return Results(*_ecos(paths[0]), meta)
    seconds, values = _columns(paths[0])
    times = _stamps(seconds, str(paths[0]))
    if fmt == "fmpy-ssp":  # rows stamped with the step's start hold the values after the step
        times, step_ns = _step_ends(times, step, paths[0])
        meta["step_ns"] = str(step_ns)
    return Results(times, values, meta)
