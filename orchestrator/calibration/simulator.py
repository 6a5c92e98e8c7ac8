"""The model of a calibration, simulated open loop over the data's grid, again and again.

Every evaluation is a run of the master (``cosim.run.master``): the model as instance ``plant``
with the evaluation's parameter values, driven by the measured inputs on the grid through an
input table made in memory (instance ``data``, one column per model input, held over each
step), its outputs kept by a ``MemoryLog``. A reuse session (``cosim.run.reuse``) loads the FMU
once and resets it between evaluations, so a scenario of the calibrated model driven by the same
data (``report.twin_scenario``) reproduces the fitted simulation bit for bit.
"""

from __future__ import annotations

import hashlib

import numpy as np

from orchestrator.calibration.definition import Calibration
from orchestrator.cosim.run.master import Master
from orchestrator.cosim.run.reuse import Session
from orchestrator.cosim.run.scenario import Connection, Instance, Scenario
from orchestrator.cosim.slaves import SlaveError
from orchestrator.cosim.slaves.loading import open_fmu
from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.tables.table import Column, Table
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError
from orchestrator.logs.memory_log import MemoryLog
from orchestrator.paths import model_fmu

PLANT, DATA = "plant", "data"  # the instances of an evaluation: the model, the measured inputs


class Simulator:
    """The calibrated model in a reuse session; ``run(values, inputs, start_ns)`` -> outputs on the grid."""

    def __init__(self, cal: Calibration) -> None:
        self.cal = cal
        self.inputs, self.outputs = list(cal.inputs), [o.name for o in cal.outputs]
        self.plant = Instance(PLANT, cal.model, cal.fmu, fmi_version=cal.fmi_version, tolerance=cal.tolerance)
        self.scenario = Scenario(cal.name, None, "", step_ns=round(cal.step * NS), record={PLANT: self.outputs})
        self.scenario.instances[PLANT] = self.plant
        self.session = Session()
        self._fed: tuple | None = None  # (inputs, start_ns) the scenario's table holds
        try:
            self._open()
        except UserError as exc:
            if hasattr(self, "slave"):
                self.slave.close()
            raise UserError(f"{cal.path}: {exc}") from None
        self.session.slave(self.plant, self.scenario, lambda: self.slave)  # the session's from now on:
        self.session.give(self.slave)  # kept for the first evaluation, which resets it
        self.evaluations = 0  # simulations run (every one starts with a reset)

    def _open(self) -> None:
        cal = self.cal
        path = cal.fmu if cal.fmu is not None else model_fmu(cal.model, cal.fmi_version)
        if cal.fmu is None and not path.is_file():
            built = sorted(p.stem for p in path.parent.glob("*.fmu"))
            raise UserError(
                f"model: no FMU {path} for {cal.model!r} (built: {', '.join(built) or 'none'}; "
                "'frictwin build' builds ours)"
            )
        self.slave = open_fmu(
            PLANT,
            path,
            "fmu" if cal.fmu is not None else "model",
            fmi_version=cal.fmi_version if cal.fmu is None else None,
            tolerance=cal.tolerance,
        )
        self.path = path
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

    def _feed(self, inputs: np.ndarray, start_ns: int) -> None:
        """The scenario over the grid of ``inputs`` (n+1 rows from ``start_ns``), its table holding them."""
        fed = self._fed
        if fed is not None and fed[1] == start_ns and (fed[0] is inputs or np.array_equal(fed[0], inputs)):
            return
        s, n = self.scenario, len(inputs) - 1
        s.start_ns, s.stop_ns = start_ns, start_ns + n * s.step_ns
        s.instances = {PLANT: self.plant}
        s.connections = [Connection((DATA, i), (PLANT, i), where=f"inputs.{i}") for i in self.inputs]
        if self.inputs:
            times = start_ns + s.step_ns * np.arange(n + 1, dtype=np.int64)
            columns = {i: Column(i, "Float64", np.ascontiguousarray(inputs[:, k])) for k, i in enumerate(self.inputs)}
            digest = hashlib.sha256(times.tobytes() + np.ascontiguousarray(inputs).tobytes()).hexdigest()
            s.instances[DATA] = Instance(DATA, table=Table(self.cal.data, times, columns, digest))
        self._fed = (inputs, start_ns)

    def run(self, values: dict[str, float], inputs: np.ndarray, start_ns: int) -> np.ndarray:
        """The outputs (n+1, number of outputs) at ``start + k·step``, k = 0..n, driven by ``inputs``
        (n+1 rows; row k held over step k); SlaveError if the model fails (or refuses a value)."""
        self._feed(inputs, start_ns)
        self.plant.parameters = {**self.cal.fixed, **values}
        self.evaluations += 1
        memory = MemoryLog()
        try:
            result = Master(self.scenario, [memory], session=self.session).run()
        except UserError as exc:  # a value the model declares out of its range
            raise SlaveError(str(exc)) from None
        if result.status == RunStatus.INTERRUPTED:
            raise KeyboardInterrupt
        if not result.completed:
            raise SlaveError(result.message, diverged=result.status == RunStatus.DIVERGED)
        fields = memory.log().topics[f"/{PLANT}"].fields
        return np.column_stack([fields[name] for name in self.outputs])

    def close(self) -> None:
        self.session.close()
