"""The Python implementation of a component: the same equations and the same integrators as
the FMU binaries (``runtime/fw_runtime.c``), operation for operation, with FMI semantics.

    from components import stepper
    plant = stepper("Pendulum", "plant")
    plant.set("u", 5.0); plant.initialize(); plant.do_step(0.0, 1e-3); plant.get("x2")
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cache

from components.core.codegen import Generated, generate
from components.core.declare import DEFAULT_TOLERANCE, Component, Variable
from components.core.fmi import (
    ALLOWED,
    INT32_MAX,
    INT32_MIN,
    TIME_TOLERANCE,
    Call,
    Mode,
    VariableKind,
    VariableType,
    settable_in,
)

MAX_SUBSTEPS = 1_000_000

# Dormand-Prince 5(4) tableau, as the C compiler folds the literal fractions in fw_runtime.c
C2, C3, C4, C5 = 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0
A21 = 1.0 / 5.0
A31, A32 = 3.0 / 40.0, 9.0 / 40.0
A41, A42, A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
A51, A52, A53, A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
A61, A62, A63, A64, A65 = (9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0)
B1, B3, B4, B5, B6 = 35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0
E1, E3, E4, E5, E6, E7 = (
    71.0 / 57600.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
)


class StepError(RuntimeError):
    """An FMI error status: the message is what the FMU would log. ``diverged`` is True when
    the FMU logs it under ``logDivergence``: a state or variable became non-finite, or the
    integrator failed."""

    def __init__(self, message: str, diverged: bool = False) -> None:
        super().__init__(message)
        self.diverged = diverged


@cache
def _compiled(component: Component) -> tuple[Generated, dict]:
    gen = generate(component)
    namespace: dict = {}
    exec(compile(gen.python_source(), f"<{component.name} equations>", "exec"), namespace)
    return gen, namespace


def _to_int32(x: float) -> int:
    """As the C runtime converts a value to an FMI integer (saturated, NaN to 0)."""
    if not x > INT32_MIN:
        return INT32_MIN if x == x else 0
    return int(x) if x < INT32_MAX else INT32_MAX


def _number(value: float, integer: bool) -> float | None:
    """A number as a float; None if it is none (or, for an integer, not a whole number)."""
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        return None
    return None if integer and (isinstance(value, bool) or not number.is_integer()) else number


# errors beyond which the clip to [0.2, 5] or the comparison with 1 decides 0.9 err^-0.2 (5.0051, 1.00017,
# 0.19883 there): it is not computed, so no result depends on pow's last bit (as in fw_integrators.c)
ERR_FAC_MAX, ERR_FAC_ONE, ERR_FAC_MIN = 1.88e-4, 0.59, 1900.0


def _next_proposal(err: float, hh: float, hp: float, last: bool) -> float:
    """The step size to try next after an accepted step of ``hh`` (``hp`` was proposed)."""
    if last and hh < hp and err <= ERR_FAC_ONE:
        return hp  # the factor is >= 1: hp kept
    fac = 5.0 if err <= ERR_FAC_MAX else min(5.0, max(0.2, 0.9 * math.pow(err, -0.2)))
    if not last or hh >= hp:
        return hh * fac
    if fac < 1.0:
        return min(hp, hh * fac)
    return hp


class Stepper:
    """One instance of a component, stepped like an FMI 2/3 co-simulation slave."""

    def __init__(self, component: Component, name: str = "instance") -> None:
        self.gen, ns = _compiled(component)
        self.component = component
        self.name = name
        self._start_values = ns["start_values"]
        self._initialize = ns["initialize"]
        self._derivatives = ns["derivatives"]
        self._outputs = ns["outputs"]
        self._update = ns["update"]
        self._texts = ns["texts"] if self.gen.strings else None
        self.vr = {v.name: v.vr for v in component.variables}
        kinds = [self.gen.kind(v) for v in component.variables]
        self._settable = [settable_in(kind) for kind in kinds]
        self._ranges = [v.bounds for v in component.variables]
        numeric = [v for v in component.variables if v.type.numeric]
        self._checked_inputs = [v.vr for v in numeric if kinds[v.vr].set_by_importer]
        self._checked_outputs = [v.vr for v in numeric if kinds[v.vr] in (VariableKind.OUTPUT, VariableKind.LOCAL)]
        self._states = [v.vr for v in self.gen.states]
        self._extrap = [v.vr for v in self.gen.extrapolated]
        lay = self.gen.layout
        self._slot_hprop, self._slot_tol = lay.hprop, lay.tolerance
        self._slot_have_prev, self._slot_t_prev, self._slot_extrap = lay.have_prev, lay.t_prev, lay.extrap
        self._slot_given, self._slot_pending = lay.init_given, lay.init_pending
        self._initial_inputs = {v.vr for v in self.gen.initial_inputs}
        self._vr_max_tol = self.gen.max_tolerance.vr if self.gen.max_tolerance else None
        self.reset()

    # -- life cycle --------------------------------------------------------------------

    def reset(self) -> None:
        self.v = [0.0] * self.gen.layout.n_values
        self._start_values(self.v)
        self.v[self._slot_tol] = DEFAULT_TOLERANCE
        self.mode = Mode.INSTANTIATED
        self.dirty = True

    def setup(self, start_time: float = 0.0, tolerance: float | None = None) -> None:
        if self.mode not in ALLOWED[Call.SETUP]:
            self._fail(f"setup: the experiment can only be set up after instantiation (t={start_time:g})")
        if tolerance is not None and tolerance > 0.0 and math.isfinite(tolerance):
            self.v[self._slot_tol] = tolerance
        self.v[0] = start_time

    def enter_initialization(self) -> None:
        if self.mode not in ALLOWED[Call.ENTER_INITIALIZATION]:
            self._fail(
                "enterInitializationMode: initialization mode can only be entered after "
                f"instantiation (t={self.v[0]:g})"
            )
        self.mode = Mode.INITIALIZATION

    def exit_initialization(self) -> None:
        if self.mode not in ALLOWED[Call.EXIT_INITIALIZATION]:
            self._fail(f"exitInitializationMode: not in initialization mode (t={self.v[0]:g})")
        self._check(self._checked_inputs, "exitInitializationMode")
        self._call(self._initialize, self.v, self.v[0])
        self.dirty = False
        self._check(self._checked_outputs, "exitInitializationMode", computed=True)
        # no input the initial values depend on was set: computed again from what the first step sees
        self.v[self._slot_pending] = 1.0 if self._initial_inputs and self.v[self._slot_given] == 0.0 else 0.0
        self.mode = Mode.STEP

    def initialize(self, start_time: float = 0.0, tolerance: float | None = None) -> None:
        """setup + enter + exit initialization, for direct use."""
        self.setup(start_time, tolerance)
        self.enter_initialization()
        self.exit_initialization()

    def terminate(self) -> None:
        self.mode = Mode.TERMINATED

    # -- values ------------------------------------------------------------------------

    def get_values(self, vrs: Sequence[int]) -> list[float | str]:
        """The values as held: numbers (Boolean 0.0/1.0), and str for String variables."""
        if self.dirty and self.mode in (Mode.STEP, Mode.INITIALIZATION):
            initial = self.mode == Mode.INITIALIZATION or self.v[self._slot_pending] != 0.0
            fn = self._initialize if initial else self._outputs
            self._call(fn, self.v, self.v[0])
            self.dirty = False
        if self._texts:
            self._texts(self.v)
        n = len(self.component.variables)
        for vr in vrs:
            if not 0 <= vr < n:
                raise StepError(f"get: {self.component.name} has no value reference {vr}")
        return [self.v[vr] for vr in vrs]

    def set_values(self, vrs: Sequence[int], values: Sequence[float | str]) -> None:
        """Set parameters and inputs: numbers, bool for Boolean, str for String. Refused (as the
        FMU refuses it): a value of another type or outside the variable's range."""
        n = len(self.component.variables)
        numbers = False
        for vr, value in zip(vrs, values, strict=False):
            if not 0 <= vr < n:
                raise StepError(f"set: {self.component.name} has no value reference {vr}")
            var = self.component.variables[vr]
            if self.mode not in self._settable[vr]:
                fixed = self.gen.kind(var) == VariableKind.FIXED
                why = "after initialization (it is a fixed parameter)" if fixed else "(it is not a parameter or input)"
                raise StepError(f"set: variable '{var.name}' (vr {vr}) cannot be set {why}")
            self.v[vr] = self._typed(var, value)
            numbers = numbers or var.type.numeric
            if vr in self._initial_inputs and self.mode in (Mode.INSTANTIATED, Mode.INITIALIZATION):
                self.v[self._slot_given] = 1.0
        if numbers:
            self.dirty = True

    def _typed(self, var: Variable, value: float | str) -> float | str:
        """The value as held for this variable's type; StepError for a wrong type or range."""
        if var.type is VariableType.STRING or isinstance(value, str):
            if var.type is VariableType.STRING and isinstance(value, str):
                return value
            number = None
        elif var.type is VariableType.BOOLEAN:
            number = 1.0 if value else 0.0
        else:
            number = _number(value, integer=var.integer)
        if number is None:
            raise StepError(f"set: variable '{var.name}' (vr {var.vr}) is of type {var.type}, got {value!r}")
        bounds = self._ranges[var.vr]
        if bounds and (number < bounds[0] or number > bounds[1]):
            kind = "input" if var.causality == "input" else "parameter"
            raise StepError(
                f"set: {kind} '{var.name}' = {number:.15g} is outside its range [{bounds[0]:.15g}, {bounds[1]:.15g}]"
            )
        return number

    def get(self, name: str) -> float | int | bool | str:
        """The value as an importer reads it: float, int (Integer, Enumeration), bool or str."""
        vr = self._vr(name)
        value = self.get_values([vr])[0]
        kind = self.component.variables[vr].type
        if kind is VariableType.BOOLEAN:
            return value != 0.0
        return _to_int32(value) if kind in (VariableType.INTEGER, VariableType.ENUMERATION) else value

    def set(self, name: str, value: float | str) -> None:
        self.set_values([self._vr(name)], [value])

    @property
    def time(self) -> float:
        return self.v[0]

    # -- stepping ----------------------------------------------------------------------

    def do_step(self, t: float, h: float) -> None:
        v = self.v
        name = self.component.name
        if self.mode not in ALLOWED[Call.DO_STEP]:
            self._fail(f"{name}: doStep called outside step mode (t={t:.9g})")
        if not (h > 0.0) or not math.isfinite(t + h):
            self._fail(f"{name}: doStep needs a finite time and a positive, finite step (t={t:.9g}, h={h:.9g})")
        if not abs(t - v[0]) <= min(TIME_TOLERANCE * max(1.0, abs(v[0])), 0.5 * h):
            self._fail(
                f"{name}: doStep from t={t:.17g}, but the time is {v[0]:.17g} (the end of the last step): "
                "stepping back or skipping ahead is refused"
            )
        v[0] = t
        self._check(self._checked_inputs, "doStep")
        if v[self._slot_pending] != 0.0:
            self._call(self._initialize, v, t)
            v[self._slot_pending] = 0.0
            self.dirty = False
        for i, vr in enumerate(self._extrap):
            slot = self._slot_extrap + 2 * i
            if v[self._slot_have_prev] != 0.0 and t > v[self._slot_t_prev]:
                v[slot + 1] = (v[vr] - v[slot]) / (t - v[self._slot_t_prev])
            else:
                v[slot + 1] = 0.0
        if self._states:
            x = [v[vr] for vr in self._states]
            if self.component.integrator == "euler":
                rc = self._call(self._euler, t, h, x)
            else:
                rc = self._call(self._dopri5, t, h, x)
            if rc != 0:
                self._fail(
                    f"{name}: the integrator failed (step size too small or too many "
                    f"sub-steps) in the step from t={t:.9g}",
                    diverged=True,
                )
            for i, vr in enumerate(self._states):
                if not math.isfinite(x[i]):
                    state = self.component.variables[vr].name
                    self._fail(f"doStep: state '{state}' became non-finite in the step from t={t:.9g}", diverged=True)
            for i, vr in enumerate(self._states):
                v[vr] = x[i]
        for i, vr in enumerate(self._extrap):
            v[self._slot_extrap + 2 * i] = v[vr]
        v[self._slot_t_prev] = t
        v[self._slot_have_prev] = 1.0
        self._call(self._update, v, t)
        v[0] = t + h
        self._call(self._outputs, v, t + h)
        self.dirty = False
        self._check(self._checked_outputs, "doStep", computed=True)

    def _euler(self, t0: float, h: float, x: list[float]) -> int:
        n = len(x)
        dx = [0.0] * n
        self._derivatives(self.v, t0, 0.0, x, dx)
        for i in range(n):
            x[i] = x[i] + h * dx[i]
        return 0

    def _dopri5(self, t0: float, H: float, x: list[float]) -> int:
        v, f = self.v, self._derivatives
        n = len(x)
        rn = range(n)
        tol = v[self._slot_tol] if self._vr_max_tol is None else min(v[self._slot_tol], v[self._vr_max_tol])
        hp = v[self._slot_hprop]
        s = 0.0
        count = 0
        if not (hp > 0.0):
            hp = H
        k1, k2, k3, k4, k5, k6, k7 = ([0.0] * n for _ in range(7))
        y = [0.0] * n
        y5 = [0.0] * n
        f(v, t0, 0.0, x, k1)
        while s < H:
            hh = hp
            err = 0.0
            last = False
            count += 1
            if count > MAX_SUBSTEPS:
                return 1
            if s + 1.01 * hh >= H:
                hh = H - s
                last = True
            for i in rn:
                y[i] = x[i] + hh * (A21 * k1[i])
            f(v, t0, s + C2 * hh, y, k2)
            for i in rn:
                y[i] = x[i] + hh * (A31 * k1[i] + A32 * k2[i])
            f(v, t0, s + C3 * hh, y, k3)
            for i in rn:
                y[i] = x[i] + hh * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i])
            f(v, t0, s + C4 * hh, y, k4)
            for i in rn:
                y[i] = x[i] + hh * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i])
            f(v, t0, s + C5 * hh, y, k5)
            for i in rn:
                y[i] = x[i] + hh * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i])
            f(v, t0, s + hh, y, k6)
            for i in rn:
                y5[i] = x[i] + hh * (B1 * k1[i] + B3 * k3[i] + B4 * k4[i] + B5 * k5[i] + B6 * k6[i])
            f(v, t0, s + hh, y5, k7)
            for i in rn:
                e = hh * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i])
                sc = tol + tol * max(abs(x[i]), abs(y5[i]))
                err += (e / sc) * (e / sc)
            err = math.sqrt(err / n)
            if err <= 1.0:
                hp = _next_proposal(err, hh, hp, last)
                s = H if last else s + hh
                x[:] = y5
                k1[:] = k7
            else:
                fac = max(0.2, 0.9 * math.pow(err, -0.2)) if err < ERR_FAC_MIN else 0.2  # NaN: 0.2
                hp = hh * fac
                if hp < 1e-14 * H:
                    return 2
        v[self._slot_hprop] = hp
        return 0

    # -- FMU state ---------------------------------------------------------------------

    def get_state(self) -> tuple:
        return (list(self.v), self.mode, self.dirty)

    def set_state(self, state: tuple) -> None:
        values, self.mode, self.dirty = state
        self.v = list(values)

    # -- helpers -----------------------------------------------------------------------

    def _vr(self, name: str) -> int:
        try:
            return self.vr[name]
        except KeyError:
            raise StepError(f"{self.component.name} has no variable {name!r}") from None

    def _fail(self, message: str, diverged: bool = False) -> None:
        self.mode = Mode.ERROR
        raise StepError(f"{self.name}: {message}", diverged)

    def _check(self, vrs: list[int], what: str, computed: bool = False) -> None:
        """Inputs and parameters (an importer's error) or computed variables (a divergence):
        finite; computed Integer variables whole numbers in their range."""
        for vr in vrs:
            value = self.v[vr]
            var = self.component.variables[vr]
            if math.isfinite(value):
                bounds = self._ranges[vr]
                if (
                    not computed
                    or var.type is not VariableType.INTEGER
                    or (value == math.floor(value) and bounds[0] <= value <= bounds[1])
                ):
                    continue
            kind = "input" if var.causality == "input" else "parameter" if var.causality == "parameter" else "variable"
            problem = "is not finite" if not math.isfinite(value) else "is not a 32-bit integer"
            self._fail(
                f"{what}: {kind} '{var.name}' {problem} ({value:g}) at t={self.v[0]:.9g}", diverged=kind == "variable"
            )

    def _call(self, fn, *args):
        """Python's math raises where C returns inf or nan: report it as C would."""
        try:
            return fn(*args)
        except (OverflowError, ValueError, ZeroDivisionError) as exc:
            self._fail(f"{self.component.name}: non-finite arithmetic ({exc}) at t={self.v[0]:.9g}", diverged=True)
