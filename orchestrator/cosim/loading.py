"""Which slave an instance becomes: the FMU checked on load, its interface chosen.

``open_fmu`` reads (and validates) the modelDescription, refuses what the master cannot run
(clocks, Scheduled Execution) in one line naming the variable, and picks the interface:
``co-simulation`` when the FMU has it, else ``model-exchange`` (``instances.X.interface``
chooses). Model Exchange FMUs become ``me_slave.ModelExchangeSlave`` when that module exists.
``open_table`` makes an input table instance (``table = "file.csv"``) a ``TableSlave``.
"""

from __future__ import annotations

from pathlib import Path

from orchestrator.cosim.fmu import describe, major, refuse_unsupported
from orchestrator.cosim.slaves import Fmi2Slave, Fmi3Slave, Slave
from orchestrator.cosim.table_slave import TableSlave
from orchestrator.errors import UserError

CO_SIMULATION, MODEL_EXCHANGE = "co-simulation", "model-exchange"
INTERFACES = (CO_SIMULATION, MODEL_EXCHANGE)


def _model_exchange_class():
    """``ModelExchangeSlave``, or None while ``orchestrator.cosim.me_slave`` does not exist."""
    try:
        from orchestrator.cosim.me_slave import ModelExchangeSlave
    except ModuleNotFoundError as exc:
        if exc.name != "orchestrator.cosim.me_slave":
            raise
        return None
    return ModelExchangeSlave


def open_fmu(name: str, path: Path, where: str, fmi_version: int | None = None, interface: str | None = None,
             tolerance: float | None = None) -> Slave:
    """A slave for the FMU at ``path``; UserError for anything wrong with the file or the choice."""
    md = describe(path, where)
    refuse_unsupported(md, path, where)
    version = major(md)
    if fmi_version is not None and fmi_version != version:
        raise UserError(f"{where}: {path} is an FMI {version} FMU, the scenario asks for FMI {fmi_version}")
    has = {CO_SIMULATION: md.coSimulation is not None, MODEL_EXCHANGE: md.modelExchange is not None}
    if interface is None:
        interface = CO_SIMULATION if has[CO_SIMULATION] else MODEL_EXCHANGE
        if not has[interface]:
            raise UserError(f"{where}: {path} has neither a Co-Simulation nor a Model Exchange interface")
    elif not has[interface]:
        other = [i for i in INTERFACES if has[i]]
        raise UserError(f"instances.{name}.interface: {path} has no {interface} interface "
                        f"(it has {', '.join(other) or 'neither'})")
    if interface == CO_SIMULATION:
        return (Fmi2Slave if version == 2 else Fmi3Slave)(name, path, md, tolerance)
    cls = _model_exchange_class()
    if cls is None:
        raise UserError(f"{where}: {path} has no Co-Simulation interface (Model Exchange import is not "
                        f"available in this version)" if not has[CO_SIMULATION] else
                        f"instances.{name}.interface: Model Exchange import is not available in this version")
    return cls(name, path, md, tolerance)


def open_table(inst, start_ns: int, step_ns: int, n_steps: int) -> TableSlave:
    """A scenario's table instance sampled on the run's grid; UserError for a bad or short table."""
    return TableSlave(inst.name, inst.table, f"instances.{inst.name}.table", start_ns=start_ns, step_ns=step_ns,
                      n_steps=n_steps, topic=inst.topic, interpolation=inst.interpolation, types=inst.types)
