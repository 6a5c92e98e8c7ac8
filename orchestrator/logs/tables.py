"""A log's topics as tables: Arrow (``Topic.to_arrow``), pandas (``Topic.to_pandas``), and the
blocks ``logs.parquet_export`` writes (``frictwin logs export --parquet``).

The columns are ``t_ns`` (the log time, int64 nanoseconds), then every field, typed as the reader
types it (float64, int64, bool, string, binary; an array field a fixed-size list, its shape in
the field's metadata ``x-shape``); each field's unit and description are field metadata
(``unit``, ``description``). pyarrow (``frictwin[sweep]``) and pandas are optional (``INSTALL``).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Protocol

import numpy as np

from orchestrator.cosim.timebase import NS
from orchestrator.logs.payloads import FieldSpec, spec_of

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

#: what installs an optional module: pyarrow comes with the extra [sweep], pandas on its own
INSTALL = {"pyarrow": "pip install frictwin[sweep]", "pandas": "pip install pandas"}
TIME = "t_ns"
TIME_METADATA = {"unit": "ns", "description": "log time = simulated time, integer nanoseconds"}


class Topic(Protocol):
    """What a table is made from: ``logs.reader.Topic`` (this module may not import the reader)."""

    name: str
    times_ns: np.ndarray
    fields: dict[str, np.ndarray]
    schema: dict
    specs: dict[str, FieldSpec]
    units: dict[str, str]
    descriptions: dict[str, str]


def require(module: str):
    """The optional module, or one ImportError saying what to install."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        top = module.split(".")[0]
        raise ImportError(f"frictwin's tables need {top}, which is not installed: {INSTALL[top]}") from None


def _values(pa, column: np.ndarray):
    """One column's values as an Arrow array: numbers and booleans from their buffers (no copy of
    numbers; pa.array would import pandas), other objects by pyarrow's inference (None is
    null), what it cannot type as JSON text."""
    if column.dtype.kind in "fiu":
        column = np.ascontiguousarray(column)
        return pa.Array.from_buffers(pa.from_numpy_dtype(column.dtype), len(column), [None, pa.py_buffer(column)])
    if column.dtype == np.bool_:
        bits = np.packbits(column, bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), len(column), [None, pa.py_buffer(bits)])
    if column.dtype != object:
        return pa.array(column)
    try:
        return pa.array(column, from_pandas=False)
    except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError):
        return pa.array([v if v is None or isinstance(v, str) else json.dumps(v, default=str) for v in column])


def _field(pa, name: str, spec: FieldSpec, column: np.ndarray, units: dict, notes: dict):
    if spec.kind == "array":
        flat = column.reshape(len(column), -1)
        values = pa.FixedSizeListArray.from_arrays(_values(pa, flat.ravel()), flat.shape[1])
    else:
        values = _values(pa, column)
    metadata = {key: v for key, v in (("unit", units.get(name)), ("description", notes.get(name))) if v}
    if spec.kind == "array":
        metadata["x-shape"] = json.dumps(list(spec.shape or (flat.shape[1],)))
    return pa.field(name, values.type, metadata=metadata or None), values


def arrow_table(
    topic: str, times_ns: np.ndarray, columns: dict[str, np.ndarray], specs: dict[str, FieldSpec], units, notes
) -> pa.Table:
    """A block of a topic as an Arrow table (the module's columns)."""
    pa = require("pyarrow")
    fields = [pa.field(TIME, pa.int64(), nullable=False, metadata=TIME_METADATA)]
    arrays = [_values(pa, np.asarray(times_ns, dtype=np.int64))]
    for name, column in columns.items():
        spec = specs.get(name) or spec_of(name, column)
        f, values = _field(pa, name, spec, column, units, notes)
        fields.append(f)
        arrays.append(values)
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata={"topic": topic}))


def to_arrow(topic: Topic) -> pa.Table:
    """A topic (``Log.topic``, readable) as an Arrow table."""
    specs = topic.specs or {n: spec_of(n, c) for n, c in topic.fields.items()}
    return arrow_table(topic.name, topic.times_ns, topic.fields, specs, topic.units, topic.descriptions)


def to_pandas(topic: Topic) -> pd.DataFrame:
    """A topic as a DataFrame indexed by ``t`` (seconds, float64): ``t_ns``, then every field,
    an array field one column per element (``x[1]``, ...); ``attrs`` holds the topic and units."""
    pd = require("pandas")
    data: dict[str, np.ndarray] = {TIME: topic.times_ns}
    units = {TIME: "ns"}
    for name, column in topic.fields.items():
        spec = topic.specs.get(name) or spec_of(name, column)
        names = spec.element_names() if spec.kind == "array" else [name]
        flat = column.reshape(len(column), -1)
        for k, element in enumerate(names):
            data[element] = flat[:, k] if spec.kind == "array" else column
            if name in topic.units:
                units[element] = topic.units[name]
    frame = pd.DataFrame(data, index=pd.Index(topic.times_ns / NS, name="t"), copy=False)
    frame.attrs.update({"topic": topic.name, "units": units})
    return frame
