"""Model Exchange FMUs as co-simulation slaves: ``ModelExchangeSlave(name, path, md, tolerance)``.

The slave integrates an FMI 2.0 or 3.0 Model Exchange FMU from one communication point exactly to
the next with fmpy's CVODE (variable-order BDF: compiled, for stiff plants, locating the event
indicators' zero crossings itself), so the master steps it like a co-simulation FMU. Inputs are
piecewise constant: a changed input, like an event, restarts CVODE at order 1, so a plant whose
inputs change at every point wants a tighter tolerance. ``calls`` binds the ME functions,
``cvode`` the solver, ``events`` the event protocol; docs/cosimulation.md has the details.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable
from pathlib import Path

from orchestrator.cosim.fmi.model_description import major
from orchestrator.cosim.slaves.base import FmiState
from orchestrator.cosim.slaves.fmi2 import Fmi2Slave
from orchestrator.cosim.slaves.fmi3 import Fmi3Slave
from orchestrator.cosim.slaves.fmu import FmuSlave
from orchestrator.cosim.slaves.model_exchange.calls import MeCalls
from orchestrator.cosim.slaves.model_exchange.cvode import Cvode, IntegratorError
from orchestrator.cosim.slaves.model_exchange.events import CONTINUOUS, Failed, Integration
from orchestrator.cosim.status import FmiStatus
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError

DEFAULT_TOLERANCE = 1e-6
#: what the stepper returns once the FMU has asked to terminate
TERMINATED = FmiStatus.DISCARD


def _snapshot(values, n: int) -> Callable[[], object]:
    """A cheap, comparable copy of the first ``n`` elements of a setter's value buffer."""
    try:
        bytes(memoryview(values))
        return lambda: bytes(memoryview(values))
    except TypeError:  # a values.Buffer, a list
        return lambda: [values[i] for i in range(n)]


class ModelExchangeSlave(FmuSlave):
    """An FMI 2.0 or 3.0 Model Exchange FMU integrated between communication points. The
    tolerance (the scenario's, else the FMU's ``defaultExperiment``, else ``DEFAULT_TOLERANCE``)
    is CVODE's relative one, ``tolerance * nominal`` the absolute one per state, and the FMU is
    told it. An FMU asking to terminate stays at that time (``terminated_at``) and its stepper
    returns ``TERMINATED`` from then on; a CVODE failure is a divergence."""

    interface = "model-exchange"
    rebinds_after_reset = False  # its getters and setters serve an integrator that reset makes anew

    def state_refusal(self, serialize: bool = True) -> str:
        return (
            "a Model Exchange instance: CVODE's step history cannot be restored, so its continuation "
            "would not be exact (run it as co-simulation)"
        )

    def __new__(cls, name: str, path: Path, md, tolerance: float | None = None):
        if cls is ModelExchangeSlave:
            cls = Fmi2ModelExchangeSlave if major(md) == 2 else Fmi3ModelExchangeSlave
        return super().__new__(cls)

    def __init__(self, name: str, path: Path, md, tolerance: float | None = None) -> None:
        if md.modelExchange is None:
            raise UserError(f"{path} has no Model Exchange interface")
        default = md.defaultExperiment.tolerance if md.defaultExperiment else None
        value = float(tolerance if tolerance is not None else default or DEFAULT_TOLERANCE)
        if not (math.isfinite(value) and value > 0):
            raise UserError(f"instances.{name}.tolerance: expected a positive number, got {tolerance!r}")
        super().__init__(name, path, md, value)
        self.calls: MeCalls | None = None
        self.me: Integration | None = None  # from instantiate on
        self._discrete = {
            n
            for n, v in self.variables.items()
            if v.causality == "input"
            and (v.variability or ("continuous" if v.fmi_type.kind == "float" else "discrete")) != "continuous"
        }

    @property
    def terminated(self) -> bool:
        """The FMU asked to terminate; the stepper returns TERMINATED from then on."""
        return self.me is not None and self.me.terminated

    @property
    def terminated_at(self) -> float | None:
        return self.me.terminated_at if self.me is not None else None

    @property
    def events(self) -> dict[str, int]:
        """Events handled so far, by cause: time, state, step, input."""
        return self.me.events if self.me is not None else {}

    @property
    def integrator(self) -> Cvode | None:
        return self.me.integrator if self.me is not None else None

    def describe(self) -> dict[str, str]:
        return {**super().describe(), "tolerance": repr(self.tolerance)}

    # -- version-specific parts (subclasses) ---------------------------------------------

    def _sizes(self) -> tuple[int, int]:
        """(continuous states, event indicators) after initialisation."""
        raise NotImplementedError

    def _bind(self, version: int) -> None:
        """After fmiInstantiate: the ME calls and the event state."""
        self.calls = MeCalls(self.fmu, version)
        self.me = self._integration()

    def _integration(self) -> Integration:
        return Integration(
            self.calls,
            bool(self.md.modelExchange.needsCompletedIntegratorStep),
            f"instance '{self.name}' ({self.model})",
            self.messages.append,
        )

    # -- initialisation ------------------------------------------------------------------

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        self.me.t = start_time
        super().start(start_time, parameters)

    def exit_initialization(self) -> None:
        """Leave initialisation mode, run the initial event iteration, set up CVODE."""
        self._fmi(self.fmu.exitInitializationMode)
        self.state = FmiState.RUNNING
        try:
            self.me.initial_event(*self._sizes(), self.tolerance)
        except (Failed, IntegratorError) as exc:
            self.messages.append(f"model exchange initialisation: {exc}")
            raise

    # -- the per-step calls ----------------------------------------------------------------

    def setter(self, names: list[str], values) -> tuple[Callable, tuple]:
        """(f, ()): f() sets the Float64 ``names`` from ``values`` if they changed (see ``_inputs``)."""
        keep = self._continuous(names)
        part = None
        if keep is not None:
            buf = (ctypes.c_double * max(1, len(keep[1])))()
            part = (buf, *super().setter(keep[0], buf), keep[1])
        return self._inputs(names, values, super().setter(names, values), part)

    def typed_setter(self, vtype: str, names: list[str], buf) -> tuple[Callable, tuple]:
        """(f, ()): f() sets the ``vtype`` ``names`` from ``buf`` if they changed (see ``_inputs``)."""
        keep = self._continuous(names)
        part = None
        if keep is not None:
            sub = self.buffer(vtype, len(keep[1]))
            part = (sub, *super().typed_setter(vtype, keep[0], sub), keep[1])
        return self._inputs(names, buf, super().typed_setter(vtype, names, buf), part)

    def _elements(self, names: list[str]) -> list[range]:
        out, i = [], 0
        for n in names:
            size = self.variables[n].size
            out.append(range(i, i + size))
            i += size
        return out

    def _continuous(self, names: list[str]) -> tuple[list[str], list[int]] | None:
        """(names, element indices) of the continuous ones among mixed continuous and discrete names."""
        mixed = {n in self._discrete for n in names} == {True, False}
        if not mixed:
            return None
        ranges = self._elements(names)
        keep = [k for k, n in enumerate(names) if n not in self._discrete]
        return [names[k] for k in keep], [i for k in keep for i in ranges[k]]

    def _inputs(self, names: list[str], values, call: tuple, part: tuple | None) -> tuple[Callable, tuple]:
        """Inputs are piecewise constant: unchanged values cost no FMI call; in continuous-time mode
        changed discrete values are set in event mode (with event iteration), otherwise only the
        continuous ones are set (``part``: their buffer, call and element indices)."""
        f, args = call
        ranges = self._elements(names)
        n = sum(len(r) for r in ranges)
        discrete = [i for k, name in enumerate(names) if name in self._discrete for i in ranges[k]]
        snapshot, last, last_discrete = _snapshot(values, n), [None], [None]
        set_continuous = f, args
        if part is not None:
            buf, g, g_args, keep = part

            def copy_and_set() -> int:
                for j, i in enumerate(keep):
                    buf[j] = values[i]
                return g(*g_args)

            set_continuous = copy_and_set, ()

        def set_inputs() -> int:
            now = snapshot()
            if now == last[0] or self.terminated:
                return FmiStatus.OK
            last[0] = now
            held = [values[i] for i in discrete]  # a changed discrete input is an event
            changed, last_discrete[0] = held != last_discrete[0], held
            if self.me.mode != CONTINUOUS:  # initialisation mode
                return f(*args)
            if discrete and changed:
                return self._guard(self.me.set_inputs, f, args, True)
            return self._guard(self.me.set_inputs, *set_continuous, False)

        return set_inputs, ()

    def stepper(self, t, h) -> tuple[Callable, tuple]:
        """(f, (t, h)): f integrates from t.value to t.value + h.value (on the ns time base)."""
        return self._step, (t, h)

    def _step(self, t, h) -> int:
        if self.terminated:
            return TERMINATED
        t1 = (round(t.value * NS) + round(h.value * NS)) / NS
        eps = max(1e-9 * h.value, 4 * math.ulp(t1))  # times closer than this are the same instant
        return self._guard(self.me.advance, t1, eps)

    def _guard(self, fn: Callable[..., int], *args) -> int:
        """fn's status, or the status of what failed in it, with a message naming it."""
        logged = len(self.messages)
        try:
            return fn(*args)
        except Failed as exc:
            what, status = f"{exc} failed at t={self.me.t:.9g} s (status {exc.status})", exc.status
        except IntegratorError as exc:
            if exc.fmu_status is None:
                self.diverged = True  # CVODE could not integrate: a failing integrator
            what, status = f"model exchange: {exc}", FmiStatus.ERROR if exc.fmu_status is None else exc.fmu_status
        fmu = self.messages[logged:]
        self.messages.append(f"{what}: {fmu[-1]}" if fmu else what)
        return status

    def reset(self) -> None:
        """fmiReset, CVODE freed and the event state as after ``instantiate``."""
        if self.me is not None:
            self.me.free()
        super().reset()
        self.me = self._integration()

    def close(self) -> None:
        if self.me is not None:
            self.me.free()
        super().close()


class Fmi2ModelExchangeSlave(ModelExchangeSlave, Fmi2Slave):
    """FMI 2.0: ``FMU2Model``, instantiated and typed calls as ``Fmi2Slave``'s."""

    def instantiate(self) -> None:
        from fmpy.fmi2 import FMU2Model

        self._instantiate(FMU2Model, "model-exchange", self.md.modelExchange)
        self._bind(2)

    def _sizes(self) -> tuple[int, int]:
        return self.md.numberOfContinuousStates, self.md.numberOfEventIndicators


class Fmi3ModelExchangeSlave(ModelExchangeSlave, Fmi3Slave):
    """FMI 3.0: ``FMU3Model``, typed calls, arrays and configuration mode of ``Fmi3Slave``; the
    numbers of states and indicators asked from the instance (structural parameters change them)."""

    def instantiate(self) -> None:
        from fmpy.fmi3 import FMU3Model

        self._instantiate(FMU3Model, "model-exchange", self.md.modelExchange)
        self._bind(3)

    def _sizes(self) -> tuple[int, int]:
        return self.fmu.getNumberOfContinuousStates(), self.fmu.getNumberOfEventIndicators()
