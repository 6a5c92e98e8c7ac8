"""How values of every type live in the master's one float64 bus, outside the Float64 fast path.

Every element takes ``FmiType.width`` slots, each a finite float64, so a sample is still one copy
of the bus and the non-finite check still covers every slot: numbers up to 32 bits as the value
(Float32 widened exactly), Int64 and UInt64 as the value then its high and low 32 bits (rebuilt
exactly), Boolean as 0.0 or 1.0, String and Binary as an index into the run's ``ObjectTable``.
``reader`` and ``writer`` are the typed get and set through a ``Buffer``; ``decode`` turns
recorded bus columns back into JSON-ready values, exactly.
"""

from __future__ import annotations

import base64
import ctypes
import json
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from orchestrator.cosim.fmi.variables import TYPES, VarInfo
from orchestrator.cosim.status import LAST_SUCCESS

if TYPE_CHECKING:
    from orchestrator.cosim.slaves.base import Slave

_MASK = 0xFFFFFFFF


class ObjectTable:
    """The strings and byte strings of a run, by index (index 0 is ``b""``)."""

    def __init__(self) -> None:
        self.values: list[bytes] = [b""]
        self.index: dict[bytes, int] = {b"": 0}
        self._json: dict[str, list[str]] = {"string": [], "binary": []}

    def id(self, value: bytes | str | None) -> int:
        if value is None:
            value = b""
        elif isinstance(value, str):
            value = value.encode()
        found = self.index.get(value)
        if found is None:
            found = self.index[value] = len(self.values)
            self.values.append(value)
        return found

    def json(self, kind: str) -> list[str]:
        """The JSON text of every value, by index: a string (``kind`` "string", UTF-8 with
        replacement) or base64 (``kind`` "binary"); extended as the table grows."""
        done = self._json[kind]
        for v in self.values[len(done) :]:
            done.append(json.dumps(v.decode(errors="replace") if kind == "string" else base64.b64encode(v).decode()))
        return done


class Buffer:
    """The values of one typed FMI call: ``args`` are what the C function takes (one ctypes
    array; Binary: the sizes and the pointers); items read and write Python values."""

    def __init__(self, ctype, n: int) -> None:
        self.ctype, self.n = ctype, n
        if ctype == "binary":
            self.sizes = (ctypes.c_size_t * max(1, n))()
            self.data = (ctypes.POINTER(ctypes.c_uint8) * max(1, n))()
            self.keep: list = [None] * n  # the byte arrays the pointers point into
            self.args = (self.sizes, self.data)
        elif ctype is None:  # a Python slave: plain values
            self.array = [None] * n
            self.args = (self.array,)
        else:
            self.array = (ctype * max(1, n))()
            self.args = (self.array,)

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int):
        if self.ctype == "binary":
            return ctypes.string_at(self.data[i], self.sizes[i]) if self.data[i] else b""
        return self.array[i]

    def __setitem__(self, i: int, value) -> None:
        if self.ctype == "binary":
            data = (ctypes.c_uint8 * max(1, len(value))).from_buffer_copy(value or b"\0")
            self.keep[i] = data
            self.sizes[i] = len(value)
            self.data[i] = ctypes.cast(data, ctypes.POINTER(ctypes.c_uint8))
        elif self.ctype is ctypes.c_char_p and isinstance(value, str):
            self.array[i] = value.encode()
        else:
            self.array[i] = value


def _encode(vtype: str, objects: ObjectTable) -> Callable:
    """f(bus, slot, value): write one element's slots."""
    kind = TYPES[vtype].kind
    if TYPES[vtype].width == 3:

        def wide(bus, s, v):
            v = int(v)
            bus[s], bus[s + 1], bus[s + 2] = float(v), float(v >> 32), float(v & _MASK)

        return wide
    if kind == "bool":

        def boolean(bus, s, v):
            bus[s] = 1.0 if v else 0.0

        return boolean
    if kind in ("string", "binary"):

        def interned(bus, s, v):
            bus[s] = float(objects.id(v))

        return interned

    def number(bus, s, v):
        bus[s] = float(v)

    return number


def _decode(vtype: str, objects: ObjectTable) -> Callable:
    """f(bus, slot) -> one element's value, as the setter takes it."""
    t = TYPES[vtype]
    if t.width == 3:
        return lambda bus, s: (int(bus[s + 1]) << 32) | int(bus[s + 2])
    if t.kind == "bool":
        return lambda bus, s: bus[s] != 0.0
    if t.kind in ("string", "binary"):
        return lambda bus, s: objects.values[int(bus[s])]
    if t.kind == "int":
        return lambda bus, s: int(bus[s])
    return lambda bus, s: bus[s]


def _elements(variables: list[VarInfo], slots: list[int]) -> list[int]:
    """The first slot of every element of the variables, in order."""
    out = []
    for var, first in zip(variables, slots, strict=True):
        width = var.fmi_type.width
        out += [first + i * width for i in range(var.size)]
    return out


def reader(
    slave: Slave, vtype: str, names: list[str], slots: list[int], bus: ctypes.Array, objects: ObjectTable
) -> tuple[Callable[[], int], tuple]:
    """(f, ()) of a typed get: the slave's getter, then every element encoded into the bus."""
    variables = [slave.variables[n] for n in names]
    elements = _elements(variables, slots)
    buf = slave.buffer(vtype, len(elements))
    f, args = slave.typed_getter(vtype, names, buf)
    encode = _encode(vtype, objects)

    def get() -> int:
        status = f(*args)
        if status <= LAST_SUCCESS:
            for i, s in enumerate(elements):
                encode(bus, s, buf[i])
        return status

    return get, ()


def writer(
    slave: Slave, vtype: str, names: list[str], slots: list[int], bus: ctypes.Array, objects: ObjectTable
) -> tuple[Callable[[], int], tuple]:
    """(f, ()) of a typed set: every element decoded from the bus, then the slave's setter."""
    variables = [slave.variables[n] for n in names]
    elements = _elements(variables, slots)
    buf = slave.buffer(vtype, len(elements))
    f, args = slave.typed_setter(vtype, names, buf)
    decode = _decode(vtype, objects)

    def put() -> int:
        for i, s in enumerate(elements):
            buf[i] = decode(bus, s)
        return f(*args)

    return put, ()


def decode(vtype: str, block: np.ndarray, objects: ObjectTable | None) -> list:
    """The element columns of a recorded block (rows x (elements * width) bus slots) as lists of
    JSON-ready values per element: floats (written with repr), exact ints, and the JSON text
    of booleans, strings and base64 binary."""
    t = TYPES[vtype]
    n = block.shape[1] // t.width
    cols = [block[:, i * t.width : (i + 1) * t.width] for i in range(n)]
    if t.kind == "float":
        return [c[:, 0].tolist() for c in cols]
    if t.width == 3:
        dtype = np.int64 if t.lo < 0 else np.uint64
        return [((c[:, 1].astype(dtype) << dtype(32)) | c[:, 2].astype(dtype)).tolist() for c in cols]
    if t.kind == "int":
        return [c[:, 0].astype(np.int64).tolist() for c in cols]
    if t.kind == "bool":
        return [np.where(c[:, 0] != 0.0, "true", "false").tolist() for c in cols]
    text = (objects or ObjectTable()).json(t.kind)
    return [[text[i] for i in c[:, 0].astype(np.int64).tolist()] for c in cols]
