"""The Open Simulation Platform's libcosim (libcosimpy 0.0.6, FMI 1/2): Jacobi on integer-ns time,
the step from the SSD's ``osp:FixedStepAlgorithm`` annotation, outputs sampled by a time-series
observer right after each step, before the transfer."""

from __future__ import annotations

import ctypes
import time
from pathlib import Path

import numpy as np

from orchestrator.cosim.status import RunStatus
from orchestrator.cosim.timebase import NS
from orchestrator.interop.ssp_import import read
from orchestrator.logs.importers import Results


def _samples(observer, slave: int, vr: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """(time points in ns, values) of one real variable from libcosim's C API. libcosimpy's
    ``time_series_real_samples`` trims its result by counting step numbers equal to 0, which
    drops the last sample when reading from step 0; the C call returns the real count."""
    from libcosimpy._internal import libcosimc, wrap_function
    from libcosimpy.CosimObserver import CosimObserver

    values, steps, points = (ctypes.c_double * count)(), (ctypes.c_int64 * count)(), (ctypes.c_int64 * count)()
    get = wrap_function(
        lib=libcosimc(),
        funcname="cosim_observer_slave_get_real_samples",
        argtypes=[
            ctypes.POINTER(CosimObserver),
            ctypes.c_int,
            ctypes.c_uint32,
            ctypes.c_int64,
            ctypes.c_size_t,
            ctypes.c_double * count,
            ctypes.c_int64 * count,
            ctypes.c_int64 * count,
        ],
        restype=ctypes.c_int64,
    )
    n = get(observer.ptr(), slave, vr, 0, count, values, steps, points)
    if n < 0:
        raise RuntimeError("cosim_observer_slave_get_real_samples failed")
    return np.array(points[:n], dtype=np.int64), np.array(values[:n])


def run(ssp_path: Path, stop_time: float | None = None) -> Results:
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    # FMI Library reports our FMUs' `time` (no start value, as FMI 2.0 requires) as an error
    log_output_level(CosimLogLevel.FATAL)
    system = read(ssp_path)
    stop = system.stop_time if stop_time is None else stop_time
    meta = {"sampling": "after the step, before the transfer"}
    try:
        execution = CosimExecution.from_ssp_file(ssp_path=str(ssp_path))  # step from the OSP annotation
    except AssertionError:
        return Results.failed(meta, get_last_error_message())
    slaves = {info.name.decode(): info.index for info in execution.slave_infos()}
    n = round((stop - system.start_time) / (system.step or 1e-3))
    observer = CosimObserver.create_time_series(buffer_size=n + 10)
    execution.add_observer(observer)
    signals = []
    for inst, outputs in system.outputs.items():
        slave = slaves[system.names[inst]]
        refs = {v.name.decode(): v.reference for v in execution.slave_variables(slave)}
        for name in outputs:
            observer.start_time_series(slave, refs[name], CosimVariableType.REAL)
            signals.append((f"{inst}.{name}", slave, refs[name]))
    clock = time.perf_counter()
    ok = execution.simulate_until(target_time=round(stop * NS))
    meta["wall_seconds"] = f"{time.perf_counter() - clock:.3f}"
    status, message = (RunStatus.COMPLETED, "") if ok else (RunStatus.ERROR, get_last_error_message())
    series = {key: _samples(observer, slave, vr, n + 5) for key, slave, vr in signals}
    times = max((t for t, _ in series.values()), key=len, default=np.empty(0, np.int64))
    return Results(times, {key: _held(t, v, times) for key, (t, v) in series.items()}, meta, status, message)


def _held(points: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """A slave's samples on the run's time points: a slave of a longer step (a decimation factor
    above 1) is sampled after its own steps only, its value held in between."""
    if len(points) == len(times):
        return values
    return values[np.maximum(np.searchsorted(points, times, side="right") - 1, 0)]
