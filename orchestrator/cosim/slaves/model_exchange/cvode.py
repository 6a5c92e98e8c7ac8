"""CVODE (SUNDIALS 7, the build fmpy ships in ``fmpy.sundials``) on the states of an ME FMU.

Variable-order BDF with a dense Newton solver (difference-quotient Jacobian), the method fmpy's
``simulate_fmu`` uses for Model Exchange: it is stiff-safe, controls the local error
(relative ``tolerance``, absolute ``tolerance * nominal`` per state) and locates zero crossings
of the event indicators itself (``CVodeRootInit``). The library's functions are bound here on
private handles with ``c_void_p`` arguments, so the right-hand side and root callbacks hand the
N_Vector data pointers straight to the FMU's C functions (one Python call per evaluation).
"""

from __future__ import annotations

import ctypes
from ctypes import CFUNCTYPE, POINTER, byref, c_char_p, c_double, c_int, c_int64, c_long, c_void_p

from orchestrator.cosim.slaves.model_exchange.calls import MeCalls
from orchestrator.cosim.status import LAST_SUCCESS, FmiStatus

CV_BDF, CV_NORMAL, CV_ROOT_RETURN = 2, 1, 2
#: internal steps CVODE may take to reach one communication point before it gives up
MAX_STEPS = 100_000

_RhsFn = CFUNCTYPE(c_int, c_double, c_void_p, c_void_p, c_void_p)
_RootFn = CFUNCTYPE(c_int, c_double, c_void_p, c_void_p, c_void_p)
_ErrFn = CFUNCTYPE(None, c_int, c_char_p, c_char_p, c_char_p, c_int, c_void_p, c_void_p)


def _bind():
    from fmpy.sundials import libraries  # loads the shared libraries (and checks SUNDIALS 7)

    def lib(cdll):
        return ctypes.CDLL(cdll._name, handle=cdll._handle)

    core, nv = lib(libraries.sundials_core), lib(libraries.sundials_nvecserial)
    mat, ls, cv = (
        lib(libraries.sundials_sunmatrixdense),
        lib(libraries.sundials_sunlinsoldense),
        lib(libraries.sundials_cvode),
    )
    v, i = c_void_p, c_int
    table = {  # name: (library, restype, argtypes)
        "SUNContext_Create": (core, i, [i, POINTER(v)]),
        "SUNContext_Free": (core, i, [POINTER(v)]),
        "SUNContext_ClearErrHandlers": (core, i, [v]),
        "SUNContext_PushErrHandler": (core, i, [v, _ErrFn, v]),
        "N_VNew_Serial": (nv, v, [c_int64, v]),
        "N_VGetArrayPointer": (core, v, [v]),
        "N_VDestroy": (core, None, [v]),
        "SUNDenseMatrix": (mat, v, [c_int64, c_int64, v]),
        "SUNMatDestroy": (core, None, [v]),
        "SUNLinSol_Dense": (ls, v, [v, v, v]),
        "SUNLinSolFree": (core, i, [v]),
        "CVodeCreate": (cv, v, [i, v]),
        "CVodeInit": (cv, i, [v, _RhsFn, c_double, v]),
        "CVodeReInit": (cv, i, [v, c_double, v]),
        "CVodeSVtolerances": (cv, i, [v, c_double, v]),
        "CVodeRootInit": (cv, i, [v, i, _RootFn]),
        "CVodeSetLinearSolver": (cv, i, [v, v, v]),
        "CVodeSetMaxNumSteps": (cv, i, [v, c_long]),
        "CVodeSetNoInactiveRootWarn": (cv, i, [v]),
        "CVodeSetStopTime": (cv, i, [v, c_double]),
        "CVode": (cv, i, [v, c_double, v, POINTER(c_double), i]),
        "CVodeGetRootInfo": (cv, i, [v, POINTER(i)]),
        "CVodeGetNumSteps": (cv, i, [v, POINTER(c_long)]),
        "CVodeGetNumRhsEvals": (cv, i, [v, POINTER(c_long)]),
        "CVodeGetReturnFlagName": (cv, c_char_p, [c_long]),
        "CVodeFree": (cv, None, [POINTER(v)]),
    }
    out = {}
    for name, (library, restype, argtypes) in table.items():
        f = getattr(library, name)
        f.restype, f.argtypes = restype, argtypes
        out[name] = f
    return out


_SUN: dict = {}


def sundials() -> dict:
    """The SUNDIALS functions used here, bound on first use."""
    if not _SUN:
        _SUN.update(_bind())
    return _SUN


class IntegratorError(Exception):
    """CVODE failed (``fmu_status`` None) or an FMU call inside a callback did (its status)."""

    def __init__(self, message: str, fmu_status: int | None = None) -> None:
        super().__init__(message)
        self.fmu_status = fmu_status


class Cvode:
    """CVODE on ``nx`` states and ``nz`` event indicators of an FMU in continuous-time mode.

    ``advance(tout)`` integrates to ``tout`` (never beyond: it is also CVODE's stop time) or to
    the first zero crossing before it, and leaves the FMU at the time and states reached.
    ``restart(t)`` takes the FMU's states as new initial values (after an event or an input
    change). Without states (``nx == 0``) one dummy state keeps the root finding on the
    indicators, as in fmpy.
    """

    def __init__(self, calls: MeCalls, nx: int, nz: int, t0: float, tolerance: float) -> None:
        self.sun = s = sundials()
        self.calls, self.nx, self.nz, self.n = calls, nx, nz, max(nx, 1)
        self.tolerance = tolerance
        self.failure: IntegratorError | None = None  # an FMU call that failed inside a callback
        self.cvode_messages: list[str] = []
        self.ctx = c_void_p()
        self.mem = c_void_p()
        self.x = self.atol = self.A = self.LS = None
        self._check("SUNContext_Create", s["SUNContext_Create"](0, byref(self.ctx)))
        s["SUNContext_ClearErrHandlers"](self.ctx)  # no printing to stderr: the messages are kept
        self._err = _ErrFn(self._error)
        s["SUNContext_PushErrHandler"](self.ctx, self._err, None)
        self.x, self.atol = s["N_VNew_Serial"](self.n, self.ctx), s["N_VNew_Serial"](self.n, self.ctx)
        self.px = s["N_VGetArrayPointer"](self.x)
        self.xa = (c_double * self.n).from_address(self.px)
        self.atol_a = (c_double * self.n).from_address(s["N_VGetArrayPointer"](self.atol))
        self.z = (c_double * max(nz, 1))()
        self.roots = (c_int * max(nz, 1))()
        self.tret = c_double()
        self.mem = c_void_p(s["CVodeCreate"](CV_BDF, self.ctx))
        self._f, self._g = _RhsFn(self._rhs), _RootFn(self._root)
        self._load(nominals=True)
        self._check("CVodeInit", s["CVodeInit"](self.mem, self._f, t0, self.x))
        self._check("CVodeSVtolerances", s["CVodeSVtolerances"](self.mem, tolerance, self.atol))
        if nz:
            self._check("CVodeRootInit", s["CVodeRootInit"](self.mem, nz, self._g))
            s["CVodeSetNoInactiveRootWarn"](self.mem)
        self.A = s["SUNDenseMatrix"](self.n, self.n, self.ctx)
        self.LS = s["SUNLinSol_Dense"](self.x, self.A, self.ctx)
        self._check("CVodeSetLinearSolver", s["CVodeSetLinearSolver"](self.mem, self.LS, self.A))
        self._check("CVodeSetMaxNumSteps", s["CVodeSetMaxNumSteps"](self.mem, MAX_STEPS))

    # -- callbacks (called by CVODE; exceptions must not escape) -------------------------

    def _fmu_failed(self, what: str, status: int, t: float) -> int:
        self.failure = IntegratorError(f"{what} failed at t={t:.9g} s", status)
        return 1 if status == FmiStatus.DISCARD else -1  # discard: CVODE retries with a smaller step

    def _rhs(self, t: float, y: int, ydot: int, _: int) -> int:
        c = self.calls
        status = c.set_time(t)
        if status > LAST_SUCCESS:
            return self._fmu_failed("setTime", status, t)
        if not self.nx:
            (c_double * 1).from_address(self.sun["N_VGetArrayPointer"](ydot))[0] = 0.0
            return 0
        data = self.sun["N_VGetArrayPointer"]
        status = c.set_states(data(y), self.nx)
        if status > LAST_SUCCESS:
            return self._fmu_failed("setContinuousStates", status, t)
        status = c.derivatives(data(ydot), self.nx)
        return self._fmu_failed("getDerivatives", status, t) if status > LAST_SUCCESS else 0

    def _root(self, t: float, y: int, gout: int, _: int) -> int:
        c = self.calls
        status = c.set_time(t)
        if status <= LAST_SUCCESS and self.nx:
            status = c.set_states(self.sun["N_VGetArrayPointer"](y), self.nx)
        if status <= LAST_SUCCESS:
            status = c.indicators(gout, self.nz)
        return self._fmu_failed("getEventIndicators", status, t) if status > LAST_SUCCESS else 0

    def _error(self, line, func, file, msg, code, user_data, ctx) -> None:
        self.cvode_messages.append(f"CVODE {(func or b'').decode()}: {(msg or b'').decode(errors='replace')}")

    # -- integration ---------------------------------------------------------------------

    def _check(self, what: str, flag: int) -> None:
        if flag < 0:
            if self.failure is not None:
                failure, self.failure = self.failure, None
                raise failure
            name = self.sun["CVodeGetReturnFlagName"](flag)
            detail = self.cvode_messages[-1] if self.cvode_messages else (name or b"").decode()
            raise IntegratorError(f"{what} failed (flag {flag}): {detail}")

    def _load(self, nominals: bool) -> None:
        """Initial values (and, if asked, the absolute tolerances) from the FMU."""
        if not self.nx:
            self.xa[0] = 0.0
            self.atol_a[0] = 1.0
            return
        status = self.calls.get_states(self.px, self.nx)
        if status > LAST_SUCCESS:
            raise IntegratorError("getContinuousStates failed", status)
        if nominals:
            status = self.calls.nominals(ctypes.addressof(self.atol_a), self.nx)
            if status > LAST_SUCCESS:
                raise IntegratorError("getNominalsOfContinuousStates failed", status)
            for k in range(self.nx):
                self.atol_a[k] = self.tolerance * abs(self.atol_a[k] or 1.0)

    def restart(self, t: float, nominals: bool = False) -> None:
        """Start again at ``t`` from the FMU's current states (after an event or an input change)."""
        self._load(nominals)
        self._check("CVodeReInit", self.sun["CVodeReInit"](self.mem, t, self.x))
        if nominals:
            self._check("CVodeSVtolerances", self.sun["CVodeSVtolerances"](self.mem, self.tolerance, self.atol))

    def advance(self, tout: float) -> tuple[bool, float]:
        """Integrate to ``tout`` or the first zero crossing before it: (state event, time reached);
        the FMU is left at that time and state."""
        s = self.sun
        self._check("CVodeSetStopTime", s["CVodeSetStopTime"](self.mem, tout))
        self.failure = None
        flag = s["CVode"](self.mem, tout, self.x, byref(self.tret), CV_NORMAL)
        self._check("CVode", flag)
        t = self.tret.value
        status = self.calls.set_time(t)
        if status <= LAST_SUCCESS and self.nx:
            status = self.calls.set_states(self.px, self.nx)
        if status > LAST_SUCCESS:
            raise IntegratorError(f"setting the states at t={t:.9g} s failed", status)
        return flag == CV_ROOT_RETURN, t

    def indicator_signs(self) -> list[bool] | None:
        """z > 0 for each event indicator at the FMU's current time and state (None: the call failed)."""
        if self.calls.indicators(ctypes.addressof(self.z), self.nz) > LAST_SUCCESS:
            return None
        return [self.z[k] > 0.0 for k in range(self.nz)]

    def stats(self) -> dict[str, int]:
        """CVODE's counters: internal steps and right-hand side evaluations."""
        steps, rhs = c_long(), c_long()
        self.sun["CVodeGetNumSteps"](self.mem, byref(steps))
        self.sun["CVodeGetNumRhsEvals"](self.mem, byref(rhs))
        return {"steps": steps.value, "rhs_evaluations": rhs.value}

    def free(self) -> None:
        """Release CVODE and its vectors; safe to call twice."""
        s = self.sun
        if self.mem:
            s["CVodeFree"](byref(self.mem))
            self.mem = c_void_p()
        for name, attr in (
            ("SUNLinSolFree", "LS"),
            ("SUNMatDestroy", "A"),
            ("N_VDestroy", "x"),
            ("N_VDestroy", "atol"),
        ):
            if getattr(self, attr):
                s[name](getattr(self, attr))
                setattr(self, attr, None)
        if self.ctx:
            s["SUNContext_Free"](byref(self.ctx))
            self.ctx = c_void_p()
