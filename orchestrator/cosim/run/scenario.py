"""Scenarios: what to co-simulate, read from TOML and checked field by field.

A scenario names instances (an FMU by model name or path, or a component's Python
implementation; the FMU's interface and tolerance), parameter values, connections, the step,
the stop time, the coupling, noise injections and what to record. See docs/scenario-format.md
for the format. Names and value types are checked against model descriptions later, in
``orchestrator.cosim.run.system``.
"""

from __future__ import annotations

import re
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.cosim.fmi.variables import toml_value
from orchestrator.cosim.timebase import NS, seconds_to_ns
from orchestrator.errors import UserError
from orchestrator.fields import check_keys, number, positive, read_toml, string, string_list, table
from orchestrator.paths import ROOT

COUPLINGS = ("ordered", "jacobi")
INTERPOLATIONS = ("linear", "hold")
INTERFACES = ("co-simulation", "model-exchange", "scheduled-execution")
UNITS = ("check", "ignore")  # a connection's ``units``: its ends' units compared (cosim.run.units) or not
PROCESSES = ("in-process", "isolated")
_CONNECTION = re.compile(r"^\s*([A-Za-z_]\w*)\.(\S+)\s*->\s*([A-Za-z_]\w*)\.(\S+)\s*$")


@dataclass
class Instance:
    name: str
    model: str | None = None  # model name: fmus/fmi<v>/<model>.fmu or the Python implementation
    fmu: Path | None = None  # explicit FMU path
    implementation: str = "fmu"  # "fmu" or "python"
    fmi_version: int = 2
    parameters: dict[str, object] = field(default_factory=dict)  # TOML values: numbers, booleans, strings, lists
    interface: str | None = None  # None: co-simulation when the FMU has it, else model exchange
    tolerance: float | None = None  # passed to the FMU (CS) or the integrator (ME); None: theirs
    validate: bool = True  # False: an FMU failing the FMI schema runs (what the run needs is still checked)
    process: str = "in-process"  # "isolated": the FMU runs in a child process (cosim.slaves.isolated)
    table: Path | None = None  # an input table: a CSV file or an MCAP log (cosim.tables), or a Table made in memory
    topic: str | None = None  # the log's topic whose fields a table's columns are
    interpolation: str = "linear"  # a table's: "linear" or "hold"
    types: dict[str, str] = field(default_factory=dict)  # a table's declared column types
    ssp_name: str | None = None  # its component's name in the SSP it came from, when not the instance name
    step_ns: int | None = None  # its own communication step, a multiple of the scenario's; None: the scenario's


@dataclass
class Connection:
    source: tuple[str, str]
    target: tuple[str, str]
    factor: float = 1.0
    offset: float = 0.0
    noise_variance: float = 0.0
    quantum: float = 0.0
    units: str = "check"  # "ignore": the ends' units are not compared (a deliberate mismatch or gain)
    where: str = ""  # the field it came from, for messages

    def __str__(self) -> str:
        return f"{self.source[0]}.{self.source[1]} -> {self.target[0]}.{self.target[1]}"

    @property
    def plain(self) -> bool:
        """It passes the value as it is: no factor, offset, noise or quantum."""
        return self.factor == 1.0 and self.offset == 0.0 and self.noise_variance == 0.0 and self.quantum == 0.0


@dataclass
class Scenario:
    name: str
    path: Path | None
    text: str
    description: str = ""
    start_ns: int = 0
    stop_ns: int = 10 * NS
    step_ns: int = 1_000_000
    coupling: str = "ordered"
    loop_tolerance: float = 1e-10  # an algebraic loop's residual bound, relative to 1 + |value|
    loop_iterations: int = 50  # and its iterations at most, per communication point
    seed: int = 1
    threads: int = 1  # the kernel steps the instances of a point on this many threads
    instances: dict[str, Instance] = field(default_factory=dict)
    connections: list[Connection] = field(default_factory=list)
    record: dict[str, list[str]] | None = None  # None: every output of every instance
    check_units: bool = True  # False (``--no-unit-check`` of run, export-ssp): no connection's units compared

    @property
    def n_steps(self) -> int:
        return (self.stop_ns - self.start_ns) // self.step_ns

    @property
    def label(self) -> str:
        return str(self.path) if self.path else self.name

    def every(self, name: str) -> int:
        """How many of the scenario's steps make one of instance ``name``'s (1: it steps at every point)."""
        own = self.instances[name].step_ns
        return 1 if own is None else own // self.step_ns


def parse_connection(text: str, where: str) -> tuple[tuple[str, str], tuple[str, str]]:
    match = _CONNECTION.match(text) if isinstance(text, str) else None
    if not match:
        raise UserError(f'{where}: expected "instance.variable -> instance.variable", got {text!r}')
    return (match.group(1), match.group(2)), (match.group(3), match.group(4))


def load(path: Path) -> Scenario:
    """Read and check a scenario file; UserError names the file and the offending field."""
    path = Path(path)
    data, text = read_toml(path, "scenario")
    try:
        return from_dict(data, path=path, text=text)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None


_TOP = {
    "name",
    "description",
    "start_time",
    "stop_time",
    "step",
    "coupling",
    "loop_tolerance",
    "loop_iterations",
    "seed",
    "threads",
    "fmi_version",
    "instances",
    "connections",
    "record",
}
_INSTANCE = {
    "model",
    "fmu",
    "implementation",
    "fmi_version",
    "parameters",
    "interface",
    "tolerance",
    "validate",
    "process",
    "ssp_name",
    "step",
}
_TABLE = {"table", "topic", "interpolation", "types"}
_TRANSFER = ("factor", "offset", "noise_variance", "quantum")


def from_dict(data: dict, path: Path | None = None, text: str = "") -> Scenario:
    """A scenario from its TOML table; UserError names the offending field."""
    check_keys(data, _TOP, "top level")
    name = data.get("name", path.stem if path else "scenario")
    if not isinstance(name, str) or not name:
        raise UserError(f"name: expected a non-empty string, got {name!r}")
    s = Scenario(name=name, path=path, text=text, description=str(data.get("description", "")))
    for key, attr, default in (
        ("start_time", "start_ns", 0.0),
        ("stop_time", "stop_ns", 10.0),
        ("step", "step_ns", 1e-3),
    ):
        setattr(s, attr, seconds_to_ns(number(data.get(key, default), key), key))
    s.coupling = data.get("coupling", "ordered")
    if s.coupling not in COUPLINGS:
        raise UserError(f"coupling: expected one of {', '.join(COUPLINGS)}, got {s.coupling!r}")
    s.loop_tolerance = positive(data.get("loop_tolerance", 1e-10), "loop_tolerance", "a positive number")
    s.loop_iterations = number(data.get("loop_iterations", 50), "loop_iterations", integer=True)
    if s.loop_iterations < 1:
        raise UserError(f"loop_iterations: expected a positive integer, got {s.loop_iterations}")
    s.seed = noise_seed(data.get("seed", 1), "seed")
    s.threads = number(data.get("threads", 1), "threads", integer=True)
    if s.threads < 1:
        raise UserError(f"threads: expected a positive integer, got {s.threads}")
    default_fmi = _fmi_version(data.get("fmi_version", 2), "fmi_version")
    instances = table(data.get("instances", {}), "instances")
    if not instances:
        raise UserError("instances: a scenario needs at least one instance")
    base = path.parent if path else ROOT
    for iname, spec in instances.items():
        s.instances[iname] = _instance(iname, spec, base, default_fmi)
    connections = data.get("connections", [])
    if not isinstance(connections, list):
        raise UserError("connections: expected a list")
    s.connections = [_connection(item, f"connections[{i}]") for i, item in enumerate(connections)]
    if "record" in data:
        s.record = {
            iname: string_list(names, f"record.{iname}", "variable names")
            for iname, names in table(data["record"], "record").items()
        }
        if not s.record:
            raise UserError(
                "record: the table is empty, so nothing would be recorded (leave [record] out to "
                "record every output, or list variables per instance)"
            )
    check_times(s)
    return s


def _fmi_version(value, where: str) -> int:
    version = number(value, where, integer=True)
    if version not in (2, 3):
        raise UserError(f"{where}: expected 2 or 3, got {version}")
    return version


def _instance(name: str, spec, base: Path, default_fmi: int) -> Instance:
    where = f"instances.{name}"
    if not re.fullmatch(r"[A-Za-z_]\w*", name):
        raise UserError(f"{where}: instance names must be identifiers")
    spec = table(spec, where)
    if "table" in spec:
        return _table_instance(name, spec, base, where)
    check_keys(spec, _INSTANCE, where)
    inst = Instance(name=name)
    if ("model" in spec) == ("fmu" in spec):
        raise UserError(
            f"{where}: give exactly one of 'model' (a model name), 'fmu' (a path) or 'table' "
            f"(a CSV file or an MCAP log)"
        )
    if "model" in spec:
        inst.model = string(spec, "model", where)
    else:
        inst.fmu = (base / string(spec, "fmu", where)).resolve()
    inst.implementation = spec.get("implementation", "fmu")
    if inst.implementation not in ("fmu", "python"):
        raise UserError(f"{where}.implementation: expected 'fmu' or 'python', got {inst.implementation!r}")
    if inst.implementation == "python" and inst.model is None:
        raise UserError(f"{where}.implementation: 'python' needs 'model', not 'fmu'")
    inst.fmi_version = _fmi_version(spec.get("fmi_version", default_fmi), f"{where}.fmi_version")
    for key, value in table(spec.get("parameters", {}), f"{where}.parameters").items():
        inst.parameters[key] = toml_value(value, f"{where}.parameters.{key}")
    if "interface" in spec:
        inst.interface = spec["interface"]
        if inst.interface not in INTERFACES:
            raise UserError(f"{where}.interface: expected one of {', '.join(INTERFACES)}, got {inst.interface!r}")
        if inst.implementation == "python" and inst.interface != "co-simulation":
            raise UserError(f"{where}.interface: the Python implementation steps as co-simulation only")
    if "tolerance" in spec:
        inst.tolerance = positive(spec["tolerance"], f"{where}.tolerance", "a positive tolerance")
    if "validate" in spec:
        inst.validate = spec["validate"]
        if not isinstance(inst.validate, bool):
            raise UserError(f"{where}.validate: expected true or false, got {inst.validate!r}")
    inst.process = _process(spec.get("process", "in-process"), inst, f"{where}.process")
    if "ssp_name" in spec:
        inst.ssp_name = string(spec, "ssp_name", where)
    inst.step_ns = _own_step(spec, where)
    return inst


def _own_step(spec: dict, where: str) -> int | None:
    """An instance's ``step`` in ns (a multiple of the scenario's, checked in ``check_times``)."""
    if "step" not in spec:
        return None
    return seconds_to_ns(positive(spec["step"], f"{where}.step", "a positive step"), f"{where}.step")


def _process(value, inst: Instance, where: str) -> str:
    """``process``: "in-process", or "isolated" (an FMU in a child process)."""
    if value not in PROCESSES:
        raise UserError(f"{where}: expected one of {', '.join(PROCESSES)}, got {value!r}")
    if inst.implementation == "python" and value != "in-process":
        raise UserError(f"{where}: the Python implementation runs in process only (an FMU can be isolated)")
    return value


def _table_instance(name: str, spec: dict, base: Path, where: str) -> Instance:
    """An input table: ``table`` (a CSV file or an MCAP log, relative to the scenario file),
    ``topic`` (a log's), ``interpolation``, ``types`` (column -> type name, checked on reading)."""
    if "model" in spec or "fmu" in spec:
        raise UserError(
            f"{where}: give exactly one of 'model' (a model name), 'fmu' (a path) or 'table' "
            f"(a CSV file or an MCAP log)"
        )
    check_keys(spec, _TABLE, where)
    inst = Instance(name=name, table=(base / string(spec, "table", where)).resolve())
    if "topic" in spec:
        inst.topic = string(spec, "topic", where)
    inst.interpolation = spec.get("interpolation", "linear")
    if inst.interpolation not in INTERPOLATIONS:
        raise UserError(
            f"{where}.interpolation: expected one of {', '.join(INTERPOLATIONS)}, got {inst.interpolation!r}"
        )
    for key, value in table(spec.get("types", {}), f"{where}.types").items():
        if not isinstance(value, str):
            raise UserError(f'{where}.types.{key}: expected a type name ("Int32", "Boolean", ...), got {value!r}')
        inst.types[key] = value
    return inst


def _connection(item, where: str) -> Connection:
    if not isinstance(item, dict):
        return Connection(*parse_connection(item, where), where=where)
    check_keys(item, {"from", "to", "units", *_TRANSFER}, where)
    if "from" not in item or "to" not in item:
        raise UserError(f"{where}: needs 'from' and 'to'")
    c = Connection(*parse_connection(f"{item['from']} -> {item['to']}", where), where=where)
    for key in _TRANSFER:
        if key in item:
            setattr(c, key, float(number(item[key], f"{where}.{key}")))
    c.units = item.get("units", "check")
    if c.units not in UNITS:
        raise UserError(f"{where}.units: expected one of {', '.join(map(repr, UNITS))}, got {c.units!r}")
    if c.noise_variance < 0 or c.quantum < 0:
        raise UserError(f"{where}: noise_variance and quantum must not be negative")
    if 0 < c.quantum < sys.float_info.min:
        raise UserError(
            f"{where}.quantum: {c.quantum!r} is too small to round to (expected 0 or at least {sys.float_info.min:.3g})"
        )
    return c


def noise_seed(value, where: str) -> int:
    """A noise seed: an integer >= 0 (numpy's generators take no negative seeds)."""
    if number(value, where, integer=True) < 0:
        raise UserError(f"{where}: expected an integer >= 0, got {value!r}")
    return int(value)


def check_times(s: Scenario, stop: str = "stop_time", step: str = "step") -> None:
    """The run is a positive whole number of positive steps; ``stop`` and ``step`` name the
    fields (or options) the times came from."""
    if s.step_ns <= 0:
        raise UserError(f"{step}: must be positive, got {s.step_ns / NS!r} s")
    if s.start_ns < 0:
        raise UserError(f"start_time: expected a time >= 0 s (log times cannot be negative), got {s.start_ns / NS!r} s")
    if s.stop_ns <= s.start_ns:
        raise UserError(f"{stop}: {s.stop_ns / NS!r} s is not after the start ({s.start_ns / NS!r} s)")
    if (s.stop_ns - s.start_ns) % s.step_ns:
        raise UserError(
            f"{stop}: the run of {(s.stop_ns - s.start_ns) / NS!r} s is not a "
            f"whole number of {s.step_ns / NS!r} s steps"
        )
    for name, inst in s.instances.items():
        if inst.step_ns is None:
            continue
        if inst.step_ns % s.step_ns:
            raise UserError(
                f"instances.{name}.step: {inst.step_ns / NS!r} s is not a whole multiple of the "
                f"{step} ({s.step_ns / NS!r} s)"
            )
        if (s.stop_ns - s.start_ns) % inst.step_ns:
            raise UserError(
                f"{stop}: the run of {(s.stop_ns - s.start_ns) / NS!r} s is not a whole number of "
                f"{inst.step_ns / NS!r} s steps (instances.{name}.step)"
            )


def apply_overrides(
    s: Scenario,
    stop_time: float | None = None,
    step: float | None = None,
    sets: list[str] = (),
    coupling: str | None = None,
    seed: int | None = None,
) -> None:
    """Command-line overrides; errors name the option."""
    if stop_time is not None:
        s.stop_ns = seconds_to_ns(stop_time, "--stop-time")
    if step is not None:
        if not step > 0:
            raise UserError(f"--step: must be positive, got {step!r}")
        s.step_ns = seconds_to_ns(step, "--step")
    if coupling is not None:
        s.coupling = coupling
    if seed is not None:
        s.seed = noise_seed(seed, "--seed")
    for item in sets:
        inst, var, value = parse_set(item, s)
        s.instances[inst].parameters[var] = value
    check_times(
        s, stop="--stop-time" if stop_time is not None else "stop_time", step="--step" if step is not None else "step"
    )


def parse_set(item: str, s: Scenario) -> tuple[str, str, object]:
    """``instance.variable=value`` of ``--set``: (instance, variable, value). The value is a number
    (as a float, or an int beyond float precision), or a TOML value: ``true``, ``"text"``, ``[1, 2]``."""
    key, eq, value = item.partition("=")
    inst, dot, var = key.strip().partition(".")
    if not eq or not dot or not var:
        raise UserError(f"--set {item!r}: expected instance.variable=value")
    if inst not in s.instances:
        raise UserError(f"--set {item!r}: unknown instance {inst!r} (known: {', '.join(s.instances)})")
    text = value.strip()
    if re.fullmatch(r"[+-]?\d+", text) and abs(int(text)) > 2**53:
        return inst, var, int(text)  # an Int64/UInt64 value beyond the doubles' integers
    try:
        return inst, var, float(text)
    except ValueError:
        pass
    try:
        parsed = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        raise UserError(
            f'--set {item!r}: {text!r} is not a number (nor true/false, a "quoted string" or a [list])'
        ) from None
    return inst, var, toml_value(parsed, f"--set {item!r}")
