"""fmpy's ``simulate_ssp`` (SSP 1.0, FMI 1/2): Jacobi, accumulated float time, rows stamped with
the step's start holding the values after the step; it applies parameter values only when they
are passed as ``parameter_set=`` (our archives' ``resources/params.ssv``)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from orchestrator.cosim.timebase import NS
from orchestrator.interop.ssp_import import read
from orchestrator.logs.importers import Results


def run(ssp_path: Path, stop_time: float | None = None) -> Results:
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssv

    system = read(ssp_path)
    stop = system.stop_time if stop_time is None else stop_time
    step = system.step or 1e-3
    n = round((stop - system.start_time) / step)
    meta = {"step_ns": str(round(step * NS)), "sampling": "after the step, before the transfer"}
    clock = time.perf_counter()
    try:
        params = read_ssv(str(ssp_path), resource="resources/params.ssv")
        # stop_time = T would step once more (accumulated time stays below T): stop half a step early
        res = simulate_ssp(
            str(ssp_path),
            start_time=system.start_time,
            stop_time=system.start_time + (n - 0.5) * step,
            step_size=step,
            parameter_set=params,
        )
    except Exception as exc:
        return Results.failed(meta, f"{type(exc).__name__}: {exc}")
    meta["wall_seconds"] = f"{time.perf_counter() - clock:.3f}"
    times = np.round(res["time"] * NS).astype(np.int64) + round(step * NS)  # the step's end
    values = {
        f"{i}.{v}": np.asarray(res[f"{system.names[i]}.{v}"], dtype=float)
        for i, outs in system.outputs.items()
        for v in outs
    }
    return Results(times, values, meta)
