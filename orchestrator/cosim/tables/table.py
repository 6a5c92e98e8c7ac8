"""Input tables: a CSV file or a topic of an MCAP log, read, typed, checked and sampled.

A table is a time column on the master's integer-ns time base (a CSV's decimal seconds read
exactly) and named columns typed from the data or by ``types``. A time given more than once is
an event (first row the left limit, last the right). At t the row used is the last at or before
t; ``linear`` interpolates Float64 and Float32 columns from it to the next, every other column
is held: docs/scenario-format.md#input-tables (the table FMU computes the same). Logs are read by
the reader installed in ``tables.sources``, as cosim may not import the logs room. A table is a
regular file of at most ``MAX_TABLE`` bytes, a CSV read as a stream (``_from_csv``).
"""

from __future__ import annotations

import csv
import hashlib
import io
import re
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field
from decimal import ROUND_HALF_EVEN, Decimal
from pathlib import Path

import numpy as np

from orchestrator.cosim.fmi.variables import TYPES
from orchestrator.cosim.tables.sources import log_reader
from orchestrator.cosim.timebase import MAX_NS, NS
from orchestrator.errors import UserError
from orchestrator.files import open_input

MAX_TABLE = 1 << 30  # the largest table file read (bytes): a CSV of about 60 million numbers

TABLE_TYPES = (
    "Float64",
    "Float32",
    "Int8",
    "UInt8",
    "Int16",
    "UInt16",
    "Int32",
    "UInt32",
    "Int64",
    "UInt64",
    "Boolean",
    "String",
    "Binary",
    "Enumeration",
)
LOG_SUFFIXES = (".mcap", ".part")
_INT = re.compile(r"[+-]?\d+")
_FLOAT = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_DECIMAL = re.compile(r"([+-]?)(\d*)\.?(\d*)")
_HEX = re.compile(r"([0-9a-fA-F]{2})*")
_BOOLS = {"true": True, "false": False, "1": True, "0": False}
_DTYPES = {
    "Float64": np.float64,
    "Float32": np.float32,
    "Int8": np.int64,
    "UInt8": np.int64,
    "Int16": np.int64,
    "UInt16": np.int64,
    "Int32": np.int64,
    "UInt32": np.int64,
    "Int64": np.int64,
    "UInt64": np.uint64,
    "Enumeration": np.int64,
    "Boolean": np.bool_,
    "String": object,
    "Binary": object,
}


@dataclass
class Column:
    name: str
    type: str  # an FMI 3.0 type name, one of TABLE_TYPES
    values: np.ndarray  # one per row: float64/float32, int64/uint64, bool, or objects (str, bytes)
    declared: bool = False  # the type came from ``types``, not from the data
    unit: str = ""
    description: str = ""

    @property
    def interpolable(self) -> bool:
        return self.type in ("Float64", "Float32")


@dataclass
class Table:
    path: Path
    times_ns: np.ndarray  # int64, non-decreasing, at most two equal
    columns: dict[str, Column]
    sha256: str
    topic: str | None = None
    notes: list[str] = field(default_factory=list)  # what was left out, in words

    @property
    def label(self) -> str:
        return f"{self.path} (topic {self.topic})" if self.topic else str(self.path)

    def check_covers(self, start_ns: int, stop_ns: int, where: str) -> None:
        """UserError unless the table's times span the run [start, stop]."""
        first, last = int(self.times_ns[0]), int(self.times_ns[-1])
        if first > start_ns or last < stop_ns:
            missing = f"starts at {_s(first)} s" if first > start_ns else f"ends at {_s(last)} s"
            raise UserError(
                f"{where}: {self.label}: the table {missing}; it must cover the run from "
                f"{_s(start_ns)} to {_s(stop_ns)} s (its times span {_s(first)} .. {_s(last)} s)"
            )

    def sample(
        self, times_ns: np.ndarray, interpolation: str = "linear", names: list[str] | None = None
    ) -> dict[str, np.ndarray]:
        """The columns' values at ``times_ns`` (int64, inside the table): linear or held."""
        t, q = self.times_ns, np.asarray(times_ns, dtype=np.int64)
        i = np.searchsorted(t, q, side="right") - 1  # the last row at or before each time
        if len(i) and (i.min() < 0 or q.max() > t[-1]):
            raise ValueError("sampling times outside the table")
        j = np.minimum(i + 1, len(t) - 1)
        at = t[i] == q
        span = np.where(at, 1, t[j] - t[i])
        w0 = (t[j] - q).astype(np.float64) / span.astype(np.float64)
        w1 = (q - t[i]).astype(np.float64) / span.astype(np.float64)
        out = {}
        for name in names or list(self.columns):
            col = self.columns[name]
            held = col.values[i]
            if interpolation == "hold" or not col.interpolable or at.all():
                out[name] = held
                continue
            v0, v1 = held.astype(np.float64), col.values[j].astype(np.float64)
            value = np.where(at, v0, w0 * v0 + w1 * v1)
            out[name] = value.astype(col.values.dtype)
        return out


def _s(ns: int) -> str:
    return repr(ns / NS)


def read_table(
    path: Path, topic: str | None = None, types: dict[str, str] | None = None, where: str = "table"
) -> Table:
    """A CSV file, or one topic of an MCAP log, as a checked Table; UserError names ``where``,
    the file and the line, column or time."""
    path = Path(path)
    types = dict(types or {})
    for name, vtype in types.items():
        if vtype not in TABLE_TYPES:
            raise UserError(f"{where}: types.{name}: {vtype!r} is not a table type (one of {', '.join(TABLE_TYPES)})")
    with open_input(path, "an input table", MAX_TABLE, where) as f:
        is_log = path.suffix in LOG_SUFFIXES or f.peek(5)[:5] == b"\x89MCAP"
        if is_log:
            h = hashlib.sha256()
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        elif topic is not None:
            raise UserError(f"{where}: {path} is a CSV file; 'topic' applies to MCAP logs only")
        else:
            table = _from_csv(path, f, types, where)
    if is_log:
        if topic is None:
            raise UserError(f'{where}: {path} is an MCAP log: give the topic to read (topic = "/plant")')
        table = _from_log(path, topic, types, where, h.hexdigest())
    unknown = sorted(set(types) - set(table.columns))
    if unknown:
        raise UserError(
            f"{where}: types.{unknown[0]}: {table.label} has no column {unknown[0]!r} "
            f"(columns: {', '.join(table.columns)})"
        )
    return table


# -- CSV ---------------------------------------------------------------------------------------


class _Hashed(io.RawIOBase):
    """A binary stream read through, every byte added to ``digest``."""

    def __init__(self, inner, digest) -> None:
        self.inner, self.digest = inner, digest

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        n = self.inner.readinto(buffer)
        self.digest.update(memoryview(buffer)[:n])
        return n


def _csv_rows(f, digest, where: str, path: Path):
    """(line, cells) of every non-blank row of the CSV stream ``f`` (UTF-8), hashed as read."""
    text = io.TextIOWrapper(io.BufferedReader(_Hashed(f, digest)), encoding="utf-8-sig", newline="")
    reader = csv.reader(text)
    try:
        for row in reader:
            if row:
                yield reader.line_num, row
    except UnicodeDecodeError:
        raise UserError(f"{where}: {path}: not a UTF-8 text file (a table is a CSV file or an MCAP log)") from None
    except csv.Error as exc:
        raise UserError(f"{where}: {path}: not a CSV file ({exc})") from None


class _Numbers:
    """A column read as float64 while every cell is a finite number (``fast``), else read again."""

    def __init__(self, declared: str | None) -> None:
        self.declared = declared
        self.fast = declared in (None, "Float64", "Float32")
        self.values = array("d")
        self.inexact: tuple[int, str] | None = None  # the first integer a float64 cannot hold

    def add(self, cell: str, line: int) -> None:
        try:
            value = float(cell)
        except ValueError:
            self.fast = False
            return
        if value - value != 0 or "_" in cell:  # float() reads "inf", "nan", "1_000"
            self.fast = False
            return
        self.values.append(value)
        if abs(value) >= 2**53 and self.inexact is None and not self.declared and _INT.fullmatch(cell.strip()):
            if float(int(cell)) != int(cell):
                self.inexact = (line, cell.strip())


def _header(first: tuple[int, list[str]] | None, path: Path, where: str) -> list[str]:
    if first is None:
        raise UserError(f"{where}: {path}: empty (expected a header line: time, then the column names)")
    names = [h.strip() for h in first[1]]
    if len(names) < 2:
        raise UserError(f"{where}: {path}: line 1: expected a time column and at least one named column")
    seen = {names[0]}
    for k, name in enumerate(names[1:], start=2):
        if not name:
            raise UserError(f"{where}: {path}: line 1: column {k} has no name")
        if name in seen:
            raise UserError(f"{where}: {path}: line 1: column {name!r} appears twice")
        seen.add(name)
    return names


def _from_csv(path: Path, f, types: dict[str, str], where: str) -> Table:
    """The CSV stream ``f`` as a Table: one pass keeps the times and the number columns; the
    columns holding other cells are read again as text (``_csv_column``)."""
    digest = hashlib.sha256()
    rows = _csv_rows(f, digest, where, path)
    names = _header(next(rows, None), path, where)
    here = f"{where}: {path}"
    columns = [_Numbers(types.get(name)) for name in names[1:]]
    lines, times = array("q"), array("q")
    previous = ""
    for line, row in rows:
        if len(row) != len(names):
            raise UserError(f"{here}: line {line}: {len(row)} cells, the header has {len(names)}")
        ns = _time(row[0], line, names[0], here)
        if times and ns == times[-1] and row[0].strip() != previous and Decimal(row[0].strip()) != Decimal(previous):
            raise UserError(
                f"{here}: line {line}: time {row[0].strip()} is less than 1 ns after {previous} "
                f"(the master's time base is 1 ns)"
            )
        times.append(ns)
        lines.append(line)
        previous = row[0].strip()
        for column, cell in zip(columns, row[1:], strict=True):
            if column.fast:
                column.add(cell, line)
    if not lines:
        raise UserError(f"{here}: no data rows after the header")
    times_ns = np.frombuffer(times, dtype=np.int64)
    check_times(times_ns, here, lambda k: f"line {lines[k]}")
    out = {name: _number_column(name, column, here) for name, column in zip(names[1:], columns, strict=True)}
    again = [k for k, name in enumerate(names[1:], start=1) if out[name] is None]
    if again:
        cells = _text_again(f, digest, again, len(names), where, path)
        for k in again:
            out[names[k]] = _csv_column(names[k], cells[k], lines, types.get(names[k]), here)
    return Table(path, times_ns, out, digest.hexdigest())


def _number_column(name: str, column: _Numbers, here: str) -> Column | None:
    """The column of numbers read in the first pass (None: it is to be read as text)."""
    values = np.frombuffer(column.values, dtype=np.float64)
    if column.fast and column.declared == "Float32":
        values = values.astype(np.float32)
        column.fast = bool(np.isfinite(values).all())
    if not column.fast:
        return None
    if column.inexact is not None:
        line, cell = column.inexact
        raise UserError(
            f"{here}: column {name!r} (Float64): line {line}: the integer {cell} is not exact as a Float64; "
            f'declare the column\'s type (types = {{ {name} = "Int64" }})'
        )
    return Column(name, column.declared or "Float64", values, column.declared is not None)


def _text_again(f, digest, keys: list[int], width: int, where: str, path: Path) -> dict[int, list[str]]:
    """The cells of the columns ``keys``, the file read again from its start (and refused if it
    changed meanwhile)."""
    cells: dict[int, list[str]] = {k: [] for k in keys}
    second = hashlib.sha256()
    f.seek(0)
    rows = _csv_rows(f, second, where, path)
    next(rows, None)  # the header
    for _, row in rows:
        if len(row) != width:
            break
        for k in keys:
            cells[k].append(row[k])
    if second.digest() != digest.digest():
        raise UserError(f"{where}: {path}: changed while it was read; refused")
    return cells


def _time(cell: str, line: int, name: str, here: str) -> int:
    """A CSV time in integer ns; UserError naming the line for what is not a time of the time base."""
    text = cell.strip()
    ns = _ns(text)
    if ns is None:
        raise UserError(f"{here}: line {line}: time column {name!r}: {_shown(cell)} is not a number")
    if abs(ns) > MAX_NS:
        raise UserError(
            f"{here}: line {line}: time column {name!r}: {_shown(text)} s is beyond the {MAX_NS / NS:,.0f} s "
            f"(2^53 ns, about 104 days) frictwin's time base holds"
        )
    return ns


def _shown(cell: str) -> str:
    """A cell as a message shows it: its repr, cut to 60 characters."""
    text = repr(cell)
    return text if len(text) <= 60 else f"{text[:50]}... ({len(cell):,} characters)"


def _ns(text: str) -> int | None:
    """Decimal seconds to integer ns, exactly (half to even); None for what is not a number; a
    number beyond ``MAX_NS`` is some number beyond it (never computed digit by digit)."""
    found = _DECIMAL.fullmatch(text)
    if found is None or not (found.group(2) or found.group(3)):
        if not _FLOAT.fullmatch(text):
            return None
        value = Decimal(text)
        if value.copy_abs() > MAX_NS:  # seconds: far beyond, whatever its exponent
            return MAX_NS + 1
        return int((value * NS).to_integral_value(ROUND_HALF_EVEN))  # with an exponent
    sign, whole, frac = found.groups()
    if len(whole.lstrip("0")) > 12:
        return MAX_NS + 1
    ns = int(whole or "0") * NS + int(frac[:9].ljust(9, "0"))
    rest = frac[9:].rstrip("0")
    if rest and (rest[0] > "5" or (rest[0] == "5" and (len(rest) > 1 or ns % 2))):
        ns += 1
    return -ns if sign == "-" else ns


def check_times(times: np.ndarray, here: str, row: Callable[[int], str]) -> None:
    """UserError naming the row where the times decrease."""
    back = np.flatnonzero(np.diff(times) < 0)
    if len(back):
        k = int(back[0]) + 1
        raise UserError(
            f"{here}: {row(k)}: time {_s(int(times[k]))} s is before the previous time "
            f"{_s(int(times[k - 1]))} s (the time column must not decrease)"
        )


def _csv_column(name: str, cells: list[str], lines: list[int], declared: str | None, here: str) -> Column:
    fast = _floats(cells, declared or "Float64") if declared in (None, "Float64", "Float32") else None
    vtype = declared or ("Float64" if fast is not None else _infer(cells))
    where = f"{here}: column {name!r} ({vtype})"
    if fast is not None and not declared and np.abs(fast).max() >= 2**53:
        for line, cell in zip(lines, cells, strict=True):
            if _INT.fullmatch(cell.strip()) and float(int(cell)) != int(cell):
                raise UserError(
                    f"{where}: line {line}: the integer {cell.strip()} is not exact as a Float64; "
                    f'declare the column\'s type (types = {{ {name} = "Int64" }})'
                )
    if fast is not None:
        return Column(name, vtype, fast, declared is not None)
    parse = _PARSERS[TYPES[vtype].kind if vtype != "Enumeration" else "int"]
    values = []
    for line, cell in zip(lines, cells, strict=True):
        try:
            values.append(parse(cell, vtype))
        except ValueError as exc:
            raise UserError(f"{where}: line {line}: {cell!r} {exc}") from None
    return Column(name, vtype, _array(values, vtype), declared is not None)


def _infer(cells: list[str]) -> str:
    """Boolean (true/false), Float64 (what Python reads as a float: non-finite and odd forms are
    then refused by the parser, naming the line), else String."""
    if all(c.strip().lower() in ("true", "false") for c in cells):
        return "Boolean"
    try:
        [float(c) for c in cells]
    except ValueError:
        return "String"
    return "Float64"


def _floats(cells: list[str], vtype: str) -> np.ndarray | None:
    """The fast path of a float column: every cell a finite decimal literal (else None)."""
    try:
        values = np.array([float(c) for c in cells], dtype=np.float64)
    except ValueError:
        return None
    if vtype == "Float32":
        values = values.astype(np.float32)
    if not np.isfinite(values).all() or "_" in "".join(cells):  # float() reads "1_000", "inf", "nan"
        return None
    return values


def _parse_float(cell: str, vtype: str) -> float:
    text = cell.strip()
    if not _FLOAT.fullmatch(text):
        raise ValueError("is not a number")
    value = float(text)
    if not np.isfinite(value) or (vtype == "Float32" and not np.isfinite(np.float32(value))):
        raise ValueError(f"is not a finite {vtype}")
    return value


def _parse_int(cell: str, vtype: str) -> int:
    text = cell.strip()
    if not _INT.fullmatch(text):
        raise ValueError("is not an integer")
    return _in_range(int(text), vtype)


def _in_range(value: int, vtype: str) -> int:
    t = TYPES[vtype]
    if not t.lo <= value <= t.hi:
        raise ValueError(f"is out of the range of {vtype} ({t.lo}..{t.hi})")
    return value


def _parse_bool(cell: str, vtype: str) -> bool:
    value = _BOOLS.get(cell.strip().lower())
    if value is None:
        raise ValueError("is not a Boolean (true, false, 1 or 0)")
    return value


def _parse_binary(cell: str, vtype: str) -> bytes:
    text = cell.strip()
    if not _HEX.fullmatch(text):
        raise ValueError('is not hex text (a Binary\'s bytes, "666f6f")')
    return bytes.fromhex(text)


def _parse_string(cell: str, vtype: str) -> str:
    return cell


_PARSERS = {
    "float": _parse_float,
    "int": _parse_int,
    "bool": _parse_bool,
    "binary": _parse_binary,
    "string": _parse_string,
}


def _array(values: list, vtype: str) -> np.ndarray:
    if _DTYPES[vtype] is object:
        out = np.empty(len(values), dtype=object)
        out[:] = values
        return out
    return np.array(values, dtype=_DTYPES[vtype])


# -- MCAP logs -----------------------------------------------------------------------------------

_LOG_KINDS = {"number": "Float64", "boolean": "Boolean", "string": "String", "binary": "Binary"}
_FROM_KIND = {
    "number": {"Float64", "Float32"},
    "boolean": {"Boolean"},
    "string": {"String"},
    "binary": {"Binary"},
    "integer": {
        "Float64",
        "Float32",
        "Int8",
        "UInt8",
        "Int16",
        "UInt16",
        "Int32",
        "UInt32",
        "Int64",
        "UInt64",
        "Enumeration",
    },
}


def _from_log(path: Path, topic: str, types: dict[str, str], where: str, digest: str) -> Table:
    reader = log_reader()
    if reader is None:
        raise UserError(f"{where}: {path}: reading MCAP logs needs orchestrator.logs (import orchestrator)")
    try:
        read = reader(path, topic)
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from None
    here = f"{where}: {path} (topic {read.name})"
    if len(read.times_ns) == 0:
        raise UserError(f"{here}: no messages")
    times = np.asarray(read.times_ns, dtype=np.int64)
    check_times(times, here, lambda k: f"message {k + 1} (log time {int(times[k])} ns)")
    table = Table(path, times, {}, digest, read.name)
    for name, spec in read.specs.items():
        kind = spec.kind
        if kind not in _FROM_KIND:
            if name in types:
                raise UserError(
                    f"{here}: types.{name}: field {name!r} is a {kind or 'untyped'} field; a table column holds scalars"
                )
            table.notes.append(f"{here}: field {name!r} ({kind or 'untyped'}) left out: a table column holds scalars")
            continue
        col = table.columns[name] = _log_column(name, kind, read.fields[name], types.get(name), times, here)
        prop = (read.schema.get("properties") or {}).get(name) if isinstance(read.schema, dict) else None
        text = prop.get("description") if isinstance(prop, dict) else None
        if isinstance(text, str):  # "<description> [<unit>]", as frictwin writes it
            found = re.fullmatch(r"(.*?)(?: \[([^\]]*)\])?", text, re.S)
            col.description, col.unit = found.group(1), found.group(2) or ""
    if not table.columns:
        raise UserError(f"{here}: no field a table can hold (scalars of a number, integer, boolean or string type)")
    return table


def _log_column(name: str, kind: str, values: np.ndarray, declared: str | None, times: np.ndarray, here: str) -> Column:
    vtype = declared or _LOG_KINDS.get(kind) or ("UInt64" if values.dtype == np.uint64 else "Int64")
    where = f"{here}: field {name!r}"
    if vtype not in _FROM_KIND[kind]:
        raise UserError(f"{where}: a {kind} field cannot be read as {vtype}")
    if kind == "number":
        bad = np.flatnonzero(~np.isfinite(values.astype(np.float64)))
        if len(bad):
            raise UserError(f"{where}: at t={_s(int(times[bad[0]]))} s: {values[bad[0]]} is not a finite number")
    else:
        bad = [k for k, v in enumerate(values.tolist()) if v is None]
        if len(bad):
            raise UserError(f"{where}: at t={_s(int(times[bad[0]]))} s: a value that is not a {kind}")
    if kind == "integer" and vtype not in ("Float64", "Float32"):
        try:
            values = _array([_in_range(int(v), vtype) for v in values.tolist()], vtype)
        except ValueError as exc:
            raise UserError(f"{where}: as {vtype}: a value {exc}") from None
    elif vtype in ("Float64", "Float32"):
        values = values.astype(_DTYPES[vtype])
        if vtype == "Float32" and not np.isfinite(values).all():
            raise UserError(f"{where}: a value is beyond the range of Float32")
    elif _DTYPES[vtype] is object:
        values = _array(values.tolist(), vtype)
    return Column(name, vtype, values, declared is not None)
