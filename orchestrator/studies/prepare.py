"""Logs that runs read as input tables, generated from their scenario when missing or stale.

A study's ``[[prepare]]`` entries (and a calibration's ``generate``) name a scenario and the log
it writes: ``ensure_log`` runs the scenario into the log when the log is missing or older than
the scenario file or any FMU or table the scenario uses. The log is written under a temporary
name and renamed, so concurrent runs never see a half-written file.
"""

from __future__ import annotations

import os
from pathlib import Path

from orchestrator.errors import UserError
from orchestrator.paths import model_fmu, shipped


def _sources(scenario) -> list[Path]:
    """The files a scenario's run depends on: FMUs and tables."""
    out = []
    for inst in scenario.instances.values():
        table = getattr(inst, "table", None)
        if table is not None:
            out.append(Path(table))
        elif inst.fmu is not None:
            out.append(Path(inst.fmu))
        elif inst.model is not None and inst.implementation == "fmu":
            out.append(model_fmu(inst.model, inst.fmi_version))
    return out


def stale(scenario_path: Path, log: Path) -> bool:
    """True when ``log`` is missing or older than the scenario or what it uses."""
    from orchestrator.cosim.run.scenario import load

    if not log.is_file():
        return True
    if shipped(log):  # an installed wheel's, made from its FMUs when it was built (pip sets no mtimes)
        return False
    made = log.stat().st_mtime
    sources = [scenario_path, *_sources(load(scenario_path))]
    return any(p.is_file() and p.stat().st_mtime > made for p in sources)


def ensure_log(scenario_path: Path, log: Path, where: str = "prepare") -> bool:
    """Run the scenario into ``log`` if it is missing or stale; True when it was (re)written.
    UserError when the scenario is invalid or its run does not complete."""
    from orchestrator.cosim.run.master import run
    from orchestrator.cosim.run.scenario import load
    from orchestrator.logs.recorder import McapRecorder

    scenario_path, log = Path(scenario_path), Path(log)
    try:
        if not stale(scenario_path, log):
            return False
        log.parent.mkdir(parents=True, exist_ok=True)
        tmp = log.with_name(f".{log.stem}.{os.getpid()}.mcap")
        result = run(load(scenario_path), [McapRecorder(tmp)])
    except UserError as exc:
        raise UserError(f"{where}: {scenario_path}: {exc}") from None
    if not result.completed:
        for leftover in (tmp, tmp.with_name(tmp.name + ".part")):
            leftover.unlink(missing_ok=True)
        raise UserError(f"{where}: {scenario_path} did not complete ({result.status}: {result.message})")
    os.replace(tmp, log)
    return True
