"""Which slave an instance becomes: the FMU checked on load, its interface chosen.

``open_fmu`` reads (and validates, unless ``validate=False``) the modelDescription, refuses
what the master cannot run in one line naming the variable, and picks the interface:
``co-simulation`` when the FMU has it, else ``model-exchange`` (``instances.X.interface``
chooses), then the slave class of that FMI version and interface (``SLAVES``).
``open_table`` makes an input table instance (``table = "file.csv"``) a ``TableSlave``.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from orchestrator.cosim.fmi.model_description import Unvalidated, describe, major
from orchestrator.cosim.slaves import Slave
from orchestrator.cosim.slaves.clocks import refusal
from orchestrator.cosim.slaves.table import TableSlave
from orchestrator.errors import UserError

CO_SIMULATION, MODEL_EXCHANGE, SCHEDULED_EXECUTION = "co-simulation", "model-exchange", "scheduled-execution"
INTERFACES = (CO_SIMULATION, MODEL_EXCHANGE, SCHEDULED_EXECUTION)
#: (FMI major version, interface) -> "module:class" of its slave
SLAVES = {
    (1, CO_SIMULATION): "orchestrator.cosim.slaves.fmi1:Fmi1Slave",
    (1, MODEL_EXCHANGE): "orchestrator.cosim.slaves.model_exchange.fmi1:Fmi1ModelExchangeSlave",
    (2, CO_SIMULATION): "orchestrator.cosim.slaves.fmi2:Fmi2Slave",
    (2, MODEL_EXCHANGE): "orchestrator.cosim.slaves.model_exchange.slave:Fmi2ModelExchangeSlave",
    (3, CO_SIMULATION): "orchestrator.cosim.slaves.fmi3:Fmi3Slave",
    (3, MODEL_EXCHANGE): "orchestrator.cosim.slaves.model_exchange.clocks:fmi3_model_exchange",  # clocked or not
    (3, SCHEDULED_EXECUTION): "orchestrator.cosim.slaves.scheduled:Fmi3ScheduledSlave",
}


def refuse_unsupported(md, path: Path, where: str, interface: str | None = None) -> None:
    """UserError, one line naming the clock and its kind, for FMI 3.0 Clocks the chosen
    ``interface`` cannot run (``clocks.refusal``); without one, the interface a run would pick."""
    if interface is None:
        interface = (
            "co-simulation"
            if md.coSimulation is not None
            else "model-exchange"
            if md.modelExchange is not None
            else "scheduled-execution"
        )
    why = refusal(md, path, interface)
    if why:
        raise UserError(f"{where}: {path}: {why}")


def _slave_class(version: int, interface: str, where: str) -> type:
    module, _, name = SLAVES[(version, interface)].partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ModuleNotFoundError, AttributeError):
        raise UserError(
            f"{where}: FMI {version}.0 {interface.replace('-', ' ')} import is not available in this version"
        ) from None


def open_fmu(
    name: str,
    path: Path,
    where: str,
    fmi_version: int | None = None,
    interface: str | None = None,
    tolerance: float | None = None,
    validate: bool = True,
) -> Slave:
    """A slave for the FMU at ``path``; UserError for anything wrong with the file or the choice."""
    md = describe(path, where, validate)
    notes = []
    if isinstance(md, Unvalidated):
        notes = [f"instance '{name}': {md.note(path)}"] + [
            f"instance '{name}': internal variable {d} left out" for d in md.dropped
        ]
        md = md.md
    version = major(md)
    if fmi_version is not None and fmi_version != version:
        raise UserError(f"{where}: {path} is an FMI {version} FMU, the scenario asks for FMI {fmi_version}")
    has = {
        CO_SIMULATION: md.coSimulation is not None,
        MODEL_EXCHANGE: md.modelExchange is not None,
        SCHEDULED_EXECUTION: getattr(md, "scheduledExecution", None) is not None,
    }
    if interface is None:
        interface = next((i for i in INTERFACES if has[i]), None)
        if interface is None:
            raise UserError(f"{where}: {path} has neither a Co-Simulation nor a Model Exchange interface")
    elif not has[interface]:
        other = [i for i in INTERFACES if has[i]]
        raise UserError(
            f"instances.{name}.interface: {path} has no {interface} interface (it has {', '.join(other) or 'neither'})"
        )
    refuse_unsupported(md, path, where, interface)
    cls = _slave_class(version, interface, where)
    try:
        slave = cls(name, path, md, tolerance)  # unpacks the FMU (and compiles it if it must)
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from None
    if notes:
        slave.notes = [*getattr(slave, "notes", ()), *notes]
        slave.validation = notes[0]
    return slave


def open_table(inst, start_ns: int, step_ns: int, n_steps: int) -> TableSlave:
    """A scenario's table instance sampled on the run's grid; UserError for a bad or short table."""
    return TableSlave(
        inst.name,
        inst.table,
        f"instances.{inst.name}.table",
        start_ns=start_ns,
        step_ns=step_ns,
        n_steps=n_steps,
        topic=inst.topic,
        interpolation=inst.interpolation,
        types=inst.types,
    )
