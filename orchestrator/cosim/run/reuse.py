"""Repeated runs in one process: a ``Session`` keeps the loaded slaves of finished runs and
hands them to the next run that needs the same instance, reset instead of re-instantiated.

A slave serves an instance of the same name made from the same file (``instance_key``; a table:
its file, or the very ``Table`` it was given); its ``reset`` puts it back where ``instantiate``
left it, so the run reproduces one with fresh instances bit for bit (tests/cosim/test_reuse.py).
The plans of a run, bound ones with their bus, and the checked parameter values are kept too,
so the next run of the same layout binds nothing again. A slave that cannot be reset is freed;
a session is for one thread at a time.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from orchestrator import paths
from orchestrator.cosim.slaves.base import Slave

__all__ = ["Session"]


def _file(path: Path | str, resolved: dict[str, str] | None = None) -> tuple:
    """A file's identity: resolved path, size, modification time and inode (a rebuilt FMU, or a
    link pointed at another file, is a new one). ``resolved``: a cache of ``Path.resolve`` by the
    path as given (a session's); the file is stat-ed every time, through the path as given."""
    name = os.fspath(path)
    real = resolved.get(name) if resolved is not None else None
    if real is None:
        real = str(Path(name).resolve())
        if resolved is not None:
            resolved[name] = real
    try:
        st = os.stat(name)
    except OSError:
        return (real, None, None, None)
    return (real, st.st_size, st.st_mtime_ns, st.st_dev, st.st_ino)


def _model_fmu(model: str, version: int, known: dict | None) -> str:
    """``paths.model_fmu`` as text, kept in ``known`` (a session's) by the FMU folder of the moment."""
    key = (paths.FMU_DIR, model, version)
    path = known.get(key) if known is not None else None
    if path is None:
        path = str(paths.model_fmu(model, version))
        if known is not None:
            known[key] = path
    return path


def instance_key(inst, scenario, resolved: dict | None = None, models: dict | None = None) -> tuple:
    """What a kept slave must have been made from to serve this scenario instance (``resolved``:
    see ``_file``; ``models``: see ``_model_fmu``)."""
    if inst.table is not None:
        return (
            inst.name,
            "table",
            _file(inst.table, resolved) if isinstance(inst.table, str | os.PathLike) else id(inst.table),
            inst.topic,
            inst.interpolation,
            tuple(sorted(inst.types.items())),
            scenario.start_ns,
            scenario.step_ns,
            scenario.n_steps,
        )
    if inst.implementation == "python":
        return (inst.name, "python", inst.model, inst.tolerance)
    path = inst.fmu if inst.fmu is not None else _model_fmu(inst.model, inst.fmi_version, models)
    version = None if inst.fmu is not None else inst.fmi_version
    options = (inst.interface, inst.tolerance, inst.validate, inst.process)
    return (inst.name, "fmu", _file(path, resolved), version, *options)


class Session:
    """Slaves kept between runs, by ``instance_key``; pass it to ``run_scenario(..., session=)``
    (or ``master.run``) for every run that may reuse them."""

    def __init__(self) -> None:
        self._kept: dict[tuple, Slave] = {}
        self._lent: dict[int, tuple] = {}  # id(slave) -> its key, for the slaves a run holds
        self._resolved: dict[str, str] = {}  # path as given -> resolved (``_file``)
        self._models: dict[tuple, str] = {}  # (FMU folder, model, FMI version) -> its FMU (``_model_fmu``)
        self.layouts: dict[tuple, object] = {}  # the plans of earlier runs, bound ones too (``system.Layout``)
        self.checked: dict[tuple, object] = {}  # (slave, parameter, repr of its value) -> its value checked
        self.reused = 0  # slaves handed out reset
        self.loaded = 0  # slaves the runs had to instantiate

    def slave(self, inst, scenario, open_: Callable[[], Slave]) -> Slave:
        """A kept slave for this instance, reset; else (none kept, or it cannot be reset) a new one
        from ``open_`` (the system's: made and instantiated). Either is given back by ``give``."""
        key = instance_key(inst, scenario, self._resolved, self._models)
        slave = self._kept.pop(key, None)
        if slave is not None:
            try:
                slave.reset()
                self.reused += 1
            except Exception:  # noqa: BLE001 - a slave that cannot be reset is replaced by a new one
                slave.close()
                slave = None
        if slave is None:
            for old in [k for k in self._kept if k[0] == inst.name]:  # made from another file: freed
                self._kept.pop(old).close()
            slave = open_()
            self.loaded += 1
        self._lent[id(slave)] = key
        return slave

    def give(self, slave: Slave) -> bool:
        """A slave whose run ended: terminated and kept for the next run (True), or False when it
        is not this session's to keep (the system then frees it)."""
        key = self._lent.pop(id(slave), None)
        if key is None:
            return False
        slave.end_run()
        old = self._kept.pop(key, None)
        if old is not None:  # two runs at once made the same instance: keep one
            old.close()
        self._kept[key] = slave
        return True

    def close(self) -> None:
        """Free every kept slave."""
        kept, self._kept = list(self._kept.values()), {}
        self.layouts.clear()
        self.checked.clear()
        for slave in kept:
            slave.close()

    def __len__(self) -> int:
        return len(self._kept)

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
