"""Slaves: one adapter per kind of instance the master can step, all with the same interface.

``Fmi2Slave`` (``fmi2_slave``) and ``Fmi3Slave`` (``fmi3_slave``) run FMI 2.0 / 3.0
co-simulation FMUs through fmpy, calling their C functions directly with preallocated ctypes
arrays on the per-step path; both derive from ``FmuSlave`` (``fmu_slave``), which binds every
typed get/set by name from the instantiated ``self.fmu``, so a Model Exchange slave (fmpy's
``FMU2Model`` / ``FMU3Model``) inherits them. ``PythonSlave`` (``python_slave``) steps a
component's Python implementation. ``loading.open_fmu`` picks the class (and the interface).

The interface, in the order the master uses it (``slave_base.Slave``):

* construction: ``Fmi2Slave(name, path, md, tolerance)`` / ``Fmi3Slave(...)`` /
  ``ModelExchangeSlave(...)`` (same signature; ``md`` the fmpy ModelDescription, ``tolerance``
  None or the scenario's), ``PythonSlave(name, model, where, tolerance)``. After it
  ``variables`` maps names to ``VarInfo`` (``type`` an FMI 3.0 type name, ``causality``,
  ``dims``/``shape``, ``dependencies`` of outputs); ``tolerance`` is kept on the slave.
* ``instantiate()``: load and instantiate (FMU slaves set ``self.fmu``; call ``self._raw()``
  after it for the per-step C functions).
* ``configure(values)``: FMI 3.0 structural parameters among ``values`` (Python values), set in
  configuration mode; the System resolves the array shapes after it.
* ``start(start_time, parameters)``: set up the experiment (the tolerance), set the other
  parameters and start values (``{name: Python value}``, flat lists for arrays, ``bytes`` for
  Binary, see ``variables.coerce``), enter initialisation mode. Raises on failure.
* ``getter(names, out)`` / ``setter(names, values)``: Float64 only, the fast path: ``(f, args)``,
  ``f(*args)`` reads/writes every element of ``names`` (arrays row-major) from/into ``out`` /
  ``values``, a ``ctypes.c_double`` array (a view of the bus), and returns the FMI status.
* ``buffer(type, n)``, ``typed_getter(type, names, buf)``, ``typed_setter(type, names, buf)``:
  the same for every other type (and Float64), through a ``values.Buffer`` of ``n`` elements:
  ``buf.args`` are the C arguments (Binary: sizes and pointers), ``buf[i]`` Python values.
  ``set_values(names, values)`` / ``get_values(names)`` do it with Python values at once.
* ``exit_initialization()``. A slave with ``initialized_to_read`` (FMI 1.0, ``fmi1_slave`` /
  ``fmi1_me``: no initialisation mode, no get before it) has it called by the initial exchange just
  before its first get, after the inputs that precede it; the later call does nothing.
* ``stepper(t, h)``: ``(f, args)``, ``f(*args)`` steps from ``t.value`` by ``h.value`` (ctypes
  doubles the master sets) and returns the FMI status.
* termination: a slave that asks to end the run either sets ``stop_flag`` (a ``ctypes.c_bool``
  the master reads after every step; FMI 3.0's terminateSimulation) or returns DISCARD from its
  step; ``stop_requested()`` then returns the time it stopped at (None: a plain failure). FMI
  2.0 answers it from fmi2Terminated / fmi2LastSuccessfulTime; a slave with ``terminated`` and
  ``terminated_at`` (the Model Exchange slave) by the base implementation.
* ``messages`` (what it logged), ``diverged``, ``describe()``, ``close()`` (never raises).
"""

from __future__ import annotations

from orchestrator.cosim.slaves.base import Slave, SlaveError
from orchestrator.cosim.slaves.python import PythonSlave

__all__ = ["PythonSlave", "Slave", "SlaveError"]
