"""A deliberately plain FMU driver for the tests: fmpy's FMU2Slave / FMU3Slave, by name.

Independent of the orchestrator, so the tests check the FMUs with nothing of ours in between.
"""

from __future__ import annotations

import math
from ctypes import byref
from functools import cache
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi3 import FMU3Slave
from fmpy.logging import addLoggerProxy

from orchestrator.paths import FMU_DIR


def fmu_file(name: str, fmi: int) -> Path:
    return FMU_DIR / f"fmi{fmi}" / f"{name}.fmu"


_LOGS: dict[int, list[str]] = {}
_LOGGER = fmi2CallbackLoggerTYPE(
    lambda env, name, status, category, message: _LOGS.setdefault(env or 0, []).append(message.decode())
)


@cache
def _unzipped(path: Path) -> tuple:
    return read_model_description(path), extract(path)


class Fmu:
    """One FMU instance; ``messages`` collects everything it logs."""

    def __init__(self, name: str, fmi: int, instance: str = "a", path: Path | None = None, **params: float) -> None:
        self.fmi = fmi
        self.md, unzipdir = _unzipped(path or fmu_file(name, fmi))
        self.messages: list[str] = []
        self.vars = {v.name: v for v in self.md.modelVariables}
        cls = FMU2Slave if fmi == 2 else FMU3Slave
        self.slave = cls(
            guid=self.md.guid,
            unzipDirectory=unzipdir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=instance,
        )
        if fmi == 2:
            # fmpy's logger proxy holds one logger per process: route by componentEnvironment
            _LOGS[id(self)] = self.messages
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = _LOGGER
            self._callbacks.componentEnvironment = id(self)
            addLoggerProxy(byref(self._callbacks))
            self.slave.instantiate(callbacks=self._callbacks)
            self.slave.setupExperiment(startTime=0.0)
            self.slave.enterInitializationMode()
        else:

            def log3(env, status, category, message):
                self.messages.append(message.decode())

            self.slave.instantiate(logMessage=log3)
            self.slave.enterInitializationMode(startTime=0.0)
        for key, value in params.items():
            self.set(key, value)

    def start(self) -> Fmu:
        self.slave.exitInitializationMode()
        return self

    def _accessors(self, name: str) -> tuple:
        """(setter, getter, conversion) of the variable's FMI type; Enumeration is Integer in
        FMI 2 and Int64 in FMI 3."""
        kind = self.vars[name].type
        if kind in ("Integer", "Int32", "Enumeration"):
            suffix = "Integer" if self.fmi == 2 else ("Int64" if kind == "Enumeration" else "Int32")
            return getattr(self.slave, f"set{suffix}"), getattr(self.slave, f"get{suffix}"), int
        suffix = "Real" if self.fmi == 2 else "Float64"
        return getattr(self.slave, f"set{suffix}"), getattr(self.slave, f"get{suffix}"), float

    def set(self, name: str, value: float) -> None:
        setter, _, convert = self._accessors(name)
        setter([self.vars[name].valueReference], [convert(value)])

    def get(self, name: str) -> float:
        return self._accessors(name)[1]([self.vars[name].valueReference])[0]

    def get_many(self, names: list[str]) -> list[float]:
        return [self.get(n) for n in names]

    def do_step(self, t: float, h: float) -> None:
        self.slave.doStep(t, h)

    def free(self) -> None:
        self.slave.terminate()
        self.slave.freeInstance()


def rms(values) -> float:
    values = list(values)
    return math.sqrt(sum(v * v for v in values) / len(values))
