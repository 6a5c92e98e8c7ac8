"""Slaves: one adapter per kind of instance the master can step, all with ``base.Slave``'s interface.

``Fmi2Slave`` and ``Fmi3Slave`` run FMI 2.0 / 3.0 co-simulation FMUs through fmpy, calling their C
functions directly with preallocated ctypes arrays on the per-step path; both derive from
``FmuSlave``, which binds every typed get/set by name, so the Model Exchange slaves inherit them.
``PythonSlave`` steps a component's Python implementation; FMI 1.0, Model Exchange, scheduled
execution and input tables have their modules here, and ``loading.open_fmu`` picks the class.
"""

from __future__ import annotations

from orchestrator.cosim.fmi.variables import VarInfo
from orchestrator.cosim.slaves.base import DIVERGENCE_CATEGORY, Slave, SlaveError
from orchestrator.cosim.slaves.fmi2 import Fmi2Slave
from orchestrator.cosim.slaves.fmi3 import Fmi3Slave
from orchestrator.cosim.slaves.fmu import FmuSlave
from orchestrator.cosim.slaves.python import PythonSlave

__all__ = ["DIVERGENCE_CATEGORY", "Fmi2Slave", "Fmi3Slave", "FmuSlave", "PythonSlave", "Slave", "SlaveError", "VarInfo"]
