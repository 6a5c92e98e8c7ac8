"""A component's Python implementation (``components/core/stepper.py``) as a slave."""

from __future__ import annotations

import json

from orchestrator.cosim.fmi.variables import FMI2_NAMES, TYPES, VarInfo
from orchestrator.cosim.slaves.base import Slave, SlaveError
from orchestrator.cosim.slaves.values import Buffer
from orchestrator.cosim.status import FmiStatus
from orchestrator.errors import UserError


def _type(variable) -> str:
    """The FMI 3.0 type name of a declared variable (a ``type`` if the declaration has one)."""
    declared = getattr(variable, "type", None)
    if isinstance(declared, str):
        declared = FMI2_NAMES.get(declared, declared)
        if declared in TYPES:
            return declared
    return "Int32" if getattr(variable, "integer", False) else "Float64"


def _text(value) -> str:
    return value.decode(errors="replace") if isinstance(value, bytes) else "" if value is None else value


class PythonSlave(Slave):
    """The stepper holds every value in one Python list; typed values pass as Python values."""

    kind = "python"

    def __init__(self, name: str, model: str, where: str, tolerance: float | None = None) -> None:
        from components import load
        from components.core.codegen import generate
        from components.core.stepper import Stepper

        super().__init__(name)
        try:
            component = load(model)
        except KeyError as exc:
            raise UserError(f"{where}: {exc.args[0]}") from None
        gen = generate(component)
        self.model = model
        self.path = f"components ({model})"
        self.token = gen.token
        self.tolerance = tolerance
        self.stepper_ = Stepper(component, name)
        for v in component.variables:
            deps = [d.name for d in gen.dependencies(v)] if v.causality == "output" else None
            self.variables[v.name] = VarInfo(v.name, v.vr, v.causality, _type(v), v.unit, v.description, deps)

    def _guard(self, fn, *args) -> int:
        from components.core.stepper import StepError

        try:
            fn(*args)
            return FmiStatus.OK
        except StepError as exc:
            self.messages.append(str(exc))
            self.diverged = self.diverged or getattr(exc, "diverged", False)
            return FmiStatus.ERROR

    def start(self, start_time: float, parameters: dict[str, object]) -> None:
        for key, value in parameters.items():
            self.stepper_.set(key, value)
        self.stepper_.setup(start_time, self.tolerance)
        self.stepper_.enter_initialization()

    def exit_initialization(self) -> None:
        self.stepper_.exit_initialization()

    def getter(self, names, out):
        vrs = [self.variables[n].vr for n in names]
        get = self.stepper_.get_values

        def fetch(out=out):
            out[:] = get(vrs)

        return self._guard, (fetch,)

    def setter(self, names, values):
        vrs = [self.variables[n].vr for n in names]
        return self._guard, (self.stepper_.set_values, vrs, values)

    def buffer(self, vtype: str, n: int) -> Buffer:
        return Buffer(None, n)

    def typed_getter(self, vtype, names, buf):
        return self.getter(names, buf.array)

    def typed_setter(self, vtype, names, buf):
        if vtype != "String":
            return self.setter(names, buf.array)
        vrs, values = [self.variables[n].vr for n in names], buf.array
        return self._guard, (lambda: self.stepper_.set_values(vrs, [_text(v) for v in values]),)

    def stepper(self, t, h):
        do_step = self.stepper_.do_step

        def step():
            do_step(t.value, h.value)

        return self._guard, (step,)

    def state_refusal(self, serialize: bool = True) -> str:
        return ""

    def snapshot(self) -> tuple:
        return self.stepper_.get_state()

    def restore(self, snapshot: tuple) -> None:
        self.stepper_.set_state(snapshot)

    def serialize(self, snapshot: tuple) -> bytes:
        """The value array (numbers, and str for String variables), the mode and the dirty flag
        as JSON: floats by repr, so they come back bit for bit."""
        values, mode, dirty = snapshot
        return json.dumps({"model": self.model, "v": values, "mode": int(mode), "dirty": bool(dirty)}).encode()

    def deserialize(self, data: bytes) -> tuple:
        from components.core.fmi import Mode

        try:
            state = json.loads(data)
            values, mode, dirty = state["v"], Mode(state["mode"]), bool(state["dirty"])
            ok = state["model"] == self.model and len(values) == len(self.stepper_.v)
        except (ValueError, KeyError, TypeError):
            ok = False
        if not ok:
            raise SlaveError(f"instance '{self.name}' ({self.model}): not a serialized state of this model")
        return values, mode, dirty

    def reset(self) -> None:
        self.stepper_.reset()
        self._forget()

    def end_run(self) -> None:
        self.stepper_.terminate()

    def close(self) -> None:
        self.stepper_.terminate()
