"""The model of a calibration, simulated open loop over the data's grid, again and again.

The FMU is loaded and instantiated once (``cosim.loading.open_fmu``); every evaluation resets
it (``fmi2Reset`` / ``fmi3Reset``), sets the parameters, initialises and steps through the
measured inputs with the slave's ctypes fast path: at each communication point t_k the outputs
are read, the inputs of sample k set and held over the step, as the master does (the same
t_k = k·step in integer nanoseconds), so a scenario of the calibrated model driven by the same
data (``report.twin_scenario``) reproduces the fitted simulation.
"""

from __future__ import annotations

import ctypes

import numpy as np

from orchestrator.calibration.definition import Calibration
from orchestrator.cosim.slaves import SlaveError
from orchestrator.cosim.slaves.loading import open_fmu
from orchestrator.cosim.status import LAST_SUCCESS
from orchestrator.errors import UserError
from orchestrator.paths import model_fmu

NS = 1_000_000_000


class Simulator:
    """One FMU instance of the calibrated model; ``run(values, inputs)`` -> outputs on the grid."""

    def __init__(self, cal: Calibration) -> None:
        self.cal = cal
        try:
            self._open()
        except UserError as exc:
            if hasattr(self, "slave"):
                self.slave.close()
            raise UserError(f"{cal.path}: {exc}") from None
        self._in = (ctypes.c_double * max(1, len(self.inputs)))()
        self._out = (ctypes.c_double * len(self.outputs))()
        self._t, self._h = ctypes.c_double(0.0), ctypes.c_double(cal.step)
        self._get = self.slave.getter(self.outputs, self._out)
        self._set = self.slave.setter(self.inputs, self._in) if self.inputs else None
        self._step = self.slave.stepper(self._t, self._h)
        self.evaluations = 0  # simulations run (every one after the first starts with a reset)

    def _open(self) -> None:
        cal = self.cal
        path = cal.fmu if cal.fmu is not None else model_fmu(cal.model, cal.fmi_version)
        if cal.fmu is None and not path.is_file():
            built = sorted(p.stem for p in path.parent.glob("*.fmu"))
            raise UserError(
                f"model: no FMU {path} for {cal.model!r} (built: {', '.join(built) or 'none'}; 'make fmus' builds ours)"
            )
        self.slave = open_fmu(
            "plant",
            path,
            "fmu" if cal.fmu is not None else "model",
            fmi_version=cal.fmi_version if cal.fmu is None else None,
            tolerance=cal.tolerance,
        )
        self.path = path
        self.inputs, self.outputs = list(cal.inputs), [o.name for o in cal.outputs]
        self.initial = {state: self.start_parameter(state) for state in cal.initial}
        self._check()
        self.slave.instantiate()

    @property
    def model(self) -> str:
        return self.slave.model

    def start_parameter(self, state: str) -> str:
        """The parameter that sets a state's initial value: ``<state>_start``, or the name itself."""
        variables = self.slave.variables
        for name in (f"{state}_start", state):
            if name in variables and variables[name].causality == "parameter":
                return name
        raise UserError(
            f"initial.{state}: {self.path.name} has no parameter {state}_start (nor a parameter "
            f"{state}) that sets this initial state"
        )

    def _check(self) -> None:
        """Every name of the file is a variable of the right kind (Float64)."""
        v = self.slave.variables
        kinds = [(f"inputs.{n}", n, ("input",)) for n in self.inputs]
        kinds += [(f"outputs.{n}", n, ("output", "local")) for n in self.outputs]
        kinds += [(f"parameters.{p.name}", p.name, ("parameter",)) for p in self.cal.parameters]
        kinds += [(f"fixed.{n}", n, ("parameter", "input")) for n in self.cal.fixed]
        for where, name, allowed in kinds:
            if name not in v:
                raise UserError(f"{where}: {self.path.name} has no variable {name!r}")
            if v[name].causality not in allowed or v[name].type != "Float64":
                raise UserError(
                    f"{where}: {name} is a {v[name].type} {v[name].causality} of {self.path.name}, "
                    f"expected a Float64 {' or '.join(allowed)}"
                )
        fitted = {p.name for p in self.cal.parameters} | set(self.cal.fixed)
        for state, name in self.initial.items():
            if name in fitted:
                raise UserError(f"initial.{state}: its parameter {name} is also fitted or fixed")

    def run(self, values: dict[str, float], inputs: np.ndarray, start_ns: int) -> np.ndarray:
        """The outputs (n+1, number of outputs) at ``start + k·step``, k = 0..n, driven by ``inputs``
        (n+1 rows; row k held over step k); SlaveError if the FMU fails."""
        s = self.slave
        if self.evaluations:
            s.reset()  # fmi2Reset / fmi3Reset, and what the slave kept of the last evaluation
        self.evaluations += 1
        s.start(start_ns / NS, {**self.cal.fixed, **values})
        s.exit_initialization()
        n = len(inputs) - 1
        get, gargs = self._get
        step, sargs = self._step
        out, uin, t = self._out, self._in, self._t
        rows = inputs.tolist()
        setter, setargs = self._set or (None, ())
        step_ns, t_ns = round(self.cal.step * NS), start_ns
        result: list[float] = []
        keep = result.extend
        for k in range(n):
            get(*gargs)
            keep(out)
            if setter is not None:
                uin[:] = rows[k]
                setter(*setargs)
            t.value = t_ns / NS
            if step(*sargs) > LAST_SUCCESS:
                raise SlaveError(
                    f"{self.model}: the step at t={t_ns / NS:g} s failed: {s.last_message()}", diverged=s.diverged
                )
            t_ns += step_ns
        get(*gargs)
        keep(out)
        return np.array(result).reshape(n + 1, len(self.outputs))

    def close(self) -> None:
        self.slave.close()
