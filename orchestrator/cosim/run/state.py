"""A run's whole execution state at one communication point, in memory and in a state file.

``capture`` takes it after point k's exchange (every slave's serialized state, the bus, k, the
live changes still waiting); ``write`` puts it in a file atomically, ``read`` refuses a file
that is not a complete state; ``Restoring`` checks a state against a run's system (scenario,
FMUs, parameters, what can be restored) before any output opens, then puts every slave back.
The file's format and the continuation's rules: docs/cosimulation.md (saved runs and forks).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import stat
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from orchestrator import files
from orchestrator.cosim.fmi import cache as fmu_cache
from orchestrator.cosim.fmi.variables import coerce, start_value
from orchestrator.cosim.supervision.controls import _tunable, read_value, write_value
from orchestrator.cosim.timebase import NS
from orchestrator.errors import UserError

if TYPE_CHECKING:
    from orchestrator.cosim.run.algorithm import Algorithm
    from orchestrator.cosim.run.scenario import Scenario
    from orchestrator.cosim.run.system import System

FORMAT, VERSION = "frictwin-state", 1
MANIFEST, BUS = "state.json", "bus.f64"
_KINDS = ("float", "int", "bool")  # what a continuation may change (as the live view)


@dataclass
class SavedState:
    """A state: ``manifest`` (what ``state.json`` holds), each instance's serialized state, the
    bus (float64, native order), and where it came from (for messages)."""

    manifest: dict
    blobs: dict[str, bytes]
    bus: bytes
    source: str = "<memory>"

    @property
    def k(self) -> int:
        return self.manifest["k"]

    @property
    def time_ns(self) -> int:
        return self.manifest["time_ns"]

    @property
    def pending(self) -> list[tuple[str, object, int]]:
        return [tuple(p) for p in self.manifest.get("pending", [])]


# -- what identifies a scenario ---------------------------------------------------------------


def structure(s: Scenario) -> dict:
    """What a state belongs to: the scenario less its stop time, seed and parameter values (which
    a continuation may change). FMU and table files by name; their contents by digest, per instance."""

    def table(value) -> str | None:
        if value is None:
            return None
        return Path(value).name if isinstance(value, str | os.PathLike) else f"sha256:{value.sha256}"

    return {
        "name": s.name,
        "start_ns": s.start_ns,
        "step_ns": s.step_ns,
        "coupling": s.coupling,
        "instances": {
            name: {
                "model": i.model,
                "fmu": Path(i.fmu).name if i.fmu is not None else None,
                "implementation": i.implementation,
                "fmi_version": i.fmi_version,
                "interface": i.interface,
                "tolerance": i.tolerance,
                "table": table(i.table),
                "topic": i.topic,
                "interpolation": i.interpolation,
                "types": dict(sorted(i.types.items())),
            }
            | ({} if i.step_ns is None else {"step_ns": i.step_ns})  # older states keep their hash
            for name, i in s.instances.items()
        },
        "connections": [
            [
                f"{c.source[0]}.{c.source[1]}",
                f"{c.target[0]}.{c.target[1]}",
                c.factor,
                c.offset,
                c.noise_variance,
                c.quantum,
            ]
            for c in s.connections
        ],
        "record": s.record,
    }


def digest(s: Scenario) -> str:
    return hashlib.sha256(json.dumps(structure(s), sort_keys=True).encode()).hexdigest()


def _difference(a, b, where: str = "") -> str:
    """The first place two structures differ, as a dotted path with both values."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in list(a) + [k for k in b if k not in a]:
            if a.get(key) != b.get(key):
                return _difference(a.get(key), b.get(key), f"{where}.{key}" if where else str(key))
        return ""
    return f"{where}: {a!r} in the state, {b!r} in this run"


# -- values as JSON ---------------------------------------------------------------------------


def _jsonable(value):
    if isinstance(value, bytes):
        return {"hex": value.hex()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def _same(a, b) -> bool:
    return json.dumps(_jsonable(a), sort_keys=True) == json.dumps(_jsonable(b), sort_keys=True)


_DIGESTS: dict[tuple, str] = {}


def _file_digest(path: str) -> str | None:
    """The sha256 of an FMU file, kept by its path, size and modification time."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    key = (path, st.st_size, st.st_mtime_ns)
    if key not in _DIGESTS:
        _DIGESTS[key] = fmu_cache.digest(Path(path))
    return _DIGESTS[key]


def _identity(slave) -> dict:
    """What a restored instance must be: its kind, model, interface, token and FMU file's digest."""
    fmu = getattr(slave, "md", None) is not None
    return {
        "kind": slave.kind,
        "model": slave.model,
        "interface": slave.interface,
        "token": slave.token,
        "fmu_sha256": _file_digest(slave.path) if fmu else None,
    }


def _settable(slave) -> list[str]:
    """Its scalar tunable parameters and inputs of a number or Boolean type: what a continuation may change."""
    return [
        v.name
        for v in slave.variables.values()
        if not v.dims
        and v.fmi_type.kind in _KINDS
        and (v.causality == "input" or (v.causality == "parameter" and _tunable(slave, v)))
    ]


def _layout(system: System) -> str:
    return hashlib.sha256(json.dumps(sorted((list(k), v) for k, v in system.slot.items())).encode()).hexdigest()


# -- capture and files ------------------------------------------------------------------------


def refuse_unsaveable(system: System, serialize: bool = True) -> None:
    """UserError naming the first instance whose state cannot be kept (``serialize``: written)."""
    for name, slave in system.slaves.items():
        why = slave.state_refusal(serialize)
        if why:
            raise UserError(f"instance '{name}' ({slave.model}): its state cannot be saved: {why}")


def capture(algorithm: Algorithm, k: int, pending: list = ()) -> SavedState:
    """The state of a run whose point k has been exchanged (the bus holds its sample) and not
    stepped from; ``pending``: live changes waiting (``RunControls.waiting``)."""
    from components.core.version import package_version

    system, s = algorithm.system, algorithm.scenario
    blobs, instances = {}, {}
    for name, slave in system.slaves.items():
        snap = slave.snapshot()
        try:
            blobs[name] = slave.serialize(snap)
        finally:
            slave.release(snap)
        instances[name] = {
            **_identity(slave),
            "state": f"instances/{name}.state",
            "sha256": hashlib.sha256(blobs[name]).hexdigest(),
            "settable": _settable(slave),
        }
    bus = bytes(algorithm.bus)
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        "frictwin_version": package_version(),
        "scenario": {"name": s.name, "digest": digest(s), "structure": structure(s)},
        "seed": s.seed,
        "start_ns": s.start_ns,
        "step_ns": s.step_ns,
        "k": k,
        "time_ns": s.start_ns + k * s.step_ns,
        "parameters": {name: {k_: _jsonable(v) for k_, v in values.items()} for name, values in system.values.items()},
        "instances": instances,
        "bus": {
            "file": BUS,
            "slots": len(algorithm.bus),
            "layout": _layout(system),
            "sha256": hashlib.sha256(bus).hexdigest(),
        },
        "pending": [[name, value, received] for name, value, received in pending],
    }
    return SavedState(manifest, blobs, bus)


def write(saved: SavedState, path: Path) -> None:
    """The state as a zip file at ``path``, written beside it and renamed: a kill never leaves a
    half file under the name; UserError when it cannot be written."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.part")  # one per name: a write killed midway leaves one behind
    try:
        with open(tmp, "wb") as f:
            with zipfile.ZipFile(f, "w", zipfile.ZIP_STORED) as z:
                z.writestr(MANIFEST, json.dumps(saved.manifest, indent=1))
                for name, blob in saved.blobs.items():
                    z.writestr(saved.manifest["instances"][name]["state"], blob)
                z.writestr(BUS, saved.bus)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserError(f"--save-state {path}: cannot write the state ({exc.strerror or exc})") from None
    try:
        folder = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(folder)
        finally:
            os.close(folder)
    except OSError:
        pass


def read(path: Path) -> SavedState:
    """A state file; UserError in one line for a missing, truncated, damaged or foreign file."""
    path = Path(path)
    where = str(path)
    try:
        mode = os.stat(path).st_mode
        if not stat.S_ISREG(mode) and not stat.S_ISDIR(mode):  # a FIFO would block zipfile's open
            raise UserError(f"{where}: is {files.kind(mode)}, not a state file")
        with zipfile.ZipFile(path) as z:
            try:
                manifest = json.loads(z.read(MANIFEST))
            except KeyError:
                raise UserError(f"{where}: not a frictwin state file (no {MANIFEST})") from None
            if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
                raise UserError(f"{where}: not a frictwin state file (its {MANIFEST} is no {FORMAT})")
            if manifest.get("version") != VERSION:
                raise UserError(
                    f"{where}: a state file of format version {manifest.get('version')!r}; "
                    f"this frictwin reads version {VERSION}"
                )
            blobs = {name: z.read(entry["state"]) for name, entry in manifest["instances"].items()}
            bus = z.read(manifest["bus"]["file"])
    except FileNotFoundError:
        raise UserError(f"{where}: no such state file") from None
    except IsADirectoryError:
        raise UserError(f"{where}: is a folder, not a state file") from None
    except (zipfile.BadZipFile, zlib.error, EOFError, KeyError, TypeError, ValueError, OSError) as exc:
        raise UserError(f"{where}: not a complete frictwin state file (truncated or damaged: {exc})") from None
    for name, blob in blobs.items():
        if hashlib.sha256(blob).hexdigest() != manifest["instances"][name].get("sha256"):
            raise UserError(f"{where}: damaged: the state of instance '{name}' does not match its digest")
    if hashlib.sha256(bus).hexdigest() != manifest["bus"].get("sha256"):
        raise UserError(f"{where}: damaged: the bus does not match its digest")
    return SavedState(manifest, blobs, bus, where)


# -- restoring ---------------------------------------------------------------------------------


def check_scenario(saved: SavedState, s: Scenario) -> None:
    """UserError unless the state belongs to this scenario and its stop time is after the state's."""
    m = saved.manifest
    if m["scenario"]["digest"] != digest(s):
        raise UserError(
            f"{saved.source}: a state of another scenario ({_difference(m['scenario']['structure'], structure(s))})"
        )
    if s.stop_ns <= saved.time_ns:
        raise UserError(
            f"--stop-time: {s.stop_ns / NS!r} s is not after the time of the state {saved.source} "
            f"({saved.time_ns / NS!r} s)"
        )


@dataclass
class Change:
    """A parameter the continuation sets differently from the state (applied at the state's time)."""

    instance: str
    name: str
    value: object


@dataclass
class Restoring:
    """A state checked against a run's system, before any output opens: the scenario, each
    instance's identity and whether its state can be restored, the bus's layout, and the
    parameters this run sets otherwise than the state (tunable ones and inputs only: ``changes``).
    ``apply`` then restores it into the initialised system."""

    saved: SavedState
    algorithm: Algorithm
    changes: list[Change] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        saved, system, s = self.saved, self.algorithm.system, self.algorithm.scenario
        m, where = saved.manifest, saved.source
        check_scenario(saved, s)
        for name, slave in system.slaves.items():
            why = slave.state_refusal()
            if why:
                raise UserError(f"instance '{name}' ({slave.model}): its state cannot be restored: {why}")
            kept, now = m["instances"][name], _identity(slave)
            for key, value in now.items():
                if kept.get(key) != value:
                    raise UserError(
                        f"{where}: instance '{name}' was saved with another {key.replace('_', ' ')} "
                        f"({kept.get(key)!r}; this run: {value!r})"
                    )
        if m["bus"]["slots"] != len(self.algorithm.bus) or m["bus"]["layout"] != _layout(system):
            raise UserError(f"{where}: the state's values are laid out otherwise than this run's (another frictwin?)")
        if m["seed"] != s.seed:
            self.notes.append(
                f"the state was saved with seed {m['seed']}; the noise on connections from "
                f"t={saved.time_ns / NS:g} s is drawn with seed {s.seed}"
            )
        for inst, values in system.values.items():
            self._diff(inst, system.slaves[inst], values, m["parameters"].get(inst, {}))

    def _diff(self, inst: str, slave, values: dict, kept: dict) -> None:
        for name, value in values.items():
            var = slave.variables[name]
            before = kept[name] if name in kept else _start(slave, var)
            try:
                if before is not None and _same(coerce(var, _decoded(before), name), value):
                    continue
            except UserError:
                pass
            label = f"{inst}.{name}"
            if var.causality == "parameter" and not _tunable(slave, var):
                raise UserError(
                    f"{label}: a fixed parameter of {slave.model} ({_value(before)} in the state "
                    f"{self.saved.source}, {_value(value)} in this run); a run from a saved state "
                    f"changes only tunable parameters and inputs"
                )
            if var.causality not in ("parameter", "input") or var.dims or var.fmi_type.kind not in _KINDS:
                raise UserError(
                    f"{label}: a run from a saved state changes scalar tunable parameters and inputs of a "
                    f"number or Boolean type only ({_value(before)} in the state, {_value(value)} in this run)"
                )
            self.changes.append(Change(inst, name, value))

    def apply(self, execution) -> list[tuple[Change, object, str]]:
        """Every slave back to the state, the bus too, then the changes set; the execution runs
        on from the state's point, recording it first. Returns (change, old value, error) each."""
        system, saved = self.algorithm.system, self.saved
        for name, slave in system.slaves.items():
            snap = slave.deserialize(saved.blobs[name])
            try:
                slave.restore(snap)
            finally:
                slave.release(snap)
        bus = self.algorithm.bus
        if len(saved.bus) != ctypes.sizeof(bus):
            raise UserError(f"{saved.source}: damaged: the bus has {len(saved.bus)} bytes")
        ctypes.memmove(bus, saved.bus, len(saved.bus))
        done = []
        for change in self.changes:
            slave = system.slaves[change.instance]
            var = slave.variables[change.name]
            old = read_value(slave, var)
            done.append((change, old, write_value(slave, var, change.value)))
        execution.first, execution.resume = saved.k, "record"
        return done


def _start(slave, var):
    """A variable's declared start value (what a run that does not set it has), or None."""
    value = start_value(var)
    if value is None and getattr(slave, "stepper_", None) is not None:
        value = slave.stepper_.component.variables[var.vr].start
    return value


def _decoded(value):
    if isinstance(value, dict) and set(value) == {"hex"}:
        return bytes.fromhex(value["hex"])
    if isinstance(value, list):
        return [_decoded(v) for v in value]
    return value


def _value(value) -> str:
    return repr(_decoded(value))
