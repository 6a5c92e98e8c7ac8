"""What the co-simulation core shares with the other roles: observers, run info, results.

Recording, progress bars and live views are observers (``Observer``): they receive a run's
samples in batches (one simulated second; ``Master(batch_ns=...)`` for a paced run's shorter
ones), never inside the per-step loop, and may answer the master's other calls.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.timebase import NS

if TYPE_CHECKING:
    import numpy as np

    from orchestrator.cosim.run.scenario import Scenario
    from orchestrator.cosim.run.system import System
    from orchestrator.cosim.supervision.controls import Change


@dataclass
class Result:
    """How a run ended."""

    status: RunStatus = RunStatus.COMPLETED
    message: str = ""
    samples: int = 0  # communication points recorded
    end_ns: int = 0  # time of the last recorded sample
    wall_seconds: float = 0.0
    timing: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  # what the run left out (e.g. variables not recorded)

    @property
    def completed(self) -> bool:
        return self.status == RunStatus.COMPLETED

    @property
    def ended_well(self) -> bool:
        """Reached its stop time, or stopped where an FMU asked to (exit code 0)."""
        return self.status.exit_code == 0


@dataclass
class RunInfo:
    """What observers learn at the start of a run."""

    scenario: Scenario
    system: System
    columns: dict[str, list[tuple[str, int]]]  # instance -> [(variable, column of the sample rows)]

    @cached_property
    def metadata(self) -> dict[str, str]:
        """The run's description (``run_description``), made when an observer first asks for it:
        at the start, or for a run kept in memory after it ended, with the other runs' scoring (not
        in the master's time); its slaves' descriptions do not change."""
        return run_description(self.scenario, self.system)


class Observer:
    """What the master calls on each observer of a run, each call doing nothing here.

    A batch is two arrays, whichever loop stepped (Python or the C kernel): ``times_ns``, int64
    of shape (rows,), the communication points' times (start + k * step); ``values``, float64 of
    shape (rows, bus columns), one row per point, the columns the bus slots (``RunInfo.columns``
    names the recorded ones), every value finite. They are valid only during the call (the
    batch buffer is filled again afterwards): an observer copies what it keeps. The recorder
    encodes a whole batch in bulk (``orchestrator.logs.messages``), 1 to 100,000 rows."""

    def begin(self, info: RunInfo) -> None:
        """The run starts: what it is, before its first batch."""

    def samples(self, times_ns: np.ndarray, values: np.ndarray) -> None:
        """A batch of communication points (see the class)."""

    def changed(self, change: Change) -> None:
        """A parameter change the master applied during the run (``cosim.controls``)."""

    def end(self, result: Result) -> None:
        """The run ended, however it did: after its last batch."""

    def crash_note(self) -> str:
        """What to say if the process dies in an FMU call (the native guard prints it); "" nothing."""
        return ""

    def abandon(self, result: Result) -> str | None:
        """The run is given up from another thread (``cosim.watchdog``): finish what can be, and say
        where it is (None: nothing to say); the process exits afterwards."""
        return None


def run_description(scenario: Scenario, system: System) -> dict[str, str]:
    """The run as text fields: scenario, times, coupling, seed, version, every instance's FMU."""
    from components.core.version import package_version

    s = scenario
    meta = {
        "scenario": s.name,
        "scenario_file": str(s.path or ""),
        "description": s.description,
        "start_time": repr(s.start_ns / NS),
        "stop_time": repr(s.stop_ns / NS),
        "step_size": repr(s.step_ns / NS),
        "step_ns": str(s.step_ns),
        "steps": str(s.n_steps),
        "coupling": s.coupling,
        "seed": str(s.seed),
        "frictwin_version": package_version(),
        "instances": ",".join(system.slaves),
        "connections": json.dumps(
            [
                {
                    "from": f"{c.source[0]}.{c.source[1]}",
                    "to": f"{c.target[0]}.{c.target[1]}",
                    "factor": c.factor,
                    "offset": c.offset,
                    "noise_variance": c.noise_variance,
                    "quantum": c.quantum,
                }
                for c in s.connections
            ]
        ),
    }
    for name, slave in system.slaves.items():
        info = slave.describe()
        meta[f"{name}.model"] = info["model"]
        meta[f"{name}.fmi_version"] = {"fmi1": "1.0", "fmi2": "2.0", "fmi3": "3.0", "table": "table"}.get(
            info["implementation"], "python"
        )
        meta[f"{name}.path"] = info["path"]
        meta[f"{name}.token"] = info["token"]
        meta[f"{name}.interface"] = slave.interface
        for key in ("interpolation", "topic"):  # an input table's (cosim.table_slave)
            if key in info:
                meta[f"{name}.{key}"] = info[key]
        if getattr(slave, "validation", None):
            meta[f"{name}.validation"] = slave.validation
        if slave.tolerance is not None:
            meta[f"{name}.tolerance"] = repr(float(slave.tolerance))
        meta[f"{name}.parameters"] = json.dumps(s.instances[name].parameters)
        if s.instances[name].ssp_name:
            meta[f"{name}.ssp_name"] = s.instances[name].ssp_name
        if s.instances[name].step_ns is not None:  # an instance of its own step
            meta[f"{name}.step_size"] = repr(s.instances[name].step_ns / NS)
    return meta
