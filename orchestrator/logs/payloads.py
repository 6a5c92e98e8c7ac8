"""JSON messages into typed columns: the payload contract of a frictwin channel.

Each message is one JSON object ``{"t": <seconds>, "<var>": <value>, ...}`` typed by the
channel's jsonschema (docs/log-format.md#channels-and-messages): numbers as float64, integers
exactly (never through float64), booleans, strings, base64 binary, arrays as (n, count) columns.
Nested objects become dotted names (``pose.x``); without a schema the first value gives the kind.
JSON ``null`` is NaN; values that do not fit their field become NaN or None and are counted.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
from dataclasses import dataclass
from operator import itemgetter

import numpy as np
import orjson

KINDS = ("number", "integer", "boolean", "string", "binary", "array", "object")
_ELEMENT_DTYPES = {"number": np.float64, "integer": np.int64, "boolean": np.bool_}
MAX_DEPTH = 64  # nesting levels a message or schema may have: deeper ones are left out, not recursed into


@dataclass(frozen=True)
class FieldSpec:
    """One field of a channel: its flattened name, where it sits in a message, its kind."""

    name: str
    path: tuple[str, ...]
    kind: str
    element: str = ""  # arrays: the element kind
    shape: tuple[int, ...] = ()  # arrays: x-shape (or the element count)

    @property
    def count(self) -> int:
        return math.prod(self.shape) if self.shape else 1

    def element_names(self) -> list[str]:
        """``name[i]`` (1-based, like FMI array elements), ``name[i,j]`` for several dimensions."""
        index = np.indices(self.shape).reshape(len(self.shape), -1).T + 1
        return [f"{self.name}[{','.join(map(str, ix))}]" for ix in index.tolist()]

    def describe(self) -> str:
        if self.kind == "array":
            return f"{self.name} ({self.element}[{'x'.join(map(str, self.shape))}])"
        return self.name if self.kind == "number" else f"{self.name} ({self.kind})"


def _kind(prop: dict) -> str:
    kind = prop.get("type", "")
    if isinstance(kind, list):  # e.g. ["number", "null"]
        kind = next((k for k in kind if k != "null"), "")
    if kind == "string" and prop.get("contentEncoding") == "base64":
        return "binary"
    return kind if kind in KINDS else ""


def specs_from_schema(schema: dict, prefix: tuple[str, ...] = ()) -> dict[str, FieldSpec]:
    """The fields a jsonschema object declares ('t' at the top level excluded); a property of
    unknown type gets kind '' (taken from the data)."""
    out: dict[str, FieldSpec] = {}
    props = schema.get("properties") if isinstance(schema, dict) else None
    for key, prop in (props or {}).items() if isinstance(props, dict) else ():
        path = (*prefix, key)
        if path == ("t",) or not isinstance(prop, dict):
            continue
        kind = _kind(prop)
        if kind == "object" and isinstance(prop.get("properties"), dict):
            out.update(specs_from_schema(prop, path))
            continue
        name = ".".join(path)
        if kind == "array":
            items = prop.get("items") if isinstance(prop.get("items"), dict) else {}
            count, shape = prop.get("maxItems", prop.get("minItems")), prop.get("x-shape")
            if not (isinstance(shape, list) and shape and all(isinstance(d, int) and d > 0 for d in shape)):
                shape = [count] if isinstance(count, int) and count > 0 else []
            element = _kind(items) if _kind(items) in _ELEMENT_DTYPES or _kind(items) == "string" else "object"
            out[name] = (
                FieldSpec(name, path, "array", element, tuple(shape)) if shape else FieldSpec(name, path, "object")
            )
        else:
            out[name] = FieldSpec(name, path, kind)
    return out


def _kind_of(value) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "number"
    if isinstance(value, str):
        return "string"
    return "object"


def infer_specs(rows: list[dict], known: dict[str, FieldSpec]) -> dict[str, FieldSpec]:
    """``known`` completed from the data: kinds for fields without one and the fields the
    schema does not declare (in first-seen order)."""
    found: dict[str, FieldSpec] = {}

    def visit(obj: dict, prefix: tuple[str, ...]) -> None:
        for key, value in obj.items():
            path = (*prefix, key)
            name = ".".join(path)
            if path == ("t",) or (name in found and found[name].kind):
                continue
            if isinstance(value, dict) and not (name in known and known[name].kind):
                visit(value, path)
            elif name in known and known[name].kind:
                found[name] = known[name]
            elif value is None:
                found.setdefault(name, FieldSpec(name, path, ""))
            elif isinstance(value, list):
                kinds = {_kind_of(v) for v in value}
                element = kinds.pop() if len(kinds) == 1 else ("number" if kinds <= {"integer", "number"} else "object")
                found[name] = (
                    FieldSpec(name, path, "array", element, (len(value),)) if value else FieldSpec(name, path, "object")
                )
            else:
                found[name] = FieldSpec(name, path, _kind_of(value))

    for row in rows:
        visit(row, ())
    merged = {**known, **found}
    return {n: s if s.kind else FieldSpec(n, s.path, "number") for n, s in merged.items()}


def parse_rows(payloads: list[bytes], numbers: bool = False) -> tuple[list[dict], list[int]]:
    """The payloads as dicts, and the indexes of those that are not a JSON object or nest deeper
    than ``MAX_DEPTH``. ``numbers``: the schema declares floats only, so orjson may parse them
    (faster than json: the same values, but an integer beyond 64 bits would become a float, so not
    for other fields); what it refuses (NaN, Infinity, 1e400, lone surrogates) goes to json."""
    joined = b"[" + b",".join(payloads) + b"]"
    # brackets beyond one object per message bound every message's depth: deeper ones are looked for
    # only when there are that many (a block of frictwin's messages has none)
    nested = joined.count(b"[") + joined.count(b"{") - 1 - len(payloads) > MAX_DEPTH
    suspects = {i for i, p in enumerate(payloads) if p.count(b"[") + p.count(b"{") > MAX_DEPTH} if nested else ()
    for loads in (orjson.loads, json.loads) if numbers else (json.loads,):
        try:
            rows = loads(joined)
            if set(map(type, rows)) <= {dict}:  # every one a JSON object (a C loop, not a generator)
                if not suspects:
                    return rows, []
                bad = [i for i in sorted(suspects) if deeper(rows[i], MAX_DEPTH)]
                dropped = set(bad)
                return ([r for i, r in enumerate(rows) if i not in dropped] if bad else rows), bad
        except (ValueError, RecursionError):  # JSONDecodeError (orjson's too), UnicodeDecodeError; too deep
            pass
    rows, bad = [], []
    for i, p in enumerate(payloads):
        try:
            row = json.loads(p)
        except (ValueError, RecursionError):
            row = None
        if type(row) is dict and (i not in suspects or not deeper(row, MAX_DEPTH)):
            rows.append(row)
        else:
            bad.append(i)
    return rows, bad


def deeper(value, limit: int) -> bool:
    """Whether a parsed value nests deeper than ``limit`` (without recursion)."""
    stack = [(value, 1)]
    while stack:
        v, d = stack.pop()
        if d > limit:
            return True
        children = v.values() if isinstance(v, dict) else v if isinstance(v, list) else ()
        stack.extend((x, d + 1) for x in children if isinstance(x, dict | list))
    return False


def _values(rows: list[dict], path: tuple[str, ...]) -> list:
    if len(path) == 1:
        key = path[0]
        return [r.get(key) for r in rows]
    out = []
    for r in rows:
        for key in path:
            r = r.get(key) if isinstance(r, dict) else None
        out.append(r)
    return out


def _to_float(v) -> float:
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    return math.nan


def _number(values: list) -> tuple[np.ndarray, int]:
    try:
        a = np.array(values)
        if a.dtype.kind in "fiu" and a.ndim == 1:
            return a.astype(np.float64, copy=False), 0
    except (ValueError, TypeError, OverflowError):
        pass
    col = np.array([_to_float(v) for v in values], dtype=np.float64)
    return col, sum(1 for v in values if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))))


def _integer(values: list) -> tuple[np.ndarray, int]:
    try:
        a = np.array(values)
    except (ValueError, TypeError, OverflowError):
        a = np.array(values, dtype=object)
    if a.ndim == 1 and a.dtype.kind in "iu":
        return a, 0
    if a.ndim == 1 and a.dtype.kind == "b":
        return a.astype(np.int64), 0
    col = np.empty(len(values), dtype=object)
    col[:] = [v if isinstance(v, int) and not isinstance(v, bool) else None for v in values]
    return col, sum(1 for v in col if v is None)


def _boolean(values: list) -> tuple[np.ndarray, int]:
    if all(type(v) is bool for v in values):
        return np.array(values, dtype=bool), 0
    col = np.empty(len(values), dtype=object)
    col[:] = [v if type(v) is bool else None for v in values]
    return col, sum(1 for v in col if v is None)


def _b64(v):
    try:
        return base64.b64decode(v, validate=True) if isinstance(v, str) else None
    except (binascii.Error, ValueError):
        return None


def _objects(values: list, kind: str) -> tuple[np.ndarray, int]:
    col = np.empty(len(values), dtype=object)
    if kind == "string":
        col[:] = [v if isinstance(v, str) else None for v in values]
    elif kind == "binary":
        col[:] = [_b64(v) for v in values]
    else:
        col[:] = values
        return col, 0
    return col, sum(1 for v in col if v is None)


def _array(values: list, spec: FieldSpec) -> tuple[np.ndarray, int]:
    n, count = len(values), spec.count
    good = [isinstance(v, list) and len(v) == count for v in values]
    dtype = _ELEMENT_DTYPES.get(spec.element)
    if all(good) and dtype is not None:
        try:
            a = np.array(values)
            if a.shape == (n, count) and (
                a.dtype.kind in "fiub"
                if dtype is np.float64
                else a.dtype == dtype or (dtype is np.int64 and a.dtype.kind == "u")
            ):
                return (a.astype(np.float64) if dtype is np.float64 else a), 0
        except (ValueError, TypeError, OverflowError):
            pass
    if dtype is np.float64:
        col = np.full((n, count), math.nan)
        for i, v in enumerate(values):
            if good[i]:
                col[i] = [_to_float(x) for x in v]
        return col, n - sum(good)
    col = np.empty((n, count), dtype=object)
    for i, v in enumerate(values):
        if good[i]:
            col[i] = v
    return col, n - sum(good)


def column(values: list, spec: FieldSpec) -> tuple[np.ndarray, int]:
    """The values of one field as an array, and how many did not fit the field's kind."""
    if spec.kind == "number":
        return _number(values)
    if spec.kind == "integer":
        return _integer(values)
    if spec.kind == "boolean":
        return _boolean(values)
    if spec.kind == "array":
        return _array(values, spec)
    return _objects(values, spec.kind)


def columns(rows: list[dict], specs: dict[str, FieldSpec]) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Every field's column, and per field the number of values that did not fit (if any)."""
    out: dict[str, np.ndarray] = {}
    misfits: dict[str, int] = {}
    plain = [s for s in specs.values() if s.kind == "number" and len(s.path) == 1]
    if len(plain) > 1 and rows:  # the common case in one go: a table of floats
        try:
            table = np.array(list(map(itemgetter(*[s.path[0] for s in plain]), rows)))
            if table.dtype.kind in "fiu" and table.shape == (len(rows), len(plain)):
                table = table.astype(np.float64, copy=False)
                out.update({s.name: table[:, i].copy() for i, s in enumerate(plain)})
        except (KeyError, ValueError, TypeError, OverflowError):
            pass
    for name, spec in specs.items():
        if name not in out:
            out[name], bad = column(_values(rows, spec.path), spec)
            if bad:
                misfits[name] = bad
    return out, misfits


def spec_of(name: str, column: np.ndarray) -> FieldSpec:
    """The field a column holds, from its dtype (for topics built without a schema)."""
    kind = {"f": "number", "i": "integer", "u": "integer", "b": "boolean"}.get(column.dtype.kind, "object")
    if column.ndim == 2:
        return FieldSpec(name, (name,), "array", kind, (column.shape[1],))
    return FieldSpec(name, (name,), kind)


def concat(pieces: list[np.ndarray]) -> np.ndarray:
    """Columns of one field joined; integers of differing types become objects (exact)."""
    if len(pieces) == 1:
        return pieces[0]
    kinds = {p.dtype.kind for p in pieces}
    if len({p.dtype for p in pieces}) > 1 and (kinds & {"i", "u"}) and not kinds <= {"f", "i"}:
        pieces = [p.astype(object) for p in pieces]
    return np.concatenate(pieces)
