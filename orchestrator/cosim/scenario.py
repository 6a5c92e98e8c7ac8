"""Scenarios: what to co-simulate, read from TOML and checked field by field.

A scenario names instances (an FMU by model name or path, or a component's Python
implementation), parameter values, connections, the step, the stop time, the coupling,
noise injections and what to record. See the README for the format. Names are checked
against model descriptions later, in ``orchestrator.cosim.system``.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.errors import UserError
from orchestrator.paths import ROOT

NS = 1_000_000_000
COUPLINGS = ("ordered", "jacobi")
_CONNECTION = re.compile(r"^\s*([A-Za-z_]\w*)\.(\S+)\s*->\s*([A-Za-z_]\w*)\.(\S+)\s*$")


@dataclass
class Instance:
    name: str
    model: str | None = None  # model name: fmus/fmi<v>/<model>.fmu or the Python implementation
    fmu: Path | None = None  # explicit FMU path
    implementation: str = "fmu"  # "fmu" or "python"
    fmi_version: int = 2
    parameters: dict[str, float | int] = field(default_factory=dict)


@dataclass
class Connection:
    source: tuple[str, str]
    target: tuple[str, str]
    factor: float = 1.0
    offset: float = 0.0
    noise_variance: float = 0.0
    quantum: float = 0.0
    where: str = ""  # the field it came from, for messages

    def __str__(self) -> str:
        return f"{self.source[0]}.{self.source[1]} -> {self.target[0]}.{self.target[1]}"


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
    seed: int = 1
    instances: dict[str, Instance] = field(default_factory=dict)
    connections: list[Connection] = field(default_factory=list)
    record: dict[str, list[str]] | None = None  # None: every output of every instance

    @property
    def n_steps(self) -> int:
        return (self.stop_ns - self.start_ns) // self.step_ns

    @property
    def label(self) -> str:
        return str(self.path) if self.path else self.name


def seconds_to_ns(value: float, where: str) -> int:
    """Seconds to integer nanoseconds (the master's time base)."""
    if not math.isfinite(value):
        raise UserError(f"{where}: expected a finite time, got {value!r}")
    return round(value * NS)


def _number(value, where: str, integer: bool = False) -> float | int:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UserError(f"{where}: expected a number, got {value!r}")
    if integer and not float(value).is_integer():
        raise UserError(f"{where}: expected an integer, got {value!r}")
    if not math.isfinite(value):
        raise UserError(f"{where}: expected a finite number, got {value!r}")
    return int(value) if integer else value


def _table(value, where: str) -> dict:
    if not isinstance(value, dict):
        raise UserError(f"{where}: expected a table, got {value!r}")
    return value


def _check_keys(table: dict, allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise UserError(f"{where}: unknown field {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})")


def parse_connection(text: str, where: str) -> tuple[tuple[str, str], tuple[str, str]]:
    match = _CONNECTION.match(text) if isinstance(text, str) else None
    if not match:
        raise UserError(f'{where}: expected "instance.variable -> instance.variable", got {text!r}')
    return (match.group(1), match.group(2)), (match.group(3), match.group(4))


def load(path: Path) -> Scenario:
    """Read and check a scenario file; UserError names the file and the offending field."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise UserError(f"{path}: no such scenario file") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise UserError(f"{path}: not a text file (a scenario is TOML; an SSP archive ends in .ssp)") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: TOML syntax error: {exc}") from None
    try:
        return from_dict(data, path=path, text=text)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None


def from_dict(data: dict, path: Path | None = None, text: str = "") -> Scenario:
    _check_keys(data, {"name", "description", "start_time", "stop_time", "step", "coupling", "seed",
                       "fmi_version", "instances", "connections", "record"}, "top level")
    head = data
    name = head.get("name", path.stem if path else "scenario")
    if not isinstance(name, str) or not name:
        raise UserError(f"name: expected a non-empty string, got {name!r}")
    s = Scenario(name=name, path=path, text=text, description=str(head.get("description", "")))
    s.start_ns = seconds_to_ns(_number(head.get("start_time", 0.0), "start_time"),
                               "start_time")
    s.stop_ns = seconds_to_ns(_number(head.get("stop_time", 10.0), "stop_time"),
                              "stop_time")
    s.step_ns = seconds_to_ns(_number(head.get("step", 1e-3), "step"), "step")
    s.coupling = head.get("coupling", "ordered")
    if s.coupling not in COUPLINGS:
        raise UserError(f"coupling: expected one of {', '.join(COUPLINGS)}, got {s.coupling!r}")
    s.seed = _number(head.get("seed", 1), "seed", integer=True)
    default_fmi = _number(head.get("fmi_version", 2), "fmi_version", integer=True)
    if default_fmi not in (2, 3):
        raise UserError(f"fmi_version: expected 2 or 3, got {default_fmi}")

    instances = _table(data.get("instances", {}), "instances")
    if not instances:
        raise UserError("instances: a scenario needs at least one instance")
    base = path.parent if path else ROOT
    for iname, spec in instances.items():
        where = f"instances.{iname}"
        if not re.fullmatch(r"[A-Za-z_]\w*", iname):
            raise UserError(f"{where}: instance names must be identifiers")
        spec = _table(spec, where)
        _check_keys(spec, {"model", "fmu", "implementation", "fmi_version", "parameters"}, where)
        inst = Instance(name=iname)
        if ("model" in spec) == ("fmu" in spec):
            raise UserError(f"{where}: give exactly one of 'model' (a model name) or 'fmu' (a path)")
        if "model" in spec:
            if not isinstance(spec["model"], str):
                raise UserError(f"{where}.model: expected a model name, got {spec['model']!r}")
            inst.model = spec["model"]
        else:
            if not isinstance(spec["fmu"], str):
                raise UserError(f"{where}.fmu: expected a path, got {spec['fmu']!r}")
            inst.fmu = (base / spec["fmu"]).resolve()
        inst.implementation = spec.get("implementation", "fmu")
        if inst.implementation not in ("fmu", "python"):
            raise UserError(f"{where}.implementation: expected 'fmu' or 'python', got {inst.implementation!r}")
        if inst.implementation == "python" and inst.model is None:
            raise UserError(f"{where}.implementation: 'python' needs 'model', not 'fmu'")
        inst.fmi_version = _number(spec.get("fmi_version", default_fmi), f"{where}.fmi_version", integer=True)
        if inst.fmi_version not in (2, 3):
            raise UserError(f"{where}.fmi_version: expected 2 or 3, got {inst.fmi_version}")
        for key, value in _table(spec.get("parameters", {}), f"{where}.parameters").items():
            inst.parameters[key] = _number(value, f"{where}.parameters.{key}")
        s.instances[iname] = inst

    connections = data.get("connections", [])
    if not isinstance(connections, list):
        raise UserError("connections: expected a list")
    for i, item in enumerate(connections):
        where = f"connections[{i}]"
        if isinstance(item, dict):
            _check_keys(item, {"from", "to", "factor", "offset", "noise_variance", "quantum"}, where)
            if "from" not in item or "to" not in item:
                raise UserError(f"{where}: needs 'from' and 'to'")
            source, target = parse_connection(f"{item['from']} -> {item['to']}", where)
            c = Connection(source, target, where=where)
            for key in ("factor", "offset", "noise_variance", "quantum"):
                if key in item:
                    setattr(c, key, float(_number(item[key], f"{where}.{key}")))
            if c.noise_variance < 0 or c.quantum < 0:
                raise UserError(f"{where}: noise_variance and quantum must not be negative")
        else:
            source, target = parse_connection(item, where)
            c = Connection(source, target, where=where)
        s.connections.append(c)

    if "record" in data:
        record = _table(data["record"], "record")
        s.record = {}
        for iname, names in record.items():
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
                raise UserError(f"record.{iname}: expected a list of variable names")
            s.record[iname] = names
    check_times(s)
    return s


def check_times(s: Scenario) -> None:
    if s.step_ns <= 0:
        raise UserError(f"step: must be positive, got {s.step_ns / NS!r} s")
    if s.stop_ns <= s.start_ns:
        raise UserError(f"stop_time: {s.stop_ns / NS!r} s is not after the start "
                        f"({s.start_ns / NS!r} s)")
    if (s.stop_ns - s.start_ns) % s.step_ns:
        raise UserError(f"stop_time: the run of {(s.stop_ns - s.start_ns) / NS!r} s is not a "
                        f"whole number of {s.step_ns / NS!r} s steps")


def apply_overrides(s: Scenario, stop_time: float | None = None, step: float | None = None,
                    sets: list[str] = (), coupling: str | None = None, seed: int | None = None) -> None:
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
        s.seed = seed
    for item in sets:
        key, eq, value = item.partition("=")
        inst, dot, var = key.strip().partition(".")
        if not eq or not dot or not var:
            raise UserError(f"--set {item!r}: expected instance.variable=value")
        if inst not in s.instances:
            raise UserError(f"--set {item!r}: unknown instance {inst!r} (known: {', '.join(s.instances)})")
        try:
            number = float(value)
        except ValueError:
            raise UserError(f"--set {item!r}: {value.strip()!r} is not a number") from None
        s.instances[inst].parameters[var] = number
    try:
        check_times(s)
    except UserError as exc:
        raise UserError(str(exc).replace("stop_time", "--stop-time").replace(
            "step", "--step")) from None
