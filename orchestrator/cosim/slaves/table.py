"""An input table (``cosim.tables``) as a slave: no inputs, one output per column, no direct
feedthrough.

The values at every communication point of the run, t_k = start + k·step in integer
nanoseconds, are sampled once at construction (vectorised); the slave counts its steps, and a
get copies row k: the Float64 columns by one ``memmove`` into the bus, the others as Python
values into the typed call's buffer.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from orchestrator.cosim.fmi.variables import VarInfo
from orchestrator.cosim.slaves.base import Slave, SlaveError
from orchestrator.cosim.slaves.values import Buffer
from orchestrator.cosim.status import FmiStatus
from orchestrator.cosim.tables.table import Table, read_table

MODEL = "Table"


class TableSlave(Slave):
    """A table sampled on the run's communication points (``start_ns + k * step_ns``, k = 0..n_steps);
    ``path`` a file to read, or a ``Table`` already made (a calibration's measured inputs)."""

    kind = "table"
    interface = "table"

    def __init__(
        self,
        name: str,
        path: Path | Table,
        where: str,
        *,
        start_ns: int,
        step_ns: int,
        n_steps: int,
        topic: str | None = None,
        interpolation: str = "linear",
        types: dict[str, str] | None = None,
    ) -> None:
        super().__init__(name)
        self.table = path if isinstance(path, Table) else read_table(path, topic, types, where)
        path = self.table.path
        self.table.check_covers(start_ns, start_ns + n_steps * step_ns, where)
        self.interpolation = interpolation
        self.notes = list(self.table.notes)
        self.model, self.path, self.token = MODEL, str(path), f"sha256:{self.table.sha256}"
        grid = start_ns + step_ns * np.arange(n_steps + 1, dtype=np.int64)
        self.samples = self.table.sample(grid, interpolation)
        self.n_steps, self.k = n_steps, 0
        self._keep: list[np.ndarray] = []  # the blocks the getters copy from
        source = f"{self.table.topic}.{{}}" if self.table.topic else "column {}"
        for vr, col in enumerate(self.table.columns.values(), start=1):
            moving = col.interpolable and interpolation == "linear"
            what = f"{col.description or source.format(repr(col.name))} of {Path(path).name}"
            self.variables[col.name] = VarInfo(
                col.name,
                vr,
                "output",
                col.type,
                col.unit,
                f"{what} ({'linear' if moving else 'held'})",
                [],
                "continuous" if moving else "discrete",
            )

    def describe(self) -> dict[str, str]:
        topic = {"topic": self.table.topic} if self.table.topic else {}
        return {**super().describe(), "interpolation": self.interpolation, **topic}

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        if parameters:
            raise ValueError(f"a table has no parameters (got {', '.join(parameters)})")
        self.k = 0

    def state_refusal(self, serialize: bool = True) -> str:
        return ""

    def snapshot(self) -> int:
        """Its position: the step count, the row its gets copy (the table itself is the file's)."""
        return self.k

    def restore(self, snapshot: int) -> None:
        self.k = snapshot

    def serialize(self, snapshot: int) -> bytes:
        return int(snapshot).to_bytes(8, "little")

    def deserialize(self, data: bytes) -> int:
        k = int.from_bytes(data, "little") if len(data) == 8 else -1
        if not 0 <= k <= self.n_steps:
            raise SlaveError(f"instance '{self.name}': position {k} is outside the {self.n_steps} steps of this run")
        return k

    def reset(self) -> None:
        self.k = 0
        self._keep.clear()
        self._forget()

    def getter(self, names, out):
        block = np.ascontiguousarray(np.column_stack([self.samples[n] for n in names]), dtype=np.float64)
        self._keep.append(block)
        dst, src, width = ctypes.addressof(out), block.ctypes.data, block.strides[0]
        memmove = ctypes.memmove

        def get() -> int:
            memmove(dst, src + self.k * width, width)
            return FmiStatus.OK

        return get, ()

    def buffer(self, vtype: str, n: int) -> Buffer:
        return Buffer(None, n)

    def typed_getter(self, vtype, names, buf):
        rows = list(zip(*(self.samples[n].tolist() for n in names), strict=True))
        array = buf.array

        def get() -> int:
            array[:] = rows[self.k]
            return FmiStatus.OK

        return get, ()

    def _refuse(self) -> int:
        self.messages.append(f"{self.name}: a table has no inputs")
        return FmiStatus.ERROR

    def setter(self, names, values):
        return self._refuse, ()

    def typed_setter(self, vtype, names, buf):
        return self._refuse, ()

    def stepper(self, t, h):
        def step() -> int:
            if self.k >= self.n_steps:
                self.messages.append(f"{self.name}: a step beyond the {self.n_steps} steps the table was sampled for")
                return FmiStatus.ERROR
            self.k += 1
            return FmiStatus.OK

        return step, ()
