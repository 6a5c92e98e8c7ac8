"""FMI 3.0 co-simulation FMUs (fmpy's ``FMU3Slave``), their C functions called directly.

An FMU with Clocks becomes a ``Fmi3ClockedSlave`` (``Fmi3Slave(...)`` picks it): instantiated
with event mode, stepped from tick to tick (``orchestrator.cosim.slaves.clocks``).
"""

from __future__ import annotations

import ctypes

from orchestrator.cosim.fmi.variables import TYPES
from orchestrator.cosim.slaves.base import FmiState, SlaveError
from orchestrator.cosim.slaves.clocks import ClockCallFailed, Clocked, aligned
from orchestrator.cosim.slaves.fmu import FmuSlave
from orchestrator.cosim.status import LAST_SUCCESS, FmiStatus
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError

_C = {
    "Float64": ctypes.c_double,
    "Float32": ctypes.c_float,
    "Int8": ctypes.c_int8,
    "UInt8": ctypes.c_uint8,
    "Int16": ctypes.c_int16,
    "UInt16": ctypes.c_uint16,
    "Int32": ctypes.c_int32,
    "UInt32": ctypes.c_uint32,
    "Int64": ctypes.c_int64,
    "UInt64": ctypes.c_uint64,
    "Boolean": ctypes.c_bool,
    "String": ctypes.c_char_p,
    "Binary": "binary",
    "Enumeration": ctypes.c_int64,
}


class Fmi3Slave(FmuSlave):
    """Every FMI 3.0 type with its own call (Enumeration through fmi3GetInt64/SetInt64); arrays
    flat, row-major; structural parameters set in configuration mode."""

    rebinds_after_reset = True  # the calls take the instance's pointer and arrays, which reset keeps

    PREFIX = "fmi3"
    CTYPES = _C
    FUNCTIONS = {t: ("Int64" if t == "Enumeration" else t) for t in TYPES}
    STATE = (
        "GetFMUState",
        "SetFMUState",
        "FreeFMUState",
        "SerializedFMUStateSize",
        "SerializeFMUState",
        "DeserializeFMUState",
    )

    def __new__(cls, *args, **kwargs):
        md = args[2] if len(args) > 2 else kwargs.get("md")
        if cls is Fmi3Slave and md is not None and any(v.type == "Clock" for v in md.modelVariables):
            cls = Fmi3ClockedSlave
        return super().__new__(cls)

    def instantiate(self) -> None:
        from fmpy.fmi3 import FMU3Slave

        self._instantiate(FMU3Slave, "co-simulation", self.md.coSimulation)
        self._step = self._function("fmi3DoStep")

    def _instantiate(self, cls, interface: str, element, **options) -> None:
        """Load the library, instantiate with a logger that reaches this slave (CS and ME)."""

        def log(env, status, category, message):
            self.log(category, message)

        fmu = self._load(cls, interface, element)
        fmu.instantiate(logMessage=log, **options)
        self.state = FmiState.INSTANTIATED
        self._raw()

    def configure(self, values: dict[str, object]) -> None:
        """The structural parameters among ``values``, set in configuration mode."""
        structural = {k: v for k, v in values.items() if self.variables[k].causality == "structuralParameter"}
        if structural:
            self._fmi(self.fmu.enterConfigurationMode)
            self.state = FmiState.CONFIGURING
            self.set_values(list(structural), list(structural.values()))
            self._fmi(self.fmu.exitConfigurationMode)
            self.state = FmiState.INSTANTIATED

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        if parameters:
            self.set_values(list(parameters), list(parameters.values()))
        self._fmi(self.fmu.enterInitializationMode, self.tolerance, start_time)
        self.state = FmiState.INITIALIZING

    def exit_initialization(self) -> None:
        self._fmi(self.fmu.exitInitializationMode)
        self.state = FmiState.RUNNING

    def _args(self, names: list[str], values: tuple, n_values: int) -> tuple:
        """(instance, vr, nvr, values..., nValues): nValues counts every element of arrays."""
        return (self._component, self._arrays(names), ctypes.c_size_t(len(names)), *values, ctypes.c_size_t(n_values))

    def getter(self, names, out):
        return self._get, self._args(names, (out,), sum(self.variables[n].size for n in names))

    def setter(self, names, values):
        n = sum(self.variables[name].size for name in names)
        return self._set, self._args(names, (values,), n)

    def stepper(self, t, h):
        # eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime
        self._flags = [ctypes.c_bool() for _ in range(3)] + [ctypes.c_double()]
        self.stop_flag, self._cells = self._flags[1], (t, h)
        flags = tuple(ctypes.byref(f) for f in self._flags)
        return self._step, (self._component, t, h, ctypes.c_bool(True), *flags)

    def stop_requested(self) -> float | None:
        """terminateSimulation after doStep: the FMU asks to stop, at the step's end (at
        lastSuccessfulTime if it returned early)."""
        if self.terminated:
            return self.terminated_at
        flags = getattr(self, "_flags", None)
        if flags is None or not flags[1].value:
            return None
        t, h = self._cells
        return flags[3].value if flags[2].value else t.value + h.value


class Fmi3ClockedSlave(Clocked, Fmi3Slave):
    """A co-simulation FMU with Clocks, instantiated with eventModeUsed: each step from t to
    t + h is cut at the ticks inside it (doStep to the tick, event mode there: the ticking input
    clocks set, their clocked inputs set and clocked outputs held, discrete states updated,
    intervals asked again, output clocks polled, step mode again); ticks on t + h wait for that
    point's exchange (``Clocked``); a doStep that returns eventHandlingNeeded gets its event mode
    at its end. Runs in the Python loop (the kernel steps plain FMUs only)."""

    def __init__(self, name: str, path, md, tolerance: float | None = None) -> None:
        super().__init__(name, path, md, tolerance)
        self._setup_clocks(path, md)
        self.variable_steps = bool(getattr(md.coSimulation, "canHandleVariableCommunicationStepSize", False))

    def instantiate(self) -> None:
        from fmpy.fmi3 import FMU3Slave

        self._instantiate(FMU3Slave, "co-simulation", self.md.coSimulation, eventModeUsed=True)
        self._step = self._function("fmi3DoStep")

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        self._reset_clocks()
        self.now_ns = round(start_time * NS)
        super().start(start_time, parameters)

    def exit_initialization(self) -> None:
        """Intervals and initial clocked values in initialisation mode, then event mode: the
        ticks at the start time wait for the first exchange."""
        try:
            self._plan_initial(self.now_ns)
            self._hold_initial()
        except ClockCallFailed as exc:
            raise SlaveError(f"{exc} failed in initialisation mode: {self.last_message()}") from None
        super().exit_initialization()  # eventModeUsed: now in event mode
        self.in_event_mode = True
        self.catch_up_due = True

    def _event(self, t_ns: int, ticks: bool = True) -> None:
        """One event at t_ns, the input clocks due then ticking (``ticks``); ends in step mode."""
        ticking = self._ticks_at(t_ns) if ticks else []
        if not self.in_event_mode:
            self._c("EnterEventMode")
            self.in_event_mode = True
        self.set_clocks(ticking)
        self.write_clocked(ticking)
        self.read_clocked(ticking)
        flags, next_time = [ctypes.c_bool() for _ in range(5)], ctypes.c_double()
        for _ in range(10_000):
            self.read_clocked(self.poll_clocks(t_ns))
            self._c("UpdateDiscreteStates", *(ctypes.byref(f) for f in flags), ctypes.byref(next_time))
            if flags[1].value:
                self._ask_to_stop(t_ns)
                return
            if not flags[0].value:
                break
        else:
            raise SlaveError(f"event iteration at t={t_ns / NS:.9g} s did not converge")
        self._replan(t_ns, ticking)
        self._c("EnterStepMode")
        self.in_event_mode = False

    def stepper(self, t, h):
        """(f, (t, h)): f steps from t.value to t.value + h.value through every tick between."""
        self._check_drivers(h.value)
        step_ns = round(h.value * NS)
        if not self.variable_steps:
            for c in self.schedule.clocks.values():
                if c.kind in ("constant", "fixed") and not aligned(c, step_ns):
                    raise UserError(
                        f"instances.{self.name}: clock {c.label()} ticks between communication points "
                        f"of the {h.value!r} s step, and the FMU cannot vary its communication step "
                        f"(canHandleVariableCommunicationStepSize is not true): choose a step that "
                        f"divides its interval and shift"
                    )
        self.stop_flag = self.terminated_flag
        return self._guarded(lambda: self._advance(t.value, h.value), "doStep"), ()

    def _advance(self, t: float, h: float) -> int:
        self._catch_up()
        if self.terminated_flag.value:
            return FmiStatus.OK
        start, end = round(t * NS), round(t * NS) + round(h * NS)
        self.h_ns = end - start
        cur, worst = start, FmiStatus.OK
        while True:
            tick = self.schedule.first()
            stop = tick if tick is not None and cur < tick < end else end
            if stop != end and not self.variable_steps:
                raise SlaveError(
                    f"a clock ticks at t={stop / NS:.9g} s inside the step from t={t:.9g} s, and the "
                    f"FMU cannot vary its communication step"
                )
            status, event, terminate = self._do_step(cur, stop)
            worst = max(worst, status)
            if status > LAST_SUCCESS:
                return status
            self.now_ns = cur = stop
            if terminate:
                self._ask_to_stop(stop)
                return worst
            if stop == end:
                if event:
                    self._event(end, ticks=False)
                self.catch_up_due = bool(self.schedule.due(end))
                return worst
            self._event(stop)
            if self.terminated_flag.value:
                return worst

    def _do_step(self, t0: int, t1: int) -> tuple[int, bool, bool]:
        flags, last = [ctypes.c_bool() for _ in range(3)], ctypes.c_double()
        status = self._step(
            self._component,
            ctypes.c_double(t0 / NS),
            ctypes.c_double((t1 - t0) / NS),
            ctypes.c_bool(True),
            *(ctypes.byref(f) for f in flags),
            ctypes.byref(last),
        )
        return status, flags[0].value, flags[1].value

    def stop_requested(self) -> float | None:
        return self.clock_terminated_at

    def reset(self) -> None:
        super().reset()
        self._reset_clocks()
        self.in_event_mode = False
