"""Ecos (ecospy 0.7.2, FMI 1/2/3, SSP 1.0): Jacobi, accumulated float time; a post-step listener
reads every output with ``get_real``, which returns the values after the step and the transfer
(and a re-read). Parameter sets apply only through ``init(parameter_set=<name>)``."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from orchestrator.cosim.timebase import NS
from orchestrator.interop.ssp_format import PARAMETER_SET
from orchestrator.interop.ssp_import import read
from orchestrator.logs.importers import Results


def run(ssp_path: Path, stop_time: float | None = None) -> Results:
    from ecospy import EcosLib, EcosSimulation, SimulationListener

    class Recorder(SimulationListener):
        def __init__(self, sim, ids):
            super().__init__()
            self.sim, self.ids, self.rows, self.times = sim, ids, [], []

        def post(self, info):
            get = self.sim.get_real
            self.rows.append([get(i) for i in self.ids])
            self.times.append(info.time)

    EcosLib.set_log_level("warn")
    system = read(ssp_path)
    stop = system.stop_time if stop_time is None else stop_time
    step = system.step or 1e-3
    meta = {"sampling": "after the step and the transfer"}
    try:
        sim = EcosSimulation(ssp_path=str(ssp_path), step_size=step)
    except Exception as exc:
        return Results.failed(meta, str(exc))
    names = sorted(system.parameter_sets)
    pset = PARAMETER_SET if PARAMETER_SET in names or not names else names[0]
    signals = [(f"{system.names[i]}::{v}", f"{i}.{v}") for i, outs in system.outputs.items() for v in outs]
    ids = [ecos for ecos, _ in signals]
    try:
        if not sim.init(start_time=system.start_time, parameter_set=pset if names else None):
            return Results.failed(meta, "init() returned false")
        first = [sim.get_real(i) for i in ids]
        recorder = Recorder(sim, ids)
        sim.add_listener("frictwin", recorder)
        clock = time.perf_counter()
        sim.step(round((stop - system.start_time) / step))
        meta["wall_seconds"] = f"{time.perf_counter() - clock:.3f}"
        sim.terminate()
    except Exception as exc:
        return Results.failed(meta, str(exc))
    data = np.array([first] + recorder.rows)
    times = np.round(np.array([system.start_time] + recorder.times) * NS).astype(np.int64)
    return Results(times, {ours: data[:, j] for j, (_, ours) in enumerate(signals)}, meta)
