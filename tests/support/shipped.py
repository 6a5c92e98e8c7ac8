"""Every shipped scenario as the tests run it: the twin replays read measured logs that
``frictwin calibrate`` writes outside git, so they are recorded here from their data scenarios."""

from __future__ import annotations

from pathlib import Path

from orchestrator import load_scenario
from orchestrator.cosim.run.master import run
from orchestrator.cosim.run.scenario import Scenario
from orchestrator.logs.recorder import McapRecorder
from orchestrator.paths import ROOT, SCENARIO_DIR

NAMES = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def measured_logs(folder: Path) -> dict[str, Path]:
    """The measured logs the twin-replay scenarios read (file name -> log in ``folder``)."""
    out = {}
    for data in sorted((ROOT / "data" / "calibrations").glob("*-data.toml")):
        path = folder / f"{data.name.removesuffix('-data.toml')}.mcap"
        run(load_scenario(data), [McapRecorder(path)])
        out[path.name] = path
    return out


def scenario(name: str, logs: dict[str, Path]) -> Scenario:
    """A shipped scenario, its tables of measured logs read from ``logs``."""
    s = load_scenario(SCENARIO_DIR / f"{name}.toml")
    for inst in s.instances.values():
        if inst.table is not None and inst.table.suffix == ".mcap":
            inst.table = logs[inst.table.name]
    return s
