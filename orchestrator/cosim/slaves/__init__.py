"""Slaves: one adapter per kind of instance the master can step, all with ``base.Slave``'s interface.

``Fmi2Slave`` and ``Fmi3Slave`` run FMI 2.0 / 3.0 co-simulation FMUs through fmpy, calling their C
functions directly with preallocated ctypes arrays on the per-step path; both derive from
``FmuSlave``, which binds every typed get/set by name, so the Model Exchange slaves inherit them.
``PythonSlave`` steps a component's Python implementation; FMI 1.0, Model Exchange, scheduled
execution and input tables have their modules here, and ``loading.open_fmu`` picks the class.
"""

from __future__ import annotations

from orchestrator.cosim.slaves.base import Slave, SlaveError
from orchestrator.cosim.slaves.python import PythonSlave

__all__ = ["PythonSlave", "Slave", "SlaveError"]
