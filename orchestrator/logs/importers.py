"""Other tools' results as frictwin MCAP logs (the layout of ``orchestrator.logs.layout``).

``write_log`` turns arrays (``{"instance.variable": values}`` on integer-ns stamps) into a log;
``read_results`` reads them from a tool's files: ``columns`` (a CSV or .npz of ``instance.variable``
columns), ``fmpy-ssp`` (``simulate_ssp``'s rows, restamped at the step's end), ``libcosim``
(``create_to_dir``'s CSV per instance) and ``ecos`` (``add_csv_writer``'s CSV; its string columns,
``[STR]``, are left out with a note). libcosim's and Ecos' CSV files hold 6 digits: read their
values in code for comparisons at full precision. Each file is a regular file of at most
``MAX_RESULTS`` bytes; a CSV is read as a stream into float64 columns.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import zipfile
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError
from orchestrator.files import open_input, size_text
from orchestrator.logs.layout import IMPORT_METADATA, result_metadata
from orchestrator.logs.log_file import LogFile

FORMATS = ("columns", "fmpy-ssp", "libcosim", "ecos")
_ROWS_PER_CHUNK = 1000
MAX_RESULTS = 1 << 30  # the largest result file read (bytes; a .npz: its arrays unpacked)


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
    notes: list[str] = field(default_factory=list)  # what was left out, in words

    @classmethod
    def failed(cls, metadata: dict[str, str], message: str) -> Results:
        """No values: a run that ended in an error before its first sample (``message`` says why)."""
        return cls(np.empty(0, np.int64), {}, metadata, RunStatus.ERROR, message)


_EXACT = 2**53  # integers beyond this are not exact as float64


def _check_columns(path: Path, results: Results) -> dict[str, np.ndarray]:
    """The value columns as float64, or a UserError naming the first column that cannot be one."""
    columns = {}
    for key, values in results.values.items():
        inst, dot, var = key.partition(".")
        if not dot or not inst or not var:
            raise UserError(f"{path}: column {key!r} is not instance.variable")
        if var == "t":
            raise UserError(f"{path}: column {key!r}: 't' is the time of every message; rename the variable")
        v = np.asarray(values)
        if v.dtype.kind not in "biuf" or v.ndim != 1:
            raise UserError(
                f"{path}: column {key!r} is not one number per time stamp (dtype {v.dtype}, shape {v.shape})"
            )
        if v.dtype.kind in "iu" and len(v) and np.max(np.abs(v.astype(np.float64))) > _EXACT:
            raise UserError(
                f"{path}: column {key!r} holds integers beyond 2**53, which a log's float64 numbers cannot hold exactly"
            )
        if len(v) != len(results.times_ns):
            raise UserError(f"{path}: column {key!r} has {len(v)} values for {len(results.times_ns)} time stamps")
        columns[key] = v.astype(np.float64)
    return columns


def write_log(
    path: Path, results: Results, models: dict[str, str] | None = None, units: dict[str, tuple[str, str]] | None = None
) -> Path:
    """Write ``results`` as an MCAP log: one topic per instance, one message per stamp. Rows from
    the first non-finite value on are dropped (JSON has no NaN), and the status says so. Nothing
    is left behind when it fails."""
    if Path(path).is_dir():
        raise UserError(f"{path}: is a folder, not a log file")
    times = np.asarray(results.times_ns, dtype=np.int64)
    columns = _check_columns(Path(path), results)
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
        inst, _, var = key.partition(".")
        topics.setdefault(inst, []).append(var)
    units = units or {}
    names = list(columns)
    channels = [
        (
            inst,
            (models or {}).get(inst, inst),
            [_Signal(n, *units.get(f"{inst}.{n}", ("", ""))) for n in fields],
            [names.index(f"{inst}.{n}") for n in fields],
        )
        for inst, fields in topics.items()
    ]
    table = np.column_stack([columns[n] for n in names]) if names else np.empty((len(times), 0))
    log = LogFile(Path(path), channels, {IMPORT_METADATA: results.metadata})
    try:
        for start in range(0, len(times), _ROWS_PER_CHUNK):
            log.write(times[start : start + _ROWS_PER_CHUNK], table[start : start + _ROWS_PER_CHUNK])
        end = repr(float(times[-1] / NS)) if len(times) else "nan"
        log.close(result_metadata(status, message, len(times), end))
    except BaseException:
        log.stream.close()
        log.part.unlink(missing_ok=True)
        raise
    return Path(path)


def _stamps(seconds: np.ndarray, where: str) -> np.ndarray:
    if len(seconds) == 0:
        raise UserError(f"{where}: no rows")
    seconds = np.asarray(seconds, dtype=float)
    bad = np.flatnonzero(~np.isfinite(seconds) | (seconds < 0) | (seconds > 9e9))
    if len(bad):
        raise UserError(
            f"{where}: time {float(seconds[bad[0]])!r} in row {bad[0] + 1} is not a time a log can hold (0 to 9e9 s)"
        )
    ns = np.round(seconds * NS).astype(np.int64)
    steps = np.flatnonzero(np.diff(ns) <= 0)
    if len(steps):
        raise UserError(
            f"{where}: the time column is not increasing (row {steps[0] + 2}: "
            f"{float(seconds[steps[0] + 1])!r} s after {float(seconds[steps[0]])!r} s)"
        )
    return ns


def _read_table(path: Path, keep: Callable[[str], bool] = lambda name: True) -> tuple[list[str], np.ndarray, list[str]]:
    """(header, values, left out) of a CSV of numbers, read row by row: the columns whose header
    ``keep`` accepts, as float64 (rows, columns), and the others' names; blank lines are no rows."""
    with open_input(path, "a result file", MAX_RESULTS) as f:
        reader = csv.reader(io.TextIOWrapper(f, encoding="utf-8-sig", newline=""), skipinitialspace=True)
        try:
            return _numbers(path, reader, keep)
        except UnicodeDecodeError as exc:
            raise UserError(
                f"{path}: not a UTF-8 text file (byte {exc.start} is {exc.object[exc.start]:#04x})"
            ) from None
        except csv.Error as exc:
            raise UserError(f"{path}: not a CSV file ({exc})") from None


def _numbers(path: Path, reader, keep: Callable[[str], bool]) -> tuple[list[str], np.ndarray, list[str]]:
    rows = (r for r in reader if any(cell.strip() for cell in r))
    header = [h.strip() for h in next(rows, [])]
    seen: dict[str, int] = {}
    for i, h in enumerate(header):
        if h in seen:
            raise UserError(f"{path}: column {h!r} appears twice (columns {seen[h] + 1} and {i + 1})")
        seen[h] = i
    kept = [i for i, h in enumerate(header) if keep(h)]
    columns = [array("d") for _ in kept]
    number = 1
    for number, r in enumerate(rows, start=2):
        if len(r) != len(header):
            strings = " (a string column's value holds the separator: Ecos writes strings unquoted)"
            raise UserError(
                f"{path}: row {number} has {len(r)} values for {len(header)} columns"
                + (strings if len(kept) < len(header) else "")
            )
        for column, i in zip(columns, kept, strict=True):
            try:
                column.append(float(r[i]))
            except ValueError:
                raise UserError(f"{path}: row {number}, column {header[i]!r}: not a number ({r[i][:60]!r})") from None
    if number < 2:
        raise UserError(f"{path}: expected a header and at least one row")
    data = np.column_stack([np.frombuffer(c, dtype=np.float64) for c in columns]) if columns else np.empty((0, 0))
    return [header[i] for i in kept], data, [h for h in header if not keep(h)]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _signal_name(column: str) -> str:
    """``instance.variable`` of a column header: Ecos' ``instance::variable[REAL]`` loses its
    type tag; an FMI array element such as ``x[1]`` keeps its index."""
    return re.sub(r"\[[A-Z][A-Z0-9_]*\]$", "", column).replace("::", ".")


def _elements(name: str, values: np.ndarray) -> dict[str, np.ndarray]:
    """A .npz column as signals: a 1-D one as it is, one of more dimensions (time first) as one
    signal per element, ``name[i]`` or ``name[i,j]`` (1-based, as FMI names array elements)."""
    if values.ndim == 1:
        return {name: values}
    if values.ndim == 0:
        raise UserError(f"column {name!r} is a single value, not one per time stamp")
    flat = values.reshape(len(values), -1)
    index = np.indices(values.shape[1:]).reshape(values.ndim - 1, -1).T + 1
    return {f"{name}[{','.join(map(str, ix))}]": flat[:, k] for k, ix in enumerate(index.tolist())}


def _npz(path: Path) -> dict[str, np.ndarray]:
    with open_input(path, "a result file", MAX_RESULTS):  # a regular file, not too large
        pass
    try:
        unpacked = sum(i.file_size for i in zipfile.ZipFile(path).infolist())
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise UserError(f"{path}: not a readable .npz file ({exc})") from None
    if unpacked > MAX_RESULTS:
        raise UserError(
            f"{path}: its arrays unpack to {size_text(unpacked)}, more than the {size_text(MAX_RESULTS)} read"
        )
    try:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as exc:
        raise UserError(f"{path}: not a readable .npz file ({exc})") from None
    except Exception as exc:  # noqa: BLE001 - a damaged archive (zipfile.BadZipFile, ...)
        raise UserError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from None
    table: dict[str, np.ndarray] = {}
    for key, values in arrays.items():
        if values.dtype.kind not in "biuf":
            raise UserError(
                f"{path}: column {key!r} is not numeric (dtype {values.dtype}); the columns format takes numbers"
            )
        try:
            table.update(_elements(key, values) if key not in ("time", "t") else {key: values})
        except UserError as exc:
            raise UserError(f"{path}: {exc}") from None
    return table


def _columns(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(time column, {instance.variable: values}) of a CSV or .npz file."""
    if path.suffix == ".npz":
        table = _npz(path)
    else:
        header, data, _ = _read_table(path)
        table = {h: data[:, i] for i, h in enumerate(header)}
    key = next((k for k in ("time", "t") if k in table), None)
    if key is None:
        raise UserError(f"{path}: no 'time' column (columns: {', '.join(list(table)[:8])})")
    if np.asarray(table[key]).ndim != 1:
        raise UserError(f"{path}: the time column {key!r} is not one-dimensional")
    values: dict[str, np.ndarray] = {}
    origin: dict[str, str] = {}
    for k, v in table.items():
        if k == key:
            continue
        name = _signal_name(k)
        if name in values:
            raise UserError(f"{path}: columns {origin[name]!r} and {k!r} are both the signal {name}")
        values[name], origin[name] = v, k
    if not values:
        raise UserError(f"{path}: no signal columns besides {key!r}")
    return np.asarray(table[key], dtype=float), values


def _libcosim(paths: list[Path]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(stamps, values) of libcosim's observer files, one per instance, on the same time stamps."""
    times, values = None, {}
    for p in paths:
        match = re.match(r"(.+?)_\d{8}_\d{6}_\d+$", p.stem)
        if not match:
            raise UserError(f"{p}: not a libcosim observer file (<instance>_<date>_<time>.csv)")
        header, data, _ = _read_table(p)
        if header[:2] != ["Time", "StepCount"]:
            raise UserError(f"{p}: expected the columns Time, StepCount, ... (got {', '.join(header[:2])})")
        stamps = _stamps(data[:, 0], str(p))
        if times is not None and not np.array_equal(times, stamps):
            raise UserError(f"{p}: its time stamps differ from {paths[0]}'s")
        times = stamps
        for i, h in enumerate(header[2:], start=2):
            name = f"{match.group(1)}.{h}"
            if name in values:
                raise UserError(f"{p}: the signal {name} is also in another file")
            values[name] = data[:, i]
    return times, values


def _ecos(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray], list[str]]:
    """(stamps, values, notes) of the CSV file of Ecos' add_csv_writer; its string columns
    (``[STR]``, which Ecos writes for every String variable) are left out, as a log holds numbers."""
    header, data, strings = _read_table(path, keep=lambda name: not name.endswith("[STR]"))
    if header[:2] != ["iterations", "time"]:
        raise UserError(f"{path}: expected the columns iterations, time, ... (got {', '.join(header[:2])})")
    names = [_signal_name(h) for h in strings]
    more = ", ..." if len(names) > 4 else ""
    notes = [f"{path}: left out the string columns {', '.join(names[:4])}{more}: a log holds numbers"] if names else []
    values: dict[str, np.ndarray] = {}
    for i, h in enumerate(header[2:], start=2):
        if _signal_name(h) in values:
            raise UserError(f"{path}: two columns are the signal {_signal_name(h)} ({h!r} is the second)")
        values[_signal_name(h)] = data[:, i]
    return _stamps(data[:, 1], str(path)), values, notes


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
    if step is not None and not (math.isfinite(step) and step > 0):
        raise UserError(f"--step: expected a positive step in seconds, got {step}")
    if fmt != "libcosim" and len(paths) != 1:
        raise UserError(f"--format {fmt}: expected one file, got {len(paths)}")
    meta = {"format": fmt, "sources": json.dumps([str(p) for p in paths])}
    if fmt == "libcosim":
        results = Results(*_libcosim(paths), meta)
    elif fmt == "ecos":
        times, values, notes = _ecos(paths[0])
        results = Results(times, values, meta, notes=notes)
    else:
        seconds, values = _columns(paths[0])
        times = _stamps(seconds, str(paths[0]))
        if fmt == "fmpy-ssp":  # rows stamped with the step's start hold the values after the step
            times, step_ns = _step_ends(times, step, paths[0])
            meta["step_ns"] = str(step_ns)
        results = Results(times, values, meta)
    _check_columns(paths[0] if len(paths) == 1 else Path(", ".join(map(str, paths))), results)
    return results
