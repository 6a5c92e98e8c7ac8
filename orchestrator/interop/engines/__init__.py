"""Third-party co-simulation engines running our SSP archives, results in our MCAP layout.

One runner per engine (``fmpy_ssp``, ``libcosim``, ``ecos``, ``omsimulator`` for its command line
and its Python API), each ``(ssp_path, stop_time=None) -> Results``: every output connector of the
SSD at full double precision, stamped with its communication point, so ``frictwin compare`` aligns
it with our master. fmpy, libcosim and Ecos couple by pure Jacobi (fmpy and libcosim sample as our
``jacobi`` does, Ecos as ``sample="after_transfer"``), OMSimulator as our ``ordered``
(docs/interop.md#use-frictwin-parts-in-other-tools). An engine that cannot run a case gives
``status="error"`` and the engine's own message.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from orchestrator.cosim.run.algorithm import AFTER_STEP, AFTER_TRANSFER
from orchestrator.logs.importers import Results, write_log

ENGINES = {
    "fmpy": ("fmpy_ssp", "run"),
    "libcosim": ("libcosim", "run"),
    "ecos": ("ecos", "run"),
    "omsimulator": ("omsimulator", "run"),
    "omsimulator-api": ("omsimulator", "run_api"),
}
COUPLING = {"omsimulator": "ordered", "omsimulator-api": "ordered"}  # our master's equivalent (else jacobi)
SAMPLE = {"fmpy": AFTER_STEP, "libcosim": AFTER_STEP, "ecos": AFTER_TRANSFER}  # and its Jacobi sample
PACKAGES = {"fmpy": "fmpy.ssp.simulation", "libcosim": "libcosimpy.CosimExecution", "ecos": "ecospy"}


def missing(engine: str) -> str | None:
    """Why ``engine`` cannot be used here (None when it can)."""
    if engine.startswith("omsimulator"):
        from orchestrator.interop.engines import omsimulator

        return omsimulator.missing(api=engine.endswith("-api"))
    try:
        importlib.import_module(PACKAGES[engine])
    except Exception as exc:  # ImportError, or OSError for a missing shared library (libtbb.so.12)
        return f"{PACKAGES[engine].split('.')[0]} is not usable: {type(exc).__name__}: {exc}"
    return None


def run(engine: str, ssp_path: Path, stop_time: float | None = None) -> Results:
    """Run an SSP archive in ``engine`` (one of ``ENGINES``) up to ``stop_time`` (default: the SSD's)."""
    module, function = ENGINES[engine]
    runner = getattr(importlib.import_module(f"orchestrator.interop.engines.{module}"), function)
    results = runner(Path(ssp_path), stop_time)
    results.metadata.setdefault("engine", engine)
    results.metadata.setdefault("ssp", str(ssp_path))
    return results


def to_log(results: Results, path: Path, ssp_path: Path) -> Path:
    """Write an engine's results as an MCAP log, topics named after the SSD's components."""
    from orchestrator.interop.ssp_import import read

    system = read(ssp_path)
    return write_log(path, results, models={i: Path(src).stem for i, src in system.components.items()})
