"""The stepping kernel (``native/kernel.c``): the execution loop's per-step work in C.

``prepare(execution)`` hands the kernel an algorithm's plan when it can run it (``why_not``:
FMI co-simulation FMUs and input tables exchanging Float64, no pacing or run controls): the very
C functions and arguments the Python loop calls, the transfers with their noise draws, the
call-marker and time cells and the batch buffer; nothing is loaded again; a scenario's
``threads`` steps each point's FMUs on that many threads (``Plan.pool``). Otherwise the run takes
the Python loop; both give the same bits (tests/cosim/test_kernel.py). Without the library
(``frictwin build``), or with ``FRICTWIN_KERNEL=0``, every run takes the Python loop.
"""

from __future__ import annotations

import ctypes
import os
from functools import cache

from orchestrator.cosim.run.algorithm import Exchange
from orchestrator.cosim.run.system import FLOAT64
from orchestrator.cosim.slaves.fmi1 import Fmi1Slave
from orchestrator.cosim.slaves.fmi2 import Fmi2Slave
from orchestrator.cosim.slaves.fmi3 import Fmi3Slave
from orchestrator.cosim.slaves.table import TableSlave
from orchestrator.native import KERNEL_LIBRARY, load

ENABLED = [os.environ.get("FRICTWIN_KERNEL", "1") not in ("0", "off", "no")]
_VERSION = 5  # frictwin_kernel_version() of the sources this module speaks to
BUDGET_NS = 20_000_000  # wall time per kernel call: Python checks its signals between calls
SPIN = 2_000  # pause iterations a stepping thread spins at the point's barrier before it sleeps

# what frictwin_kernel_run returned for (kernel.c)
PAUSE, BEFORE, AFTER, STEP, FLAG, NONFINITE = range(6)

_p, _i32, _i64, _size = ctypes.c_void_p, ctypes.c_int32, ctypes.c_int64, ctypes.c_size_t


class _Action(ctypes.Structure):
    _fields_ = [
        ("fn", _p),
        ("instance", _p),
        ("vrs", _p),
        ("nvr", _size),
        ("values", _p),
        ("nvalues", _size),
        ("fmi3", _i32),
        ("is_set", _i32),
        ("label", _i64),
        ("plain0", _i64),
        ("plain_n", _i64),
        ("special0", _i64),
        ("special_n", _i64),
        ("table", _p),
        ("width", _i64),
        ("every", _i64),
    ]


class _Transfer(ctypes.Structure):
    _fields_ = [
        ("source", _i64),
        ("target", _i64),
        ("factor", ctypes.c_double),
        ("offset", ctypes.c_double),
        ("quantum", ctypes.c_double),
        ("noise", _p),
    ]


class _Step(ctypes.Structure):
    _fields_ = [
        ("fn", _p),
        ("instance", _p),
        ("fmi3", _i32),
        ("no_set_prior", _i32),
        ("label", _i64),
        ("event", _p),
        ("terminate", _p),
        ("early", _p),
        ("last", _p),
        ("h", ctypes.c_double),
        ("every", _i64),
    ]


class Run(ctypes.Structure):
    """One run as the kernel sees it (``run`` in kernel.c); ``k``, ``row``, ``index`` and
    ``status`` say where it returned."""

    _fields_ = [
        ("bus", _p),
        ("bus_len", _i64),
        ("before", _p),
        ("after", _p),
        ("n_before", _i64),
        ("n_after", _i64),
        ("plain", _p),
        ("special", _p),
        ("steps", _p),
        ("n_steps", _i64),
        ("marker", _p),
        ("marker_width", _i64),
        ("t_cell", _p),
        ("h", ctypes.c_double),
        ("start_ns", _i64),
        ("step_ns", _i64),
        ("last_k", _i64),
        ("buf", _p),
        ("times", _p),
        ("rows", _i64),
        ("budget_ns", _i64),
        ("rest_label", _i64),
        ("k", _i64),
        ("row", _i64),
        ("index", _i64),
        ("status", _i64),
        ("pool", _p),
        ("statuses", _p),
    ]


@cache
def library() -> ctypes.CDLL | None:
    """The loaded kernel, or None when it is not built (or cannot be loaded)."""
    lib = load(KERNEL_LIBRARY, _VERSION)
    if lib is None:
        return None
    lib.frictwin_kernel_run.argtypes = [ctypes.POINTER(Run), ctypes.c_int]
    lib.frictwin_kernel_run.restype = ctypes.c_int
    lib.frictwin_kernel_worker.argtypes = [ctypes.POINTER(Run)]
    lib.frictwin_kernel_worker.restype = _p
    lib.frictwin_kernel_start.argtypes = [_p, ctypes.c_int]
    lib.frictwin_kernel_wait.argtypes = [_p]
    lib.frictwin_kernel_wait.restype = ctypes.c_int
    lib.frictwin_kernel_free.argtypes = [_p]
    lib.frictwin_kernel_chain.argtypes = [ctypes.c_int]
    lib.frictwin_kernel_hold.argtypes = [ctypes.c_int]
    lib.frictwin_kernel_pool.argtypes = [ctypes.POINTER(Run), ctypes.c_int, ctypes.c_int64]
    lib.frictwin_kernel_pool.restype = ctypes.c_int
    lib.frictwin_kernel_pool_free.argtypes = [ctypes.POINTER(Run)]
    return lib


class Plan:
    """A run bound for the kernel; ``call(from_step)`` runs it on from ``run.k``. With a worker
    (``thread()``), ``start(from_step)`` runs it on the worker's thread and ``wait()`` returns
    what ``call`` would have; ``close()`` ends the thread. ``keep``: the arrays the run points
    into; ``tables``: (slave, its index among the steps) of the input tables. ``pool(n, a)``
    steps each point on n threads, ``threads`` of them (1: none)."""

    def __init__(self, run: Run, keep: tuple, tables: tuple = ()) -> None:
        self.run, self.keep, self.tables = run, keep, tables
        self.worker: int | None = None
        self.threads, self._algorithm = 1, None

    def pool(self, n: int, algorithm) -> int:
        """Step on up to ``n`` threads (at most one per FMU step); a failing step's algorithm
        then finds every step's status in ``algorithm.stepped`` (``Algorithm._failed``)."""
        r = self.run
        n = min(n, r.n_steps - len(self.tables))
        if n < 2:
            return 1
        statuses = (_i64 * r.n_steps)()
        r.statuses = ctypes.addressof(statuses)
        spin = SPIN if n <= (os.cpu_count() or 1) else 0  # more threads than CPUs: spinning takes their time
        self.threads = library().frictwin_kernel_pool(ctypes.byref(r), n, spin)
        if self.threads > 1:
            self.keep += (statuses,)
            self._algorithm, algorithm.stepped = algorithm, statuses
        else:
            r.statuses = None
        return self.threads

    def sync(self, code: int) -> None:
        """Set each table's step count where the kernel returned (``code``): k after point k's
        exchange; k + 1 once it has stepped from k (a failing step: the tables before it)."""
        r = self.run
        for slave, i in self.tables:
            stepped = code in (AFTER, FLAG) or (code == STEP and (i < r.index or self.threads > 1))
            slave.k = r.k + 1 if stepped else r.k

    def call(self, from_step: bool) -> int:
        return library().frictwin_kernel_run(ctypes.byref(self.run), int(from_step))

    def thread(self) -> bool:
        """Start a worker thread (False when none can be started)."""
        self.worker = library().frictwin_kernel_worker(ctypes.byref(self.run))
        return bool(self.worker)

    def start(self, from_step: bool) -> None:
        library().frictwin_kernel_start(self.worker, int(from_step))

    def wait(self) -> int:
        return library().frictwin_kernel_wait(self.worker)

    def close(self) -> None:
        """Wait for a started batch and end the worker's and the pool's threads."""
        if self.worker:
            library().frictwin_kernel_free(self.worker)
        self.worker = None
        if self.threads > 1:
            library().frictwin_kernel_pool_free(ctypes.byref(self.run))
            self._algorithm.stepped, self.threads = None, 1


def why_not(algorithm) -> str:
    """Why the kernel cannot run this algorithm ('' when it can)."""
    if not ENABLED[0]:
        return "disabled (FRICTWIN_KERNEL=0)"
    if library() is None:
        return "not built (frictwin build)"
    if algorithm.before is not algorithm.plain_before:
        return "realtime pacing or run controls" if algorithm.loop is None else "an algebraic loop, solved by iteration"
    for slave in algorithm.system.slaves.values():
        if type(slave) not in (Fmi1Slave, Fmi2Slave, Fmi3Slave, TableSlave):
            what = f"is no FMI co-simulation FMU ({slave.kind or 'Python'}, {slave.interface})"
            what = "runs in its own process (isolated)" if getattr(slave, "isolated", False) else what
            return f"instance '{slave.name}' {what}"
    for x in algorithm.actions:
        action = x.action
        if action.type != FLOAT64:
            return f"instance '{action.slave.name}' exchanges {action.type} values"
        if isinstance(action.slave, TableSlave):
            if _table_get(x.f) is None:
                return f"instance '{action.slave.name}': a table getter of another kind"
        elif x.f is not (action.slave._set if x.is_set else action.slave._get):
            return f"instance '{action.slave.name}' has its own {action.kind} call"
    for f, args, slave, _, _, h in algorithm._steps:
        if isinstance(slave, TableSlave):
            if f.__qualname__ != "TableSlave.stepper.<locals>.step":
                return f"instance '{slave.name}': a table stepper of another kind"
        elif f is not slave._step or args[1] is not algorithm._t or args[2] is not h:
            return f"instance '{slave.name}' has its own stepper"
    return ""


def _table_get(f) -> dict | None:
    """The addresses a table's Float64 get copies between (``TableSlave.getter``): dst, src, width."""
    if getattr(f, "__qualname__", "") != "TableSlave.getter.<locals>.get":
        return None
    cells = dict(zip(f.__code__.co_freevars, (c.cell_contents for c in f.__closure__), strict=True))
    return cells if {"dst", "src", "width"} <= cells.keys() else None


def _actions(entries: list[Exchange], plain: list, special: list, keep: list) -> ctypes.Array:
    out = (_Action * max(1, len(entries)))()
    for a, x in zip(out, entries, strict=False):
        a.every = x.every
        if isinstance(x.action.slave, TableSlave):  # row k of its samples, copied into the bus
            cells = _table_get(x.f)
            a.fmi3, a.label, a.values, a.table, a.width = 2, x.label, cells["dst"], cells["src"], cells["width"]
            continue
        fmi3, args = x.action.slave.kind == "fmi3", x.args
        a.fn, a.instance, a.vrs = ctypes.cast(x.f, _p).value, args[0].value, ctypes.addressof(args[1])
        a.nvr, a.values = args[2].value, ctypes.addressof(args[3])
        a.nvalues, a.fmi3, a.is_set, a.label = args[4].value if fmi3 else 0, fmi3, x.is_set, x.label
        a.plain0, a.plain_n, a.special0, a.special_n = len(plain), len(x.plain), len(special), len(x.special)
        plain += x.plain
        for tr in x.special:
            c = tr.connection
            noise = None if tr.noise is None else tr.noise.ctypes.data
            if tr.noise is not None:
                keep.append(tr.noise)
            special.append((tr.source, tr.target, c.factor, c.offset, c.quantum, noise))
    return out


def _steps(algorithm) -> ctypes.Array:
    out = (_Step * len(algorithm._steps))()
    for s, step in zip(out, algorithm._steps, strict=True):
        args = step.args
        s.every, s.h = step.every, step.h.value
        if isinstance(step.slave, TableSlave):
            s.fmi3, s.label = 2, step.label
            continue
        s.fn, s.instance, s.label = ctypes.cast(step.f, _p).value, args[0].value, step.label
        s.fmi3, s.no_set_prior = step.slave.kind == "fmi3", int(args[3].value)
        if s.fmi3:  # the slave's own out-cells (byref), which stop_requested reads
            s.event, s.terminate, s.early, s.last = (ctypes.addressof(ref._obj) for ref in args[4:8])
    return out


def prepare(execution) -> Plan | None:
    """The execution's run bound for the kernel, or None when the Python loop must run it."""
    a = execution.algorithm
    if why_not(a):
        return None
    s, marker = a.scenario, a.marker
    marker.view  # noqa: B018 - fixes the cells (their width) before their address is taken
    keep: list = [a.bus, execution.buf, execution.times]
    plain: list[tuple[int, int]] = []
    special: list[tuple] = []
    before = _actions(a._before, plain, special, keep)
    after = _actions(a._after, plain, special, keep)
    plain_arr = (_i64 * max(2, 2 * len(plain)))(*[x for pair in plain for x in pair])
    special_arr = (_Transfer * max(1, len(special)))(*[_Transfer(*x) for x in special])
    steps = _steps(a)
    keep += [before, after, plain_arr, special_arr, steps, marker.cells]
    r = Run(
        bus=ctypes.addressof(a.bus),
        bus_len=len(a.bus_np),
        before=ctypes.addressof(before),
        after=ctypes.addressof(after),
        n_before=len(a._before),
        n_after=len(a._after),
        plain=ctypes.addressof(plain_arr),
        special=ctypes.addressof(special_arr),
        steps=ctypes.addressof(steps),
        n_steps=len(a._steps),
        marker=ctypes.addressof(marker.cells),
        marker_width=marker.width,
        t_cell=ctypes.addressof(a._t),
        h=a._h.value,
        start_ns=s.start_ns,
        step_ns=s.step_ns,
        last_k=s.n_steps,
        buf=execution.buf.ctypes.data,
        times=execution.times.ctypes.data,
        rows=execution.rows,
        budget_ns=BUDGET_NS,
        rest_label=-1,
    )
    tables = tuple((step.slave, i) for i, step in enumerate(a._steps) if isinstance(step.slave, TableSlave))
    plan = Plan(r, tuple(keep), tables=tables)
    if s.threads > 1:
        plan.pool(s.threads, a)
    return plan
